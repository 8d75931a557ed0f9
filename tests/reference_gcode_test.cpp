// The original BC-table tool's own G-code for model_1 (layers 1-3), run through our
// kinematics with the bc-table-reference profile, must land on the job's waypoints.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "io/line_numbers.hpp"
#include "machine_profiles/profile.hpp"
#include "motion/kinematics.hpp"

namespace trunnion {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSource = TRUNNION_SOURCE_DIR;

struct Waypoint {
  Eigen::Vector3d position;
  Eigen::Vector3d normal;
};

std::vector<Waypoint> read_waypoints(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << path;
  std::vector<Waypoint> points;
  std::string line;
  while (std::getline(in, line)) {
    if (is_blank_or_comment(line)) continue;
    std::array<double, 6> v{};
    EXPECT_EQ(parse_numbers(line, v), "") << path;
    points.push_back({{v[0], v[1], v[2]}, Eigen::Vector3d(v[3], v[4], v[5]).normalized()});
  }
  return points;
}

// The G1 moves that carry all of X Y Z B C.
std::vector<motion::JointPosition> read_reference_moves(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << path;
  std::vector<motion::JointPosition> moves;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("G1 X", 0) != 0) continue;
    std::istringstream words(line.substr(3));
    std::string word;
    std::array<double, 5> xyzbc{};
    int seen = 0;
    while (words >> word) {
      const std::string letters = "XYZBC";
      const auto index = letters.find(word[0]);
      if (index == std::string::npos) continue;
      xyzbc[index] = std::stod(word.substr(1));
      seen |= 1 << index;
    }
    EXPECT_EQ(seen, 0b11111) << line;
    moves.push_back({{xyzbc[0], xyzbc[1], xyzbc[2]}, xyzbc[3] * kDeg, xyzbc[4] * kDeg});
  }
  return moves;
}

TEST(ReferenceGcode, JointsOfTheOriginalToolReproduceModel1Layers1To3) {
  const auto loaded = profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  const auto moves =
      read_reference_moves(kSource + "/tests/data/model_1_gcode/model_1_Gcode.first3layers.txt");

  std::vector<Waypoint> waypoints;
  for (const char* layer : {"1", "2", "3"}) {
    const auto points = read_waypoints(kSource + "/examples/model_1/waypoint/" + layer + ".txt");
    waypoints.insert(waypoints.end(), points.begin(), points.end());
  }
  ASSERT_EQ(waypoints.size(), 594u + 1106u + 1484u);
  ASSERT_EQ(moves.size(), waypoints.size());

  double worst = 0.0;
  std::size_t worst_index = 0;
  for (std::size_t i = 0; i < moves.size(); ++i) {
    const motion::ToolPose pose = motion::forward(loaded.profile->geometry, moves[i]);
    const double error = (pose.tip_mm - waypoints[i].position).norm();
    if (error > worst) {
      worst = error;
      worst_index = i;
    }
  }
  EXPECT_LT(worst, 0.002) << "worst at G1 move " << worst_index;
  RecordProperty("max_position_error_mm", std::to_string(worst));
}

}  // namespace
}  // namespace trunnion
