// The klipper dialect: the G-code writer's rules for Klipper (docs/gcode.md, "Klipper") and the
// planned model_1 against what Klipper's own batch mode made of it (tests/data/klipper/).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "host/plan_command.hpp"
#include "host/sim_command.hpp"
#include "motion/units.hpp"
#include "planner/gcode_writer.hpp"
#include "tests/job_test_support.hpp"
#include "tests/shipped_profile.hpp"

namespace trunnion {
namespace {

const std::string kSource = TRUNNION_SOURCE_DIR;
using motion::kRadiansPerDegree;

profile::MachineProfile klipper_profile() {
  profile::MachineProfile profile = testing::shipped_profile("bc-table-reference");
  profile.board.dialect = profile::Dialect::klipper;
  return profile;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// The words of a G1 line: letter -> value.
std::map<char, double> words(const std::string& line) {
  std::map<char, double> w;
  std::istringstream in(line.substr(3));
  for (std::string word; in >> word;) w[word[0]] = std::stod(word.substr(1));
  return w;
}

planner::Move move_to(double x, double y, double z, double b_deg, double c_deg, double e,
                      double seconds) {
  planner::Move m;
  m.end.linear_mm = {x, y, z};
  m.end.tilt_rad = b_deg * kRadiansPerDegree;
  m.end.c_rad = c_deg * kRadiansPerDegree;
  m.extrusion_mm = e;
  m.duration_s = seconds;
  return m;
}

TEST(KlipperProfile, TheDialectIsReadAndNamed) {
  std::ifstream file(kSource + "/machine_profiles/bc-table-reference.yaml");
  std::string text((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  const std::size_t at = text.find("dialect: marlin");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 15, "dialect: klipper");
  const profile::LoadResult loaded = profile::parse_profile(text, "klipper.yaml");
  ASSERT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  EXPECT_EQ(loaded.profile->board.dialect, profile::Dialect::klipper);
  EXPECT_EQ(profile::dialect_name(profile::Dialect::klipper), "klipper");
}

// There is no simulated Klipper board: trunnion sim says so instead of timing Klipper's G-code
// on the Marlin board.
TEST(KlipperProfile, SimRefusesTheDialectClearly) {
  host::SimRequest request;
  request.plan.job = kSource + "/examples/native_demo";
  std::ostringstream out, err;
  EXPECT_EQ(host::simulate_job(klipper_profile(), request, out, err), 1);
  EXPECT_NE(err.str().find("no simulated board for the klipper dialect"), std::string::npos)
      << err.str();
}

TEST(KlipperGcode, RegistersTheRotariesAndWritesNoFeedMode) {
  const profile::MachineProfile profile = klipper_profile();
  std::ostringstream out;
  planner::GcodeWriter writer(profile, out);
  writer.begin("job");
  writer.end();
  const std::vector<std::string> lines = lines_of(out.str());
  for (const std::string& line : lines) {
    EXPECT_NE(line, "G93");  // Klipper has neither
    EXPECT_NE(line, "G94");
  }
  // Unregistered first (Klipper refuses a second registration), then with the joint's limits.
  const std::vector<std::string> expected = {
      "MANUAL_STEPPER STEPPER=b GCODE_AXIS=",
      "MANUAL_STEPPER STEPPER=b GCODE_AXIS=B LIMIT_VELOCITY=90 LIMIT_ACCEL=1350 "
      "INSTANTANEOUS_CORNER_VELOCITY=22.5",
      "MANUAL_STEPPER STEPPER=c GCODE_AXIS=",
      "MANUAL_STEPPER STEPPER=c GCODE_AXIS=C LIMIT_VELOCITY=90 LIMIT_ACCEL=1350 "
      "INSTANTANEOUS_CORNER_VELOCITY=22.5"};
  const auto g28 = std::find(lines.begin(), lines.end(), "G28");
  ASSERT_NE(g28, lines.end());
  ASSERT_GE(lines.end() - g28, 6);
  EXPECT_EQ(std::vector<std::string>(g28 + 2, g28 + 6), expected);
}

TEST(KlipperGcode, WithoutXyzTheFeedSpansTheLargestExtraAxisStep) {
  const profile::MachineProfile profile = klipper_profile();
  std::ostringstream out;
  planner::GcodeWriter writer(profile, out);
  writer.begin("job");
  writer.move(move_to(10, 20, 30, 0, 0, 0, 0));  // the untimed first move
  // Only B and C turn, and E feeds: Klipper's move_d is max(|dE|, |dB|, |dC|) = 12 degrees,
  // over 0.5 s: F = 1440 (Marlin's rule would take sqrt(5^2 + 12^2) = 13 degrees).
  writer.move(move_to(10, 20, 30, 5, -12, 0.5, 0.5));
  // E alone: its length, 3 mm in 0.1 s.
  writer.move(move_to(10, 20, 30, 5, -12, 3, 0.1));
  const std::vector<std::string> lines = lines_of(out.str());
  ASSERT_GE(lines.size(), 3u);
  const std::string& rotary = lines[lines.size() - 2];
  EXPECT_EQ(rotary.rfind("G1 B5 C-12 E0.5 ", 0), 0u) << rotary;
  EXPECT_NEAR(words(rotary).at('F'), 1440.0, 0.01) << rotary;
  EXPECT_NEAR(words(lines.back()).at('F'), 1800.0, 0.01) << lines.back();
}

TEST(KlipperGcode, TheFeedIsTheCruiseSpeedWithinEveryJointsLimit) {
  const profile::MachineProfile profile = klipper_profile();
  std::ostringstream out;
  planner::GcodeWriter writer(profile, out);
  writer.begin("job");
  writer.move(move_to(0, 0, 0, 0, 0, 0, 0));
  // 10 mm of X in 0.2 s, cruising at 1.25x the mean: 62.5 mm/s, F 3750.
  planner::Move cruise = move_to(10, 0, 0, 0, 0, 0, 0.2);
  cruise.peak_over_mean_speed = 1.25;
  writer.move(cruise);
  // 10 mm of X in 0.11 s cruising at 1.2x the mean would be 109 mm/s: X's 100 mm/s caps it.
  planner::Move capped = move_to(20, 0, 0, 0, 0, 0, 0.11);
  capped.peak_over_mean_speed = 1.2;
  writer.move(capped);
  const std::vector<std::string> lines = lines_of(out.str());
  EXPECT_NEAR(words(lines[lines.size() - 2]).at('F'), 3750.0, 0.01);
  EXPECT_NEAR(words(lines.back()).at('F'), 6000.0, 0.01);
}

// Klippy's pseudo-terminal: plain lines (it skips N words and ignores checksums), one ok
// each; `!! <error>` comes before the ok of a refused command. A job stops there (the default);
// a script (stop_on_board_error off) runs to its end and lists the error.
TEST(KlipperStream, PlainLinesAndARefusedCommandIsABoardError) {
  for (const bool stop : {true, false}) {
    drivers::StreamerConfig config = drivers::klipper_streamer();
    config.stop_on_board_error = stop;
    drivers::LineStreamer streamer({"G28", "G1 X1 F600", "G1 X2"}, config);
    EXPECT_EQ(streamer.next_bytes(0.0), "M110\n");  // until Klippy answers
    streamer.on_reply("ok", 0.1);
    EXPECT_EQ(streamer.next_bytes(0.1), "G28\nG1 X1 F600\nG1 X2\n");
    streamer.on_reply("ok", 0.2);
    streamer.on_reply("// Klipper state: Ready", 0.2);
    streamer.on_reply("!! Move out of range: 1.000 0.000 0.000 [0.000]", 0.3);
    streamer.on_reply("ok", 0.3);
    streamer.on_reply("ok", 0.4);
    EXPECT_EQ(streamer.state(), stop ? drivers::StreamState::failed : drivers::StreamState::done);
    EXPECT_EQ(streamer.confirmed_lines(), stop ? 1u : 3u);
    ASSERT_EQ(streamer.board_errors().size(), 1u);
    EXPECT_NE(streamer.board_errors()[0].find("Move out of range"), std::string::npos);
  }
}

// Real Klippy's answers (tests/data/klipper/pty_transcript.txt) to a short job, replayed to the
// streamer in order as it sends, as a script (it runs on past a refusal): every line confirmed,
// the three refusals listed as board errors, the `//` information and M105's `ok T0:...` taken
// as Klipper means them.
TEST(KlipperStream, ReplaysKlippysRecordedAnswers) {
  std::ifstream file(kSource + "/tests/data/klipper/pty_transcript.txt");
  std::vector<std::string> commands;
  std::vector<std::vector<std::string>> replies;  // per command, M110 first
  for (std::string line; std::getline(file, line);) {
    if (line.rfind("> ", 0) == 0) {
      commands.push_back(line.substr(2));
      replies.emplace_back();
    } else if (line.rfind("< ", 0) == 0 && !replies.empty()) {
      replies.back().push_back(line.substr(2));
    }
  }
  ASSERT_GE(commands.size(), 20u);
  ASSERT_EQ(commands.front(), "M110");  // the streamer's own handshake
  drivers::StreamerConfig config = drivers::klipper_streamer();
  config.stop_on_board_error = false;
  drivers::LineStreamer streamer(std::vector<std::string>(commands.begin() + 1, commands.end()),
                                 config);
  std::size_t sent = 0, answered = 0;
  double now = 0.0;
  while (streamer.state() == drivers::StreamState::streaming && answered < replies.size()) {
    const std::string bytes = streamer.next_bytes(now);
    for (std::size_t at = 0; (at = bytes.find('\n', at)) != std::string::npos; ++at) ++sent;
    ASSERT_LT(answered, sent) << "the streamer waits for nothing";
    for (const std::string& reply : replies[answered]) streamer.on_reply(reply, now);
    ++answered;
    now += 0.01;
  }
  EXPECT_EQ(sent, commands.size());  // each line once, plain
  EXPECT_EQ(streamer.state(), drivers::StreamState::done) << streamer.failure();
  EXPECT_EQ(streamer.confirmed_lines(), commands.size() - 1);
  ASSERT_EQ(streamer.board_errors().size(), 3u);
  EXPECT_NE(streamer.board_errors()[0].find("!! Must unregister axis first"), std::string::npos);
  EXPECT_NE(streamer.board_errors()[1].find("!! Move out of range: 500.000"), std::string::npos);
  EXPECT_NE(streamer.board_errors()[2].find("!! Move out of range: -24.916"), std::string::npos);
}

TEST(KlipperStream, AShutdownStopsTheStream) {
  drivers::LineStreamer streamer({"G28", "G1 X1 F600"}, drivers::klipper_streamer());
  streamer.next_bytes(0.0);
  streamer.on_reply("ok", 0.1);
  streamer.next_bytes(0.1);
  streamer.on_reply("!! Shutdown due to webhooks request", 0.2);
  EXPECT_EQ(streamer.state(), drivers::StreamState::failed);
  EXPECT_NE(streamer.failure().find("Shutdown"), std::string::npos) << streamer.failure();
  EXPECT_EQ(streamer.next_bytes(0.3), "");
}

// What Klipper 84104bbb made of the planned model_1 (scripts/peer-klipper.sh --record):
// each stepper's step position at each layer end and the time of the last step.
TEST(KlipperBatch, Model1LayerEndsAreWhereKlippersStepsWere) {
  const nlohmann::json recorded =
      nlohmann::json::parse(std::ifstream(kSource + "/tests/data/klipper/model_1.json"));
  const profile::MachineProfile profile = klipper_profile();
  const testing::ScratchDirectory scratch("klipper");
  host::PlanRequest request;
  request.job = kSource + "/examples/model_1/waypoint";
  request.gcode_out = scratch.path() / "model_1.gcode";
  request.report_out = scratch.path() / "model_1.json";
  std::ostringstream out, err;
  ASSERT_EQ(host::plan_job(profile, request, out, err), 0) << err.str();
  const nlohmann::json report = nlohmann::json::parse(std::ifstream(*request.report_out));

  // The joints as Klipper reads the G-code at each layer end (absolute words, relative E),
  // and every G1 against the joints' limits under Klipper's rule: each axis moves
  // |delta| / move_d of F, move_d the XYZ length, else the largest extra-axis step.
  std::ifstream gcode(request.gcode_out);
  std::map<char, double> position = {{'X', 0}, {'Y', 0}, {'Z', 0}, {'B', 0}, {'C', 0}, {'E', 0}};
  std::vector<std::map<char, double>> layer_ends;
  double worst_velocity_ratio = 0.0;
  bool first_move = true;
  for (std::string line; std::getline(gcode, line);) {
    if ((line.rfind(";LAYER:", 0) == 0 && line.rfind(";LAYER:0 ", 0) != 0) ||
        line.rfind("; end", 0) == 0) {
      layer_ends.push_back(position);
    }
    if (line.rfind("G1 ", 0) != 0) continue;
    const std::map<char, double> w = words(line);
    std::map<char, double> delta;
    for (const auto& [letter, value] : w) {
      if (letter == 'F') continue;
      delta[letter] = letter == 'E' ? value : value - position[letter];
      position[letter] = letter == 'E' ? position[letter] + value : value;
    }
    if (first_move) {
      first_move = false;  // at the travel feed, from wherever homing left the head
      continue;
    }
    const double xyz = std::hypot(delta['X'], delta['Y'], delta['Z']);
    const double move_d =
        xyz > 0.0 ? xyz
                  : std::max({std::abs(delta['B']), std::abs(delta['C']), std::abs(delta['E'])});
    const double speed = w.at('F') / 60.0;
    const std::pair<char, motion::Joint> joints[] = {{'X', motion::Joint::x},
                                                     {'Y', motion::Joint::y},
                                                     {'Z', motion::Joint::z},
                                                     {'B', motion::Joint::tilt},
                                                     {'C', motion::Joint::c}};
    for (const auto& [letter, joint] : joints) {
      const double unit = letter == 'B' || letter == 'C' ? kRadiansPerDegree : 1.0;
      const double velocity = std::abs(delta[letter]) / move_d * speed * unit;
      worst_velocity_ratio =
          std::max(worst_velocity_ratio, velocity / profile.limits[joint].max_velocity);
    }
  }
  EXPECT_LE(worst_velocity_ratio, 1.0 + 1e-9);

  // Markers: [0] after G28, [1] after the first (untimed) move, then each layer's end.
  const nlohmann::json& markers = recorded.at("markers");
  ASSERT_EQ(layer_ends.size(), report.at("layers").get<std::size_t>());
  ASSERT_EQ(markers.size(), layer_ends.size() + 2);
  const nlohmann::json& steps_per_unit = recorded.at("steppers");
  const std::pair<const char*, char> steppers[] = {{"stepper_x", 'X'}, {"stepper_y", 'Y'},
                                                   {"stepper_z", 'Z'}, {"b", 'B'},
                                                   {"c", 'C'},         {"extruder", 'E'}};
  for (std::size_t layer = 0; layer < layer_ends.size(); ++layer) {
    for (const auto& [stepper, letter] : steppers) {
      const double klipper_steps = markers[layer + 2].at("steps").at(stepper).get<double>();
      const double planned_steps =
          layer_ends[layer].at(letter) * steps_per_unit.at(stepper).get<double>();
      EXPECT_LE(std::abs(klipper_steps - planned_steps), 1.0)
          << stepper << " at the end of layer " << layer;
    }
  }

  // Klipper's print time: its last step, counted from the end of the untimed first move.
  const double klipper_s =
      recorded.at("last_step_time_s").get<double>() - markers[1].at("time_s").get<double>();
  const double planned_s = report.at("estimated_time_s").get<double>();
  EXPECT_NEAR(klipper_s / planned_s, 1.0, 0.02) << klipper_s << " s against " << planned_s;
}

}  // namespace
}  // namespace trunnion
