// The daemon the serve tests run: the in-process simulated board on the reference profile,
// its socket, journal and jobs under one scratch directory. And what the tests that drive
// trunnion-simboard share: the reference profile with heaters at ambient, a short job, the
// board's log.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "host/daemon.hpp"
#include "io/text_file.hpp"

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

// The reference profile with its hotends (model, support, the support's standby) at the
// given temperatures (°C), so a board on wall time heats in no time or in a known one;
// empty when the profile or one of its temperatures is not found.
inline std::string reference_profile_heated_to(const std::string& model_c = "25.5",
                                               const std::string& support_c = "25.5",
                                               const std::string& standby_c = "25.5") {
  std::string text;
  if (!read_text_file(
          std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml", text)) {
    return {};
  }
  const std::pair<std::string, std::string> changes[] = {{"temperature: 205", model_c},
                                                         {"temperature: 215", support_c},
                                                         {"temperature: 150", standby_c}};
  for (const auto& [from, to] : changes) {
    const auto at = text.find(from);
    if (at == std::string::npos) return {};
    text.replace(at, from.size(), from.substr(0, from.find(':') + 2) + to);
  }
  return text;
}

// The first `lines` waypoints of model_1's layers 1 and 2, as 1.txt and 2.txt in `dir`.
inline void write_waypoint_layers(const std::filesystem::path& dir, int lines) {
  std::filesystem::create_directories(dir);
  for (int layer = 1; layer <= 2; ++layer) {
    std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                     std::to_string(layer) + ".txt");
    std::ofstream out(dir / (std::to_string(layer) + ".txt"));
    std::string line;
    for (int i = 0; i < lines && std::getline(in, line); ++i) out << line << '\n';
  }
}

// The commands a simulated board's log shows it executed, in order (each entry: time, line
// number, command, position, tab-separated).
inline std::vector<std::string> board_log_commands(const std::filesystem::path& log) {
  std::vector<std::string> out;
  std::string text;
  if (!read_text_file(log, text)) return out;
  std::istringstream in(text);
  std::string entry;
  while (std::getline(in, entry)) {
    std::istringstream fields(entry);
    std::string time, number, command;
    std::getline(fields, time, '\t');
    std::getline(fields, number, '\t');
    std::getline(fields, command, '\t');
    out.push_back(command);
  }
  return out;
}

}  // namespace trunnion::testing
