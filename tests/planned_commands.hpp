// A job planned for a profile and prepared as a host streams it: what the link tests feed a
// board.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "host/plan_command.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"

namespace trunnion::testing {

inline std::vector<std::string> planned_commands(const profile::MachineProfile& profile,
                                                 const std::filesystem::path& job) {
  const std::filesystem::path out =
      std::filesystem::temp_directory_path() /
      ("trunnion_planned_" + std::to_string(::getpid()) + "_" + job.filename().string() + ".gcode");
  host::PlanRequest request;
  request.job = job;
  request.gcode_out = out;
  std::ostringstream log, errors;
  EXPECT_EQ(host::plan_job(profile, request, log, errors), 0) << errors.str();
  std::string text;
  EXPECT_TRUE(read_text_file(out, text));
  std::filesystem::remove(out);
  drivers::PreparedGcode prepared = drivers::prepare_gcode(text);
  EXPECT_TRUE(prepared.errors.empty());
  return prepared.commands;
}

// Where the last move leaves X Y Z B C, following every G0/G1's words (the plan is
// absolute; G28 goes to 0).
inline std::array<double, 5> final_joints(const std::vector<std::string>& commands) {
  std::array<double, 5> joints{};
  const std::string letters = "XYZBC";
  for (const std::string& command : commands) {
    if (command == "G28") joints = {};
    if (command.rfind("G1 ", 0) != 0 && command.rfind("G0 ", 0) != 0) continue;
    std::istringstream words(command.substr(3));
    std::string word;
    while (words >> word) {
      const std::size_t k = letters.find(word[0]);
      if (k != std::string::npos) joints[k] = std::stod(word.substr(1));
    }
  }
  return joints;
}

}  // namespace trunnion::testing
