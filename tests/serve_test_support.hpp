// The daemon the serve tests run: the in-process simulated board on the reference profile,
// its socket, journal and jobs under one scratch directory.
#pragma once

#include <filesystem>
#include <string>

#include "host/daemon.hpp"

namespace trunnion::testing {

inline host::DaemonOptions simulated_daemon_options(const std::filesystem::path& scratch,
                                                    host::DaemonOptions options = {}) {
  options.profile_path =
      std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml";
  options.simulate = true;
  options.sim_speed = 40.0;
  options.socket_path = scratch / "run" / "trunnion.sock";
  options.state_dir = scratch / "state";
  options.jobs_dir = scratch / "jobs";
  return options;
}

}  // namespace trunnion::testing
