// `trunnion sim --profile P JOB`: the whole job through the in-process simulated board, on
// simulated time (faster than real time), with the same planning as `trunnion plan` and a
// summary of what the board did.
#pragma once

#include <filesystem>
#include <optional>
#include <ostream>

#include "host/plan_command.hpp"

namespace trunnion::host {

struct SimRequest {
  PlanRequest plan;  // gcode_out: where the planned G-code goes (a temporary file if empty)
  std::optional<std::filesystem::path> board_log;  // one line per executed command
  unsigned baud = 0;                               // the profile's unless given
};

// Plans, then streams the G-code to the simulated board until it is done. The summary goes
// to `out`, problems to `err`; with a report path, the plan report plus a "simulation"
// section is written there. Returns 0 when every line was executed without a board error.
int simulate_job(const profile::MachineProfile& profile, SimRequest request, std::ostream& out,
                 std::ostream& err);

}  // namespace trunnion::host
