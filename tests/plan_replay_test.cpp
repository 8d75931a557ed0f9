// The plan checked from the outside: its G-code is replayed through forward kinematics the
// way a board would run it (joints interpolated linearly, each move taking the time its F
// gives under the firmware's feed rule), and the figures are compared with the job and the
// report. Nothing here uses the planner's own bookkeeping.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>

#include "host/plan_command.hpp"
#include "machine_profiles/line_numbers.hpp"
#include "motion/kinematics.hpp"
#include "planner/waypoint_job.hpp"

namespace trunnion {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSource = TRUNNION_SOURCE_DIR;

struct Replay {
  std::size_t print_moves = 0;
  double max_chord_error_mm = 0.0;
  double max_velocity_ratio = 0.0;  // worst joint speed / its limit
  double time_s = 0.0;
  double print_time_s = 0.0;
  double tilt_travel_deg = 0.0;
  double c_travel_deg = 0.0;
  std::vector<motion::JointPosition> print_ends;
};

// Runs the G-code like a Marlin board (G94, F rule: XYZ length, else rotary degrees, else E).
Replay replay(const profile::MachineProfile& profile, const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << path;
  Replay r;
  std::array<double, 5> at{};
  bool known = false;
  bool inverse_time = false;
  std::string line;
  while (std::getline(in, line)) {
    if (line == "G93") inverse_time = true;
    if (line == "G94") inverse_time = false;
    if (line.rfind("G1 ", 0) != 0) continue;
    std::array<double, 5> next = at;
    double e = 0.0, f = 0.0;
    std::istringstream words(line.substr(3));
    std::string w;
    const std::string letters = std::string("XYZ") + profile::tilt_letter(profile) + "C";
    while (words >> w) {
      const double v = std::stod(w.substr(1));
      if (w[0] == 'E')
        e = v;
      else if (w[0] == 'F')
        f = v;
      else
        next[letters.find(w[0])] = v;
    }
    if (!known) {
      at = next;
      known = true;
      continue;
    }
    double linear = 0.0, angular = 0.0;
    for (int k = 0; k < 3; ++k) linear += (next[k] - at[k]) * (next[k] - at[k]);
    for (int k = 3; k < 5; ++k) angular += (next[k] - at[k]) * (next[k] - at[k]);
    const double length = linear > 0    ? std::sqrt(linear)
                          : angular > 0 ? std::sqrt(angular)
                                        : std::abs(e);
    const double seconds = inverse_time ? 60.0 / f : 60.0 * length / f;
    r.time_s += seconds;
    r.tilt_travel_deg += std::abs(next[3] - at[3]);
    r.c_travel_deg += std::abs(next[4] - at[4]);
    if (e > 0.0 && linear + angular > 0.0) r.print_time_s += seconds;
    const std::array<motion::Joint, 5> joints = {motion::Joint::x, motion::Joint::y,
                                                 motion::Joint::z, motion::Joint::tilt,
                                                 motion::Joint::c};
    for (int k = 0; k < 5; ++k) {
      const double delta = std::abs(next[k] - at[k]) * (k >= 3 ? kDeg : 1.0);
      r.max_velocity_ratio =
          std::max(r.max_velocity_ratio, delta / seconds / profile.limits[joints[k]].max_velocity);
    }
    const motion::JointPosition a{{at[0], at[1], at[2]}, at[3] * kDeg, at[4] * kDeg};
    const motion::JointPosition b{{next[0], next[1], next[2]}, next[3] * kDeg, next[4] * kDeg};
    if (e > 0.0 && linear + angular > 0.0) {
      ++r.print_moves;
      const Eigen::Vector3d pa = motion::forward(profile.geometry, a).tip_mm;
      const Eigen::Vector3d pb = motion::forward(profile.geometry, b).tip_mm;
      for (int k = 1; k < 16; ++k) {
        const double s = k / 16.0;
        const motion::JointPosition j{a.linear_mm + s * (b.linear_mm - a.linear_mm),
                                      a.tilt_rad + s * (b.tilt_rad - a.tilt_rad),
                                      a.c_rad + s * (b.c_rad - a.c_rad)};
        const Eigen::Vector3d p = motion::forward(profile.geometry, j).tip_mm;
        const Eigen::Vector3d ab = pb - pa;
        const double t = std::clamp((p - pa).dot(ab) / std::max(ab.squaredNorm(), 1e-30), 0.0, 1.0);
        r.max_chord_error_mm = std::max(r.max_chord_error_mm, (p - (pa + t * ab)).norm());
      }
      r.print_ends.push_back(b);
    }
    at = next;
  }
  return r;
}

TEST(PlanReplay, Model1OnTheReferenceMachineMeetsTheTargets) {
  const auto loaded = profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  const profile::MachineProfile& profile = *loaded.profile;
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_plan_replay";
  std::filesystem::create_directories(dir);
  host::PlanRequest request;
  request.job = kSource + "/examples/model_1/waypoint";
  request.gcode_out = dir / "model_1.gcode";
  request.report_out = dir / "model_1.json";
  std::ostringstream out, err;
  ASSERT_EQ(host::plan_job(profile, request, out, err), 0) << err.str();

  const Replay r = replay(profile, request.gcode_out.string());
  // Every point of every print move within the tip tolerance of its straight segment
  // (plus the G-code's own rounding, 0.5 µm and 0.00005°).
  EXPECT_LE(r.max_chord_error_mm, profile.planning.tip_tolerance_mm + 0.001);
  // No joint above its velocity limit, as the board reads the rounded words.
  EXPECT_LE(r.max_velocity_ratio, 1.0 + 1e-9);

  // Every waypoint printed, in order, within 0.05 mm, with the nozzle within the bound.
  std::vector<Diagnostic> errors;
  auto job = planner::WaypointJob::open(request.job, {}, errors);
  ASSERT_TRUE(job);
  std::size_t cursor = 0, missed = 0, waypoints = 0;
  double worst_deviation = 0.0;
  double worst_miss_mm = 0.0;
  planner::Layer layer;
  while (job->next(layer, errors)) {
    for (const planner::Waypoint& w : layer.waypoints) {
      ++waypoints;
      if (w.travel_before) continue;  // reached by travel, printed from onwards
      // The nearest print end ahead (subdivision adds ends between waypoints).
      std::size_t best = r.print_ends.size();
      double best_distance = 0.05;
      for (std::size_t k = cursor; k < std::min(r.print_ends.size(), cursor + 64); ++k) {
        const double d =
            (motion::forward(profile.geometry, r.print_ends[k]).tip_mm - w.position_mm).norm();
        if (d < best_distance) {
          best_distance = d;
          best = k;
        }
      }
      const bool found = best < r.print_ends.size();
      if (found) {
        const motion::ToolPose pose = motion::forward(profile.geometry, r.print_ends[best]);
        worst_deviation =
            std::max(worst_deviation, std::acos(std::clamp(pose.axis.dot(w.normal), -1.0, 1.0)));
        worst_miss_mm = std::max(worst_miss_mm, best_distance);
        cursor = best + 1;
      }
      if (!found) ++missed;
    }
  }
  EXPECT_EQ(waypoints, 34114u);
  EXPECT_EQ(missed, 0u);
  EXPECT_LE(worst_deviation, profile.planning.max_normal_deviation_rad + 0.5 * kDeg);

  // The report says what the replay measured.
  std::ifstream report_file(*request.report_out);
  const nlohmann::json report = nlohmann::json::parse(report_file);
  EXPECT_EQ(report["waypoints"], 34114);
  EXPECT_EQ(report["layers"], 17);
  EXPECT_EQ(report["breaks"], 0);
  EXPECT_NEAR(report["estimated_time_s"].get<double>(), r.time_s, 0.002 * r.time_s);
  EXPECT_NEAR(report["time_s"]["print"].get<double>(), r.print_time_s, 0.002 * r.print_time_s);
  EXPECT_NEAR(report["rotary_travel_deg"]["c"].get<double>(), r.c_travel_deg,
              0.002 * r.c_travel_deg);
  EXPECT_NEAR(report["rotary_travel_deg"]["tilt"].get<double>(), r.tilt_travel_deg,
              0.002 * r.tilt_travel_deg);
  EXPECT_LE(report["max_tip_error_mm"].get<double>(), profile.planning.tip_tolerance_mm);
  EXPECT_LE(report["normal_deviation_deg"]["max"].get<double>(), 6.0 + 1e-6);
  // Against the original tool (rotary travel 131,459 deg) and the least velocity-limited
  // print time any plan can have under these limits and this bound, about 1,251 s.
  EXPECT_LT(r.c_travel_deg, 0.6 * 131459.0);
  EXPECT_LT(r.print_time_s, 1.02 * 1251.0);
  EXPECT_LT(r.time_s, 1.05 * 1251.0);
  RecordProperty("max_chord_error_mm", std::to_string(r.max_chord_error_mm));
  RecordProperty("max_velocity_ratio", std::to_string(r.max_velocity_ratio));
  RecordProperty("worst_waypoint_miss_mm", std::to_string(worst_miss_mm));
  RecordProperty("worst_deviation_deg", std::to_string(worst_deviation / kDeg));
  RecordProperty("time_s", std::to_string(r.time_s));
  RecordProperty("print_time_s", std::to_string(r.print_time_s));
  RecordProperty("c_travel_deg", std::to_string(r.c_travel_deg));
  RecordProperty("tilt_travel_deg", std::to_string(r.tilt_travel_deg));
}

TEST(PlanReplay, AFailedPlanLeavesNoGcode) {
  const auto loaded = profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile);
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_plan_fail";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "job");
  // Layer 2 dips below the platform (part origin 40.5 mm above it).
  std::ofstream(dir / "job" / "1.txt") << "0 0 0.3 0 0 1\n1 0 0.3 0 0 1\n";
  std::ofstream(dir / "job" / "2.txt") << "0 0 0.6 0 0 1\n1 0 -41 0 0 1\n";
  host::PlanRequest request;
  request.job = dir / "job";
  request.gcode_out = dir / "out.gcode";
  std::ostringstream out, err;
  EXPECT_EQ(host::plan_job(*loaded.profile, request, out, err), 1);
  EXPECT_NE(err.str().find("2.txt:2: waypoint is 0.500 mm below the platform"), std::string::npos)
      << err.str();
  EXPECT_FALSE(std::filesystem::exists(request.gcode_out));
  EXPECT_FALSE(std::filesystem::exists(dir / "out.gcode.partial"));
}

}  // namespace
}  // namespace trunnion
