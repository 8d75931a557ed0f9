// trunnion-simboard's body: the simulated board on a pseudo-terminal, in real time, until a
// SIGINT or SIGTERM.
#pragma once

#include <filesystem>
#include <optional>
#include <ostream>

#include "sim/grbl_board.hpp"
#include "sim/line_board.hpp"

namespace trunnion::sim {

struct PtyBoardOptions {
  std::filesystem::path link_path;  // symlink to the pty slave, for clients to open
  enum class Dialect { marlin, grblhal } dialect = Dialect::marlin;
  BoardConfig board;     // marlin
  GrblBoardConfig grbl;  // grblhal
  std::optional<std::filesystem::path> log_path;
  double reconnect_delay_s = 1.0;  // after a disconnect fault, a new pty appears at link_path
};

// Returns the process exit status; reports what went wrong on `err`.
int serve_board_on_pty(const PtyBoardOptions& options, std::ostream& err);

}  // namespace trunnion::sim
