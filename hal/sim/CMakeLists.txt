# The simulated motor board: a pure state machine (marlin_board) plus the runner that puts
# it on a ByteStream. Above trunnion_hal only.
trunnion_library(trunnion_hal_sim
  SOURCES fault_spec.cpp board_planner.cpp marlin_board.cpp board_runner.cpp pty_board.cpp
  DEPENDS trunnion_hal fmt::fmt)
