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

#include "drivers/line_streamer.hpp"
#include "host/plan_command.hpp"
#include "host/sim_command.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"
#include "job_test_support.hpp"
#include "jobs/waypoint_job.hpp"
#include "motion/kinematics.hpp"
#include "shipped_profile.hpp"
#include "sim_report.hpp"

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
  // Each print move at the most the feed and the joints' velocities allow: the time the same
  // moves would take if acceleration were free.
  double velocity_limited_print_s = 0.0;
  double tilt_travel_deg = 0.0;
  double c_travel_deg = 0.0;
  std::size_t tool_changes = 0;
  std::size_t longest_line = 0;              // of a command as sent: no comment
  std::vector<motion::ToolPose> print_ends;  // part frame, the active nozzle's tip
};

// Runs the G-code like a Marlin board (G94, F rule: XYZ length, else rotary degrees, else E).
Replay replay(const profile::MachineProfile& profile, const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << path;
  Replay r;
  std::array<double, 5> at{};
  bool known = false;
  bool inverse_time = false;
  int tool = -1;
  std::string line;
  while (std::getline(in, line)) {
    // What the streamer sends: the command without its comment (the header's comment names
    // the job, as long as the job's directory name is).
    r.longest_line = std::max(r.longest_line, drivers::gcode_command(line).size());
    if (line == "G93") inverse_time = true;
    if (line == "G94") inverse_time = false;
    if (line == "T0" || line == "T1") {
      const int next_tool = line[1] - '0';
      if (tool >= 0 && next_tool != tool) ++r.tool_changes;
      tool = next_tool;
    }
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
    // The support nozzle's tip is its offset from where the model nozzle's would be.
    const Eigen::Vector3d offset = tool == 1 && profile.support_extruder
                                       ? profile.support_extruder->offset_mm
                                       : Eigen::Vector3d::Zero();
    const motion::JointPosition a{Eigen::Vector3d(at[0], at[1], at[2]) + offset, at[3] * kDeg,
                                  at[4] * kDeg};
    const motion::JointPosition b{Eigen::Vector3d(next[0], next[1], next[2]) + offset,
                                  next[3] * kDeg, next[4] * kDeg};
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
      r.print_ends.push_back(motion::forward(profile.geometry, b));
      double fastest = (pb - pa).norm() / profile.feeds.model_mm_s;
      for (int k = 0; k < 5; ++k) {
        const double delta = std::abs(next[k] - at[k]) * (k >= 3 ? kDeg : 1.0);
        fastest = std::max(fastest, delta / profile.limits[joints[k]].max_velocity);
      }
      r.velocity_limited_print_s += fastest;
    }
    at = next;
  }
  return r;
}

struct Checked {
  Replay replay;
  nlohmann::json report;
  std::size_t waypoints = 0;
  std::size_t missed = 0;
  double worst_deviation_rad = 0.0;
  double worst_miss_mm = 0.0;
};

// Plans `job`, replays the G-code and checks what holds for every job: the tip on its
// segments, joints within their velocity limits, every waypoint printed in order with the
// nozzle within the deviation bound, and the report agreeing with the replay.
Checked plan_and_check(const profile::MachineProfile& profile, const std::string& job, bool y_up,
                       const std::string& name) {
  Checked c;
  // Per test and process, so that two runs at once do not write each other's files.
  const testing::ScratchDirectory scratch("plan");
  const std::filesystem::path& dir = scratch.path();
  host::PlanRequest request;
  request.job = job;
  request.y_up = y_up;
  request.gcode_out = dir / (name + ".gcode");
  request.report_out = dir / (name + ".json");
  std::ostringstream out, err;
  EXPECT_EQ(host::plan_job(profile, request, out, err), 0) << err.str();

  c.replay = replay(profile, request.gcode_out.string());
  const Replay& r = c.replay;
  // Every point of every print move within the tip tolerance of its straight segment
  // (plus the G-code's own rounding, 0.5 µm and 0.00005°).
  EXPECT_LE(r.max_chord_error_mm, profile.planning.tip_tolerance_mm + 0.001) << name;
  // Marlin's default MAX_CMD_SIZE is 96, and the streamer adds "N<line> " and "*<sum>".
  EXPECT_LE(r.longest_line, 96u - 16u) << name;
  // No joint above its velocity limit, as the board reads the rounded words.
  EXPECT_LE(r.max_velocity_ratio, 1.0 + 1e-9) << name;

  // Every waypoint printed, in order, within 0.05 mm, with the nozzle within the bound.
  std::vector<Diagnostic> errors;
  auto source = host::open_job(profile, request, errors);
  EXPECT_TRUE(source) << format_diagnostics(errors);
  if (!source) return c;
  std::size_t cursor = 0;
  planner::Layer layer;
  while (source->next(layer, errors)) {
    for (const planner::Waypoint& w : layer.waypoints) {
      ++c.waypoints;
      if (w.travel_before) continue;  // reached by travel, printed from onwards
      // The nearest print end ahead (subdivision adds ends between waypoints).
      std::size_t best = r.print_ends.size();
      double best_distance = 0.05;
      // A waypoint that repeats its predecessor (bunnyHead has some 0.1 µm apart) shares its end.
      for (std::size_t k = cursor > 0 ? cursor - 1 : 0;
           k < std::min(r.print_ends.size(), cursor + 64); ++k) {
        const double d = (r.print_ends[k].tip_mm - w.position_mm).norm();
        if (d < best_distance) {
          best_distance = d;
          best = k;
        }
      }
      if (best == r.print_ends.size()) {
        ++c.missed;
        ADD_FAILURE() << name << ": waypoint " << layer.file.string() << ":" << w.source_line
                      << " not printed within 0.05 mm";
        continue;
      }
      c.worst_deviation_rad =
          std::max(c.worst_deviation_rad,
                   std::acos(std::clamp(r.print_ends[best].axis.dot(w.normal), -1.0, 1.0)));
      c.worst_miss_mm = std::max(c.worst_miss_mm, best_distance);
      cursor = std::max(cursor, best + 1);
    }
  }
  EXPECT_EQ(c.missed, 0u) << name;
  EXPECT_LE(c.worst_deviation_rad, profile.planning.max_normal_deviation_rad + 0.5 * kDeg) << name;

  // The report says what the replay measured.
  std::ifstream report_file(*request.report_out);
  c.report = nlohmann::json::parse(report_file);
  const nlohmann::json& report = c.report;
  EXPECT_EQ(report["waypoints"], c.waypoints) << name;
  EXPECT_NEAR(report["estimated_time_s"].get<double>(), r.time_s, 0.002 * r.time_s) << name;
  EXPECT_NEAR(report["time_s"]["print"].get<double>(), r.print_time_s, 0.002 * r.print_time_s)
      << name;
  EXPECT_NEAR(report["rotary_travel_deg"]["c"].get<double>(), r.c_travel_deg,
              0.002 * r.c_travel_deg + 1e-6)
      << name;
  EXPECT_NEAR(report["rotary_travel_deg"]["tilt"].get<double>(), r.tilt_travel_deg,
              0.002 * r.tilt_travel_deg + 1e-6)
      << name;
  EXPECT_EQ(report["tool_changes"], r.tool_changes) << name;
  std::uint64_t binned = 0;
  for (const auto& bin : report["normal_deviation_histogram"])
    binned += bin["waypoints"].get<std::uint64_t>();
  EXPECT_EQ(binned, c.waypoints) << name << ": every waypoint's deviation is counted";
  EXPECT_LE(report["max_tip_error_mm"].get<double>(), profile.planning.tip_tolerance_mm) << name;
  EXPECT_LE(report["normal_deviation_deg"]["max"].get<double>(),
            profile.planning.max_normal_deviation_rad / kDeg + 1e-6)
      << name;
  return c;
}

profile::MachineProfile reference_profile() {
  return testing::shipped_profile("bc-table-reference");
}

TEST(PlanReplay, Model1OnTheReferenceMachineMeetsTheTargets) {
  const profile::MachineProfile profile = reference_profile();
  const Checked c =
      plan_and_check(profile, kSource + "/examples/model_1/waypoint", false, "model_1");
  const Replay& r = c.replay;
  EXPECT_EQ(c.waypoints, 34114u);
  EXPECT_EQ(c.report["layers"], 17);
  EXPECT_EQ(c.report["breaks"], 0);
  // Against the original tool (rotary travel 131,459 deg) and the least velocity-limited
  // print time any plan can have under these limits and this bound, about 1,251 s: the
  // path's own velocity-limited time, and the time with acceleration and junctions.
  EXPECT_LT(r.c_travel_deg, 0.6 * 131459.0);
  EXPECT_LT(r.velocity_limited_print_s, 1.02 * 1251.0);
  EXPECT_LT(r.print_time_s, 1.10 * r.velocity_limited_print_s);
  // The target: the plan within 1.05× of the least velocity-limited time plus the
  // acceleration the limits force (the report's lower bound, docs/trajectory.md). The bound's
  // velocity-limited part is the replay's own, and the replay's time is above the bound.
  const nlohmann::json& least = c.report["least_time"];
  const double print_bound = least["print"]["lower_bound_s"].get<double>();
  const double bound = least["all"]["lower_bound_s"].get<double>();
  EXPECT_NEAR(least["print"]["velocity_limited_s"].get<double>(), r.velocity_limited_print_s,
              0.002 * r.velocity_limited_print_s);
  EXPECT_GE(least["print"]["forced_at_stops_s"].get<double>(), 0.0);
  EXPECT_GE(least["print"]["forced_by_junctions_s"].get<double>(), 0.0);
  EXPECT_GE(r.print_time_s, 0.998 * print_bound);
  EXPECT_LE(r.print_time_s, 1.05 * print_bound);
  EXPECT_LE(r.time_s, 1.05 * bound);
  RecordProperty("least_print_time_s", std::to_string(print_bound));
  RecordProperty("least_time_s", std::to_string(bound));
  RecordProperty("max_chord_error_mm", std::to_string(r.max_chord_error_mm));
  RecordProperty("max_velocity_ratio", std::to_string(r.max_velocity_ratio));
  RecordProperty("worst_waypoint_miss_mm", std::to_string(c.worst_miss_mm));
  RecordProperty("worst_deviation_deg", std::to_string(c.worst_deviation_rad / kDeg));
  RecordProperty("time_s", std::to_string(r.time_s));
  RecordProperty("print_time_s", std::to_string(r.print_time_s));
  RecordProperty("velocity_limited_print_s", std::to_string(r.velocity_limited_print_s));
  RecordProperty("c_travel_deg", std::to_string(r.c_travel_deg));
  RecordProperty("tilt_travel_deg", std::to_string(r.tilt_travel_deg));
}

// The full bunnyHead job of the Reinforced FDM paper, with its support layers, where the
// shared reference data is beside the project (CI has it); without it, a synthetic job of
// the same shape (Y-up files, support layers between model layers).
TEST(PlanReplay, BunnyHeadWithSupportLayers) {
  const profile::MachineProfile profile = reference_profile();
  const std::filesystem::path bunny =
      kSource +
      "/../shared/data/reference/MultiAxis_3DP_MotionPlanning/DataSet/Sorce/bunnyHead/waypoint";
  if (std::filesystem::is_directory(bunny)) {
    const Checked c = plan_and_check(profile, bunny.string(), true, "bunnyHead");
    EXPECT_EQ(c.waypoints, 296168u);
    EXPECT_EQ(c.report["layers"], 250);
    EXPECT_GT(c.replay.tool_changes, 0u);
    EXPECT_GT(c.report["filament_mm"]["support"].get<double>(), 0.0);
    RecordProperty("job", "bunnyHead");
    RecordProperty("time_s", std::to_string(c.replay.time_s));
    RecordProperty("tool_changes", std::to_string(c.replay.tool_changes));
    RecordProperty("worst_deviation_deg", std::to_string(c.worst_deviation_rad / kDeg));
  } else {
    // The same shape of job, made here: Y-up files, support layers between model layers.
    const testing::ScratchDirectory scratch("job");
    const std::filesystem::path& dir = scratch.path();
    for (int layer = 1; layer <= 6; ++layer) {
      const bool support = layer % 2 == 1;
      std::ofstream file(dir / (std::to_string(layer * 100) + (support ? "S" : "") + ".txt"));
      for (int i = 0; i <= 90; ++i) {
        const double a = 2.0 * std::numbers::pi * i / 90.0, tilt = 0.05 * layer;
        // Y-up: height in y, the part frame's y is -z.
        file << 15.0 * std::cos(a) << ' ' << 0.4 * layer << ' ' << -15.0 * std::sin(a) << ' '
             << std::sin(tilt) * std::cos(a) << ' ' << std::cos(tilt) << ' '
             << -std::sin(tilt) * std::sin(a) << '\n';
      }
    }
    const Checked c = plan_and_check(profile, dir.string(), true, "bunny_like");
    EXPECT_EQ(c.waypoints, 6u * 91u);
    EXPECT_EQ(c.replay.tool_changes, 5u);
    EXPECT_GT(c.report["filament_mm"]["support"].get<double>(), 0.0);
    RecordProperty("job", "synthetic (../shared is not beside the project)");
  }
}

// RepRapFirmware's inverse-time G93 on the head-table machine: the replay takes each move's
// time from 1/F and must find the same figures.
TEST(PlanReplay, HeadTableInverseTime) {
  const Checked c = plan_and_check(testing::shipped_profile("head-table"),
                                   kSource + "/examples/model_1/waypoint", false, "head_table");
  EXPECT_EQ(c.waypoints, 34114u);
  EXPECT_GT(c.replay.print_moves, 34000u);
}

TEST(PlanReplay, NativeDemoWithAToolChange) {
  const Checked c =
      plan_and_check(reference_profile(), kSource + "/examples/native_demo", false, "native_demo");
  EXPECT_EQ(c.waypoints, 203u);
  EXPECT_EQ(c.replay.tool_changes, 1u);
  EXPECT_GT(c.report["filament_mm"]["support"].get<double>(), 0.0);
}

TEST(PlanReplay, AFailedPlanLeavesNoGcode) {
  const auto loaded = profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile);
  const testing::ScratchDirectory scratch;
  const std::filesystem::path& dir = scratch.path();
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

namespace trunnion {
namespace {

// `trunnion sim`: the plan printed on the in-process simulated board, every line executed.
TEST(Sim, TheNativeDemoPrintsOnTheSimulatedBoard) {
  const testing::ScratchDirectory scratch;
  const std::filesystem::path& dir = scratch.path();
  host::SimRequest request;
  request.plan.job = kSource + "/examples/native_demo";
  request.plan.report_out = dir / "sim.json";
  request.plan.report_dir = dir / "report";
  request.board_log = dir / "board.log";
  std::ostringstream out, err;
  ASSERT_EQ(host::simulate_job(testing::shipped_profile("bc-table-reference"), request, out, err),
            0)
      << err.str();
  EXPECT_NE(out.str().find("1 tool changes, 0 underruns"), std::string::npos) << out.str();
  std::ifstream report_file(*request.plan.report_out);
  const nlohmann::json report = nlohmann::json::parse(report_file);
  EXPECT_TRUE(report["simulation"]["finished"].get<bool>());
  EXPECT_EQ(report["simulation"]["underruns"], 0);
  // Every streamed line ran once: the log has one entry per command the board executed.
  std::ifstream log(*request.board_log);
  std::size_t entries = 0;
  for (std::string line; std::getline(log, line);) ++entries;
  EXPECT_EQ(entries, report["simulation"]["commands_executed"].get<std::size_t>());
  EXPECT_GE(entries, report["simulation"]["lines"].get<std::size_t>());
  EXPECT_GT(report["simulation"]["board_time_s"].get<double>(),
            0.9 * report["estimated_time_s"].get<double>());
  // The dry-run report was written after the board ran: its summary has the board's figures.
  std::string html;
  ASSERT_TRUE(read_text_file(dir / "report" / "index.html", html));
  for (const char* key : {"board_time_s", "underruns", "resends", "limit_errors"}) {
    const std::string cell = std::string("data-key=\"simulation.") + key + "\" data-value=\"";
    const std::size_t at = html.find(cell);
    ASSERT_NE(at, std::string::npos) << key;
    const double shown = std::stod(html.substr(at + cell.size()));
    EXPECT_DOUBLE_EQ(shown, report["simulation"][key].get<double>()) << key;
  }
  EXPECT_EQ(html.find("n/a (planned only"), std::string::npos);
}

// The board's own planner (Marlin's feed rule, its acceleration and junction deviation, an
// independent model) takes about the time the plan asked for: the F words carry the
// trajectory's durations. Heating is the board's and not in the plan.
TEST(Sim, Model1TakesThePlannedTimeOnTheBoard) {
  const testing::SimOutcome sim =
      testing::simulate_model_1(testing::shipped_profile("bc-table-reference"));
  ASSERT_FALSE(sim.report.is_null());
  RecordProperty("board_moving_over_planned", std::to_string(sim.moving_s / sim.planned_s));
  EXPECT_GT(sim.report["simulation"]["heater_wait_s"].get<double>(), 0.0);
  EXPECT_GT(sim.moving_s, 0.97 * sim.planned_s);
  EXPECT_LT(sim.moving_s, 1.05 * sim.planned_s);
  EXPECT_EQ(sim.report["simulation"]["underruns"], 0);
}

}  // namespace
}  // namespace trunnion
