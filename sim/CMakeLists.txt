# The simulated motor boards: pure state machines (line_board, grbl_board) on the G-code
# words of gcode/, the runner that puts one on a hal ByteStream, and their configuration from
# a machine profile. Imported by tools/ and tests/, never by production libraries
# (docs/architecture.md; the one exception is named in scripts/check_layers.py).
trunnion_library(trunnion_sim
  SOURCES fault_spec.cpp board_planner.cpp line_board.cpp grbl_board.cpp profile_boards.cpp
          board_runner.cpp pty_board.cpp
  DEPENDS trunnion_hal trunnion_gcode trunnion_io trunnion_profiles fmt::fmt)
