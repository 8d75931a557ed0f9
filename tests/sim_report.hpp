// `trunnion sim` of model_1 on a profile, its JSON report read back: what the tests that
// compare the board's time with the plan's share.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "host/sim_command.hpp"

namespace trunnion::testing {

struct SimOutcome {
  nlohmann::json report;   // empty when the simulation failed (the failure is recorded)
  std::string out;         // what `trunnion sim` printed
  double moving_s = 0.0;   // board time without heating
  double planned_s = 0.0;  // the plan's estimate
};

// `job` relative to the source tree.
inline SimOutcome simulate_model_1(const profile::MachineProfile& profile,
                                   const std::string& job = "examples/model_1/waypoint") {
  SimOutcome outcome;
  const auto dir = std::filesystem::temp_directory_path() /
                   ("trunnion_sim_" + std::filesystem::path(job).filename().string() + "_" +
                    profile.name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  host::SimRequest request;
  request.plan.job = std::string(TRUNNION_SOURCE_DIR) + "/" + job;
  request.plan.report_out = dir / "sim.json";
  std::ostringstream out, err;
  const int status = host::simulate_job(profile, request, out, err);
  outcome.out = out.str();
  EXPECT_EQ(status, 0) << err.str();
  if (status == 0) {
    std::ifstream report_file(*request.plan.report_out);
    outcome.report = nlohmann::json::parse(report_file);
    outcome.moving_s = outcome.report["simulation"]["board_time_s"].get<double>() -
                       outcome.report["simulation"]["heater_wait_s"].get<double>();
    outcome.planned_s = outcome.report["estimated_time_s"].get<double>();
  }
  std::filesystem::remove_all(dir);
  return outcome;
}

}  // namespace trunnion::testing
