#include "machine_profiles/profile.hpp"

#include <gtest/gtest.h>

#include <numbers>
#include <string>

#include "drivers/board_profile.hpp"
#include "motion/trajectory.hpp"
#include "sim/profile_boards.hpp"

namespace trunnion::profile {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSource = TRUNNION_SOURCE_DIR;

MachineProfile load_shipped(const std::string& name) {
  LoadResult result = load_profile(kSource + "/machine_profiles/" + name + ".yaml");
  EXPECT_TRUE(result.profile) << format_diagnostics(result.errors);
  return result.profile.value_or(MachineProfile{});
}

// The minimal valid profile; tests break one thing at a time in copies of it.
const std::string kMinimal = R"(name: minimal
kinematics:
  type: table-table
  tilt_axis: B
joints:
  x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }
  y: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }
  z: { min: 0, max: 200, max_velocity: 100, max_acceleration: 1000 }
  b: { min: -90, max: 90, max_velocity: 90, max_acceleration: 900 }
  c: { continuous: true, max_velocity: 90, max_acceleration: 900 }
extruders:
  model: { nozzle_diameter: 0.4 }
board:
  dialect: marlin
)";

std::vector<std::string> messages(const LoadResult& result) {
  std::vector<std::string> lines;
  for (const Diagnostic& d : result.errors) lines.push_back(format_diagnostic(d));
  return lines;
}

TEST(Profile, ShippedProfilesLoadWithTheirGeometry) {
  const MachineProfile bc = load_shipped("bc-table-reference");
  EXPECT_EQ(bc.geometry.type, motion::KinematicsType::table_table);
  EXPECT_EQ(bc.geometry.tilt_axis, motion::TiltAxis::b_about_y);
  EXPECT_DOUBLE_EQ(bc.geometry.part_origin_mm.z(), 40.5);
  EXPECT_NEAR(bc.limits[motion::Joint::c].max_velocity, 90.0 * kDeg, 1e-15);
  EXPECT_TRUE(bc.limits[motion::Joint::c].continuous);
  EXPECT_NEAR(bc.planning.singular_cone_rad, 6.0 * kDeg, 1e-15);
  EXPECT_DOUBLE_EQ(bc.feeds.model_mm_s, 25.0);
  EXPECT_EQ(tilt_letter(bc), 'B');

  const MachineProfile ac = load_shipped("ac-table-trt");
  EXPECT_EQ(ac.geometry.tilt_axis, motion::TiltAxis::a_about_x);
  EXPECT_EQ(tilt_letter(ac), 'A');
  const Eigen::Vector3d offset = ac.geometry.tilt_axis_point_mm - ac.geometry.c_axis_point_mm;
  EXPECT_NE(offset.y(), 0.0);
  EXPECT_NE(offset.z(), 0.0);
  for (int i = 0; i < 3; ++i) EXPECT_NE(ac.geometry.c_axis_point_mm[i], 0.0);
  ASSERT_TRUE(ac.gpio.estop);
  EXPECT_TRUE(ac.gpio.estop->active_low);
  EXPECT_EQ(ac.gpio.estop->line, 17u);
  EXPECT_EQ(ac.board.baud, 250000u);

  const MachineProfile head = load_shipped("head-table");
  EXPECT_EQ(head.geometry.type, motion::KinematicsType::head_table);
  EXPECT_DOUBLE_EQ(head.geometry.tool_length_mm, 77.36);
  EXPECT_EQ(head.board.dialect, Dialect::reprapfirmware);

  const MachineProfile cartesian = load_shipped("cartesian");
  EXPECT_EQ(cartesian.geometry.type, motion::KinematicsType::cartesian);
  EXPECT_EQ(cartesian.board.dialect, Dialect::grblhal);
  ASSERT_TRUE(cartesian.support_extruder);
  EXPECT_DOUBLE_EQ(cartesian.support_extruder->offset_mm.x(), 18.0);
}

TEST(Profile, MinimalProfileGetsTheDocumentedDefaults) {
  const LoadResult result = parse_profile(kMinimal, "minimal.yaml");
  ASSERT_TRUE(result.profile) << format_diagnostics(result.errors);
  const MachineProfile& p = *result.profile;
  EXPECT_NEAR(p.planning.singular_cone_rad, 6.0 * kDeg, 1e-15);
  EXPECT_NEAR(p.planning.max_normal_deviation_rad, 6.0 * kDeg, 1e-15);
  EXPECT_DOUBLE_EQ(p.planning.tip_tolerance_mm, 0.01);
  EXPECT_EQ(p.geometry.tilt_sense, motion::RotationSense::right_handed);
  EXPECT_EQ(p.board.baud, 115200u);
  EXPECT_EQ(p.board.rx_buffer_bytes, 128u);
  EXPECT_FALSE(p.support_extruder);
  // max_jerk defaults to 5% of each joint's max velocity (100 mm/s, 90 deg/s here).
  EXPECT_DOUBLE_EQ(p.limits[motion::Joint::x].max_jerk, 5.0);
  EXPECT_NEAR(p.limits[motion::Joint::c].max_jerk, 4.5 * kDeg, 1e-15);
}

TEST(Profile, MaxJerkIsReadInTheJointsUnitAndChecked) {
  std::string text = kMinimal;
  const std::string x = "x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }";
  const std::string c = "c: { continuous: true, max_velocity: 90, max_acceleration: 900 }";
  ASSERT_NE(text.find(x), std::string::npos);
  ASSERT_NE(text.find(c), std::string::npos);
  std::string with_jerk = text;
  with_jerk.replace(with_jerk.find(x), x.size(),
                    "x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000, "
                    "max_jerk: 12 }");
  with_jerk.replace(
      with_jerk.find(c), c.size(),
      "c: { continuous: true, max_velocity: 90, max_acceleration: 900, max_jerk: 9 }");
  const LoadResult result = parse_profile(with_jerk, "jerk.yaml");
  ASSERT_TRUE(result.profile) << format_diagnostics(result.errors);
  EXPECT_DOUBLE_EQ(result.profile->limits[motion::Joint::x].max_jerk, 12.0);
  EXPECT_NEAR(result.profile->limits[motion::Joint::c].max_jerk, 9.0 * kDeg, 1e-15);
  EXPECT_DOUBLE_EQ(motion::trajectory_limits(result.profile->limits).max_jerk[0], 12.0);
  std::string bad = text;
  bad.replace(bad.find(x), x.size(),
              "x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000, max_jerk: 0 }");
  const auto errors = messages(parse_profile(bad, "bad.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'joints.x.max_jerk' is '0'"), std::string::npos) << errors[0];
}

// The board's receive buffer sets both the streamers' bytes in flight and the simulated board.
TEST(Profile, TheBoardsReceiveBufferIsAPowerOfTwoThatTheStreamerStaysWithin) {
  std::string text = kMinimal;
  text.replace(text.find("  dialect: marlin"), 17, "  dialect: marlin\n  rx_buffer_bytes: 256");
  const LoadResult result = parse_profile(text, "rx.yaml");
  ASSERT_TRUE(result.profile) << format_diagnostics(result.errors);
  EXPECT_EQ(drivers::streamer_config(*result.profile).receive_buffer_bytes, 255u);
  EXPECT_EQ(sim::board_config(*result.profile).rx_buffer_bytes, 256u);
  std::string bad = kMinimal;
  bad.replace(bad.find("  dialect: marlin"), 17, "  dialect: marlin\n  rx_buffer_bytes: 100");
  const auto errors = messages(parse_profile(bad, "bad.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("bad.yaml:15:20: 'board.rx_buffer_bytes' is '100'"), std::string::npos)
      << errors[0];
}

// What SIGTERM during a job does to the heaters: off unless the profile says keep.
TEST(Profile, ShutdownHeatersAreOffUnlessKept) {
  const LoadResult plain = parse_profile(kMinimal, "plain.yaml");
  ASSERT_TRUE(plain.profile) << format_diagnostics(plain.errors);
  EXPECT_TRUE(plain.profile->board.shutdown_heaters_off);
  std::string text = kMinimal;
  text.replace(text.find("  dialect: marlin"), 17, "  dialect: marlin\n  shutdown_heaters: keep");
  const LoadResult kept = parse_profile(text, "keep.yaml");
  ASSERT_TRUE(kept.profile) << format_diagnostics(kept.errors);
  EXPECT_FALSE(kept.profile->board.shutdown_heaters_off);
  std::string bad = kMinimal;
  bad.replace(bad.find("  dialect: marlin"), 17, "  dialect: marlin\n  shutdown_heaters: cool");
  const auto errors = messages(parse_profile(bad, "bad.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'board.shutdown_heaters' is 'cool'"), std::string::npos) << errors[0];
  EXPECT_NE(errors[0].find("off, keep"), std::string::npos) << errors[0];
}

TEST(Profile, UnknownKeyIsReportedAtItsLineAndColumnWithTheExpectedKeys) {
  std::string text = kMinimal;
  text.replace(text.find("  dialect: marlin"), 17, "  dialect: marlin\n  baudrate: 9600");
  const auto errors = messages(parse_profile(text, "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0],
            "p.yaml:15:3: unknown key 'baudrate' in 'board', expected one of: dialect, port, baud, "
            "rx_buffer_bytes, shutdown_heaters, heaters, extruder_axes");
}

// grblHAL has no E axis nor heaters: each extruder is an axis letter of the build, and the
// heaters are elsewhere (board.heaters: none, the grblhal default).
TEST(Profile, GrblhalExtrudersAreAxisLettersAndItsHeatersAreElsewhere) {
  std::string text = kMinimal;
  text.replace(text.find("  dialect: marlin"), 17, "  dialect: grblhal\n  extruder_axes: [W]");
  const LoadResult result = parse_profile(text, "g.yaml");
  ASSERT_TRUE(result.profile) << format_diagnostics(result.errors);
  EXPECT_EQ(result.profile->board.extruder_axes, "W");
  EXPECT_EQ(result.profile->board.heaters, Board::Heaters::none);
  EXPECT_EQ(drivers::grbl_streamer_config(*result.profile).mpos_axes, "XYZBCW");
  EXPECT_EQ(load_shipped("cartesian").board.extruder_axes, "UV") << "two extruders, the default";

  for (const auto& [board, error] : std::vector<std::pair<std::string, std::string>>{
           {"  dialect: grblhal\n  extruder_axes: [B]",
            "g.yaml:15:18: 'board.extruder_axes' must list 1 axis letter of the grblHAL build, "
            "one per extruder (model first), each one of A B C U V W, not B nor C (the rotary "
            "joints) and not repeated, e.g. [U]"},
           {"  dialect: grblhal\n  extruder_axes: [U, V]",
            "g.yaml:15:18: 'board.extruder_axes' must list 1 axis letter of the grblHAL build, "
            "one per extruder (model first), each one of A B C U V W, not B nor C (the rotary "
            "joints) and not repeated, e.g. [U]"},
           {"  dialect: grblhal\n  heaters: board",
            "g.yaml:15:12: 'board.heaters' is board, but grblHAL has no heaters; expected none "
            "(heat elsewhere: the heater lines stay comments in the G-code)"},
           {"  dialect: marlin\n  extruder_axes: [U]",
            "g.yaml:15:3: key 'extruder_axes' in 'board' is for board.dialect grblhal (its "
            "extruders are axes)"}}) {
    std::string bad = kMinimal;
    bad.replace(bad.find("  dialect: marlin"), 17, board);
    EXPECT_EQ(messages(parse_profile(bad, "g.yaml")), std::vector<std::string>{error}) << board;
  }
}

// What grblHAL's `$$` must allow for the profile's joints, in grblHAL's units (degrees for the
// rotary axes, per minute for rates).
TEST(Profile, GrblhalSettingsNeededFollowTheJointLimits) {
  std::string text = kMinimal;
  text.replace(text.find("  dialect: marlin"), 17, "  dialect: grblhal");
  const LoadResult result = parse_profile(text, "g.yaml");
  ASSERT_TRUE(result.profile) << format_diagnostics(result.errors);
  const std::vector<drivers::GrblSettingNeed> needs =
      drivers::grbl_settings_needed(*result.profile);
  const auto need = [&](int number) {
    for (const drivers::GrblSettingNeed& n : needs)
      if (n.number == number) return n.minimum;
    return -1.0;
  };
  EXPECT_DOUBLE_EQ(need(110), 6000.0);  // 100 mm/s
  EXPECT_DOUBLE_EQ(need(120), 1000.0);
  EXPECT_DOUBLE_EQ(need(132), 200.0);
  EXPECT_NEAR(need(113), 5400.0, 1e-9);  // b: 90 °/s
  EXPECT_NEAR(need(123), 900.0, 1e-9);
  EXPECT_NEAR(need(133), 180.0, 1e-9);
  EXPECT_EQ(need(134), -1.0) << "a continuous C has no travel";
  EXPECT_NEAR(need(115), 35.0 * 60.0, 1e-9) << "U: the retract speed";
}

TEST(Profile, WrongTypeIsReportedAtTheValue) {
  std::string text = kMinimal;
  text.replace(text.find("max_velocity: 100"), 17, "max_velocity: fast");
  const auto errors = messages(parse_profile(text, "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "p.yaml:6:43: 'joints.x.max_velocity' is 'fast', expected a number > 0");
}

TEST(Profile, OutOfRangeIsReportedWithTheRange) {
  std::string text = kMinimal + "planning:\n  singular_cone: 60\n";
  const auto errors = messages(parse_profile(text, "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0],
            "p.yaml:16:18: 'planning.singular_cone' is '60', expected a number from 0 to 45");
}

TEST(Profile, EveryErrorIsReportedAtOnce) {
  const LoadResult result = load_profile(kSource + "/tests/data/profiles/several_errors.yaml");
  EXPECT_FALSE(result.profile);
  const std::string file = kSource + "/tests/data/profiles/several_errors.yaml";
  const auto errors = messages(result);
  const std::vector<std::string> expected = {
      file +
          ":5:17: 'kinematics.c_axis_point' is a list, expected a list of three numbers [x, y, z] "
          "in mm",
      file + ":8:43: 'joints.y.max_velocity' is 'fast', expected a number > 0",
      file +
          ":13:34: unknown key 'filament_diamter' in 'extruders.model', expected one of: "
          "nozzle_diameter, line_width, filament_diameter, temperature, standby_temperature, "
          "retract_length, "
          "retract_speed, prime_length, max_volumetric_flow, offset",
      file + ":15:18: 'planning.singular_cone' is '60', expected a number from 0 to 45",
  };
  EXPECT_EQ(errors, expected);
}

TEST(Profile, MissingRequiredKeysAreEachNamed) {
  const auto errors =
      messages(parse_profile("name: x\nkinematics:\n  type: head-table\n", "p.yaml"));
  const std::vector<std::string> expected = {
      "p.yaml:2:1: missing key 'tilt_axis' in 'kinematics'",
      "p.yaml:2:1: missing key 'tool_length' in 'kinematics'",
      "p.yaml:1:1: missing key 'joints'",
      "p.yaml:1:1: missing key 'extruders'",
      "p.yaml:1:1: missing key 'board'",
  };
  EXPECT_EQ(errors, expected);
}

TEST(Profile, CrossFieldRulesAreChecked) {
  std::string text = kMinimal;
  text.replace(text.find("b: { min: -90, max: 90"), 22, "b: { min: 90, max: -90");
  text.replace(text.find("c: { continuous: true,"), 22, "c: { continuous: true, min: 0,");
  text += "layers: { min_thickness: 0.8, max_thickness: 0.4 }\n";
  const auto errors = messages(parse_profile(text, "p.yaml"));
  const std::vector<std::string> expected = {
      "p.yaml:9:22: 'joints.b.max' must be greater than min (90 deg)",
      "p.yaml:10:26: key 'min' in 'joints.c' does not apply to a continuous axis",
      "p.yaml:15:46: 'layers.max_thickness' (0.4 mm) must not be less than layers.min_thickness "
      "(0.8 mm)",
  };
  EXPECT_EQ(errors, expected);
}

TEST(Profile, KeysThatDoNotApplyToTheKinematicsAreRejected) {
  std::string text = kMinimal;
  text.replace(text.find("  tilt_axis: B"), 14, "  tilt_axis: B\n  tool_length: 50");
  text.replace(text.find("  b: {"), 6, "  a: {");
  const auto errors = messages(parse_profile(text, "p.yaml"));
  const std::vector<std::string> expected = {
      "p.yaml:5:3: key 'tool_length' in 'kinematics' applies to head-table machines only",
      "p.yaml:6:1: missing key 'b' in 'joints'",
      "p.yaml:10:3: key 'a' in 'joints' does not match kinematics.tilt_axis, which names B",
  };
  EXPECT_EQ(errors, expected);
}

TEST(Profile, BrokenYamlAndNonMappingsGetOneClearError) {
  auto errors = messages(parse_profile("name: [unclosed\n", "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("p.yaml:2:1: not valid YAML"), std::string::npos) << errors[0];
  errors = messages(parse_profile("- a\n- b\n", "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].rfind("p.yaml:1:1: a profile must be a YAML mapping", 0), 0u) << errors[0];
  errors = messages(parse_profile("", "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
}

TEST(Profile, GpioLinesAreWholeOffsetsOneDeviceEach) {
  const std::string gpio = R"(gpio:
  estop: { chip: gpiochip0, line: 17, active_low: true }
  psu: { chip: gpiochip0, line: 17 }
  filament_runout: { chip: gpiochip1, line: 17 }
  board_reset: { chip: gpiochip0, line: 4.5 }
)";
  const auto errors = messages(parse_profile(kMinimal + gpio, "p.yaml"));
  const std::vector<std::string> expected = {
      "p.yaml:19:41: 'gpio.board_reset.line' is '4.5', expected a whole line offset",
      "p.yaml:17:33: 'gpio.psu.line' (gpiochip0 line 17) is already gpio.estop's line",
  };
  EXPECT_EQ(errors, expected);

  const LoadResult fine = parse_profile(kMinimal + R"(gpio:
  estop: { chip: /dev/gpiochip0, line: 17, active_low: true }
  filament_runout: { chip: gpiochip1, line: 17 }
)",
                                        "p.yaml");
  ASSERT_TRUE(fine.profile) << format_diagnostics(fine.errors);
  EXPECT_EQ(fine.profile->gpio.estop->chip, "/dev/gpiochip0");
  EXPECT_TRUE(fine.profile->gpio.estop->active_low);
  EXPECT_EQ(fine.profile->gpio.filament_runout->line, 17u);
  EXPECT_FALSE(fine.profile->gpio.filament_runout->active_low);
  EXPECT_FALSE(fine.profile->gpio.psu);
}

TEST(Profile, DuplicateKeysAreErrors) {
  const auto errors = messages(parse_profile(kMinimal + "name: again\n", "p.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "p.yaml:15:1: duplicate key 'name'");
}

TEST(Profile, HeadModelDefaultsShippedValuesAndErrors) {
  const LoadResult minimal = parse_profile(kMinimal, "minimal.yaml");
  ASSERT_TRUE(minimal.profile) << format_diagnostics(minimal.errors);
  const HeadModel& d = minimal.profile->head;
  EXPECT_EQ(d.shape, HeadShape::cone);
  EXPECT_DOUBLE_EQ(d.nozzle_length_mm, 2.0);
  EXPECT_DOUBLE_EQ(d.nozzle_radius_mm, 0.5);
  EXPECT_DOUBLE_EQ(d.radius_mm, 3.0);
  EXPECT_NEAR(d.half_angle_rad, 40.0 * kDeg, 1e-15);
  EXPECT_DOUBLE_EQ(d.height_mm, 40.0);

  // The reference machine's head, from the original tool's extruderHead.obj.
  const HeadModel bc = load_shipped("bc-table-reference").head;
  EXPECT_EQ(bc.shape, HeadShape::cone);
  EXPECT_DOUBLE_EQ(bc.nozzle_length_mm, 2.0);
  EXPECT_DOUBLE_EQ(bc.nozzle_radius_mm, 0.5);
  EXPECT_DOUBLE_EQ(bc.radius_mm, 2.0);
  EXPECT_NEAR(bc.half_angle_rad, 45.0 * kDeg, 1e-15);
  EXPECT_DOUBLE_EQ(bc.height_mm, 30.0);

  const LoadResult cylinder =
      parse_profile(kMinimal + "head: { shape: cylinder, radius: 12, height: 25 }\n", "p.yaml");
  ASSERT_TRUE(cylinder.profile) << format_diagnostics(cylinder.errors);
  EXPECT_EQ(cylinder.profile->head.shape, HeadShape::cylinder);
  EXPECT_DOUBLE_EQ(cylinder.profile->head.radius_mm, 12.0);
  EXPECT_DOUBLE_EQ(cylinder.profile->head.half_angle_rad, 0.0);

  const auto errors = messages(parse_profile(
      kMinimal + "head:\n  shape: cylinder\n  half_angle: 30\n  radius: 0\n  hieght: 20\n",
      "p.yaml"));
  const std::vector<std::string> expected = {
      "p.yaml:18:11: 'head.radius' is '0', expected a number from 0 to 200 (exclusive of the low "
      "end)",
      "p.yaml:17:3: key 'half_angle' in 'head' applies to shape: cone only",
      "p.yaml:19:3: unknown key 'hieght' in 'head', expected one of: shape, nozzle_length, "
      "nozzle_radius, radius, half_angle, height",
  };
  EXPECT_EQ(errors, expected);
}

TEST(Profile, MissingFileIsAnError) {
  const LoadResult result = load_profile("/nonexistent/profile.yaml");
  ASSERT_EQ(result.errors.size(), 1u);
  EXPECT_EQ(format_diagnostic(result.errors[0]),
            "/nonexistent/profile.yaml: cannot open the profile for reading");
}

// The daemon's TCP listener: off unless api.tcp is given, and a bad address is an error there.
TEST(Profile, ApiTcpIsOffByDefaultAndCheckedWhereItIsWritten) {
  const LoadResult plain = parse_profile(kMinimal, "p.yaml");
  ASSERT_TRUE(plain.profile) << format_diagnostics(plain.errors);
  EXPECT_TRUE(plain.profile->api.tcp.empty());
  const LoadResult on = parse_profile(
      std::string(kMinimal) + "api:\n  tcp: \"0.0.0.0:7125\"\n  token_file: /t\n", "on.yaml");
  ASSERT_TRUE(on.profile) << format_diagnostics(on.errors);
  EXPECT_EQ(on.profile->api.tcp, "0.0.0.0:7125");
  EXPECT_EQ(on.profile->api.token_file, "/t");
  const auto errors =
      messages(parse_profile(std::string(kMinimal) + "api:\n  tcp: nope\n", "b.yaml"));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("b.yaml:"), std::string::npos) << errors[0];
  EXPECT_NE(errors[0].find("api.tcp 'nope': the port is not a number"), std::string::npos)
      << errors[0];
}

}  // namespace
}  // namespace trunnion::profile
