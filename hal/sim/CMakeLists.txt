# The simulated motor boards: pure state machines (marlin_board, grbl_board; shared G-code
# words from gcode/) plus the runner that puts the Marlin one on a ByteStream. Above
# trunnion_hal only.
trunnion_library(trunnion_hal_sim
  SOURCES fault_spec.cpp board_planner.cpp marlin_board.cpp grbl_board.cpp
          board_runner.cpp pty_board.cpp
  DEPENDS trunnion_hal trunnion_gcode fmt::fmt)
