// The machine model and the command checks, pure: what the board confirmed (a refused move,
// a G28, an M114 answer), the checks every command path passes before the wire, the virtual
// port's answers from the model, a planar job that extrudes too fast. No threads, no sockets.
#include "host/command_checks.hpp"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>

#include "drivers/line_streamer.hpp"
#include "host/client.hpp"
#include "host/job_validation.hpp"
#include "host/machine_position.hpp"
#include "host/stream_command.hpp"
#include "host/virtual_port.hpp"
#include "job_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

// Homed, and where the board said it is.
GcodePositionTracker homed_at(double x, double y, double z, double b, double c) {
  GcodePositionTracker t('B');
  t.feed("G28");
  EXPECT_TRUE(t.take_m114(fmt::format("X:{} Y:{} Z:{} B:{} C:{} E:0", x, y, z, b, c)));
  t.feed("M114");
  t.feed("G90");
  t.feed("M83");
  return t;
}

// The board refused `G1 X900` (its error came before the ok): the model does not move there;
// the position is unknown until the board's M114 answer, which is then the truth.
TEST(MachineModel, ARefusedMoveLeavesThePositionUnknownUntilTheBoardReports) {
  GcodePositionTracker t = homed_at(-100, 0, 50, 0, 0);
  const std::vector<std::string> batch = {"G1 X900 F600"};
  EXPECT_TRUE(follow_board(t, batch, 1, {0}));
  EXPECT_FALSE(t.joint_known(0));
  EXPECT_FALSE(t.position_known());
  EXPECT_DOUBLE_EQ(t.position().joints[0], -100.0) << "the refused move moved the model";
  EXPECT_TRUE(t.take_m114("X:-100.000 Y:0.000 Z:50.000 B:0.0000 C:0.0000 E:0.00000"));
  EXPECT_TRUE(t.position_known());
  EXPECT_DOUBLE_EQ(t.position().joints[0], -100.0);
  // Accepted lines move it; a refused one in the same batch does not, and the rest count.
  const std::vector<std::string> mixed = {"G1 X10", "G1 X900", "G1 Y5"};
  EXPECT_TRUE(follow_board(t, mixed, 3, {1}));
  EXPECT_DOUBLE_EQ(t.position().joints[0], 10.0);
  EXPECT_DOUBLE_EQ(t.position().joints[1], 5.0);
  // All accepted: known, nothing to ask.
  t.take_m114("X:10 Y:5 Z:50 B:0 C:0 E:0");
  EXPECT_FALSE(follow_board(t, {"G1 X20"}, 1, {}));
  EXPECT_DOUBLE_EQ(t.position().joints[0], 20.0);
  EXPECT_TRUE(t.position_known());
}

// A G28 the board acknowledged homes the axes and forgets where they are: the board's M114
// answer says; one in the same batch after the G28 counts.
TEST(MachineModel, AG28IsReadBackAndOnlyTheBoardHomes) {
  GcodePositionTracker t('B');
  EXPECT_FALSE(t.homed());
  EXPECT_FALSE(t.position_known());
  t.feed("G1 X5");  // absolute: X known, still not homed
  EXPECT_TRUE(t.joint_known(0));
  EXPECT_FALSE(t.homed());
  EXPECT_TRUE(follow_board(t, {"G28 X"}, 1, {}));
  EXPECT_TRUE(t.axis_homed(0));
  EXPECT_FALSE(t.axis_homed(1));
  EXPECT_FALSE(t.joint_known(0));
  // A G28 the board refused homes nothing.
  GcodePositionTracker refused('B');
  follow_board(refused, {"G28"}, 1, {0});
  EXPECT_FALSE(refused.homed());
  // G28 then M114 in one batch: the answer (received before the M114's ok) stands.
  GcodePositionTracker both('B');
  both.take_m114("X:-200.000 Y:-200.000 Z:230.000 B:0.0000 C:0.0000 E:0.00000");
  EXPECT_FALSE(follow_board(both, {"G28", "M114"}, 2, {}));
  EXPECT_TRUE(both.homed());
  EXPECT_TRUE(both.position_known());
  EXPECT_DOUBLE_EQ(both.position().joints[2], 230.0);
  both.forget_homing();
  both.forget_position();
  EXPECT_FALSE(both.homed());
  EXPECT_FALSE(both.position_known());
}

TEST(CommandChecks, MotionWaitsForHomedAxes) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  const CommandChecker checks(p);
  GcodePositionTracker fresh('B');
  const std::string unhomed = checks.check("G1 X10 F600", fresh);
  EXPECT_TRUE(contains(unhomed, "X is not homed")) << unhomed;
  EXPECT_TRUE(checks.check("G28", fresh).empty());
  EXPECT_TRUE(checks.check("M105", fresh).empty());
  // Homing X alone lets X move, not Y.
  GcodePositionTracker x_only('B');
  x_only.feed("G28 X");
  x_only.take_m114("X:0 Y:0 Z:0 B:0 C:0 E:0");
  EXPECT_TRUE(checks.check("G1 X10", x_only).empty());
  EXPECT_TRUE(contains(checks.check("G1 Y10", x_only), "Y is not homed"));
  // A script is checked in order: its G28 homes what follows.
  GcodePositionTracker script('B');
  EXPECT_TRUE(checks.check_and_follow("G28", script).empty());
  EXPECT_TRUE(checks.check_and_follow("G1 X10 Y0 Z50 B0 C0 F600", script).empty());
}

TEST(CommandChecks, SoftLimitsForAllFiveJointsAndRelativeMoves) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  const CommandChecker checks(p);
  const GcodePositionTracker at = homed_at(-100, 0, 50, 0, 0);
  const std::string far = checks.check("G1 X1000 F600", at);
  EXPECT_TRUE(contains(far, "X would go to 1000.000 mm, outside its soft limits [-200, 200]"))
      << far;
  const std::string tilt = checks.check("G1 B120", at);
  EXPECT_TRUE(contains(tilt, "B would go to 120.000 deg")) << tilt;
  EXPECT_TRUE(contains(tilt, "[-100, 100]")) << tilt;
  EXPECT_TRUE(checks.check("G1 C7200", at).empty()) << "C turns without end stops";
  EXPECT_TRUE(contains(checks.check("G1 Z-61", at), "Z would go to -61.000"));
  // Relative: from the board-confirmed -100, -150 reaches -250.
  GcodePositionTracker relative = at;
  EXPECT_TRUE(checks.check_and_follow("G91", relative).empty());
  const std::string beyond = checks.check("G1 X-150", relative);
  EXPECT_TRUE(contains(beyond, "X would go to -250.000 mm")) << beyond;
  EXPECT_TRUE(checks.check_and_follow("G1 X-50", relative).empty());
  EXPECT_TRUE(contains(checks.check("G1 X-60", relative), "X would go to -210.000"));
  // Relative moves wait for a known position.
  GcodePositionTracker unknown = at;
  unknown.forget_position();
  unknown.feed("G91");
  EXPECT_TRUE(contains(checks.check("G1 X1", unknown), "where X is is not known"));
  // An axis left outside its limits (a G92) is named though the move does not touch it.
  GcodePositionTracker shifted = at;
  shifted.feed("G92 B150");
  EXPECT_TRUE(contains(checks.check("G1 X0", shifted), "B is at 150.000 deg"));
  EXPECT_TRUE(contains(checks.check("G2 X1 Y1 I1", at), "arcs"));
}

TEST(CommandChecks, ExtrusionRateAgainstTheVolumetricLimit) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  const CommandChecker checks(p);
  ASSERT_DOUBLE_EQ(p.model_extruder.max_volumetric_flow_mm3_s, 20.0);
  const GcodePositionTracker at = homed_at(0, 0, 50, 0, 0);
  // 10 mm at 20 mm/s is 0.5 s: 5000 mm of 1.75 mm filament is 24,053 mm³/s.
  const std::string flood = checks.check("G1 X10 E5000 F1200", at);
  EXPECT_TRUE(contains(flood, "extrudes 24052.8 mm³/s, above T0's max_volumetric_flow of 20"))
      << flood;
  // A bead of 0.4 x 0.3 mm at 20 mm/s: 0.0499 mm of filament per mm, 2.4 mm³/s.
  EXPECT_TRUE(checks.check("G1 X10 E0.499 F1200", at).empty());
  // Retractions and primes lay no bead.
  EXPECT_TRUE(checks.check("G1 E-6 F4800", at).empty());
  EXPECT_TRUE(checks.check("G1 E9 F4800", at).empty());
  // G93: F is 1 / the move's minutes.
  GcodePositionTracker inverse = at;
  inverse.feed("G93");
  EXPECT_TRUE(contains(checks.check("G1 X10 E1 F600", inverse), "mm³/s"));  // in 0.1 s
  EXPECT_TRUE(checks.check("G1 X10 E0.5 F60", inverse).empty());            // in 1 s
}

TEST(CommandChecks, ThePrintersStateComesFirst) {
  using S = PrinterState;
  const auto op = CommandSource::operator_command;
  EXPECT_TRUE(check_printer_state(S::idle, op).empty());
  EXPECT_TRUE(check_printer_state(S::paused, op).empty());
  EXPECT_TRUE(contains(check_printer_state(S::printing, op), "pause it first"));
  EXPECT_TRUE(contains(check_printer_state(S::e_stopped, op), "e-stopped"));
  EXPECT_TRUE(contains(check_printer_state(S::disconnected, op), "no board"));
  EXPECT_TRUE(contains(check_printer_state(S::heating, op), "heating"));
  EXPECT_TRUE(check_printer_state(S::printing, CommandSource::job).empty());
  EXPECT_FALSE(check_printer_state(S::paused, CommandSource::job).empty());
}

// `trunnion stream`'s lines are checked before the port opens, each refusal as FILE:LINE.
TEST(CommandChecks, AStreamedFileIsCheckedLineByLine) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  const std::string text = "; a file\nG90\nG1 X10 F600\nG28\nG1 X10 Y0 Z50 B0 C0\nG1 X1000\n";
  const drivers::PreparedGcode prepared = drivers::prepare_gcode(text);
  const std::vector<std::string> errors =
      check_stream_commands(p, "part.gcode", prepared, /*homed=*/false);
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0].rfind("part.gcode:3: G1: X is not homed", 0), 0u) << errors[0];
  EXPECT_EQ(errors[1].rfind("part.gcode:6: G1: X would go to 1000.000 mm", 0), 0u) << errors[1];
  const std::vector<std::string> homed = check_stream_commands(p, "part.gcode", prepared, true);
  ASSERT_EQ(homed.size(), 1u);
  EXPECT_EQ(homed[0].rfind("part.gcode:6:", 0), 0u) << homed[0];
}

// The pattern OctoPrint's comm.py parses M114 answers with (regex_position, its float
// pattern written out): X, Y, Z, then E (or E0: E1: ...).
const std::regex kOctoPrintPosition(
    R"(X:\s*([-+]?[0-9]*\.?[0-9]+)\s*Y:\s*([-+]?[0-9]*\.?[0-9]+)\s*Z:\s*([-+]?[0-9]*\.?[0-9]+)\s*((E:\s*([-+]?[0-9]*\.?[0-9]+))|((E\d+:\s*[-+]?[0-9]*\.?[0-9]+\s*)+)))");

TEST(VirtualPort, AnswersM114InOctoPrintsFormatAndM115OnlyWhatItHas) {
  VirtualMarlin v;
  VirtualBoardState s;
  s.joints[0] = 12.5;
  s.joints[3] = -30.0;
  s.joints[4] = 90.0;
  s.e = 3.25;
  const VirtualReply where = v.receive("M114", s);
  ASSERT_EQ(where.lines.size(), 2u);
  EXPECT_EQ(where.lines[0], "X:12.500 Y:0.000 Z:0.000 E:3.25000 B:-30.0000 C:90.0000");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(where.lines[0], m, kOctoPrintPosition)) << where.lines[0];
  EXPECT_EQ(m[1].str(), "12.500");
  EXPECT_EQ(m[6].str(), "3.25000");
  const VirtualReply caps = v.receive("M115", s);
  for (const std::string& line : caps.lines) {
    EXPECT_NE(line, "Cap:EMERGENCY_PARSER:1") << "M108 and M410 are not handled";
  }
}

// Until the board reported them, M105 and M114 go to it and the model answers after.
TEST(VirtualPort, AsksTheBoardWhatTheModelDoesNotKnow) {
  VirtualMarlin v;
  VirtualBoardState s;
  s.position_known = false;
  s.temperatures_known = false;
  const VirtualReply where = v.receive("M114", s);
  EXPECT_TRUE(where.lines.empty());
  EXPECT_EQ(where.forward, "M114");
  EXPECT_TRUE(where.answer_from_model);
  const VirtualReply temps = v.receive("M105", s);
  EXPECT_EQ(temps.forward, "M105");
  EXPECT_TRUE(temps.answer_from_model);
  s.temperatures_known = true;
  s.hotend[0] = 199.5;
  s.hotend_target[0] = 200.0;
  EXPECT_EQ(v.receive("M105", s).lines.at(0).rfind("ok T:199.50 /200.00", 0), 0u);
}

// A planar job that pushes 5 m of filament through a 10 mm line is refused where it says so.
TEST(CommandChecks, APlanarJobThatExtrudesTooFastDoesNotValidate) {
  testing::ScratchDirectory scratch;
  const auto file = scratch.path() / "flood.gcode";
  std::ofstream(file) << ";LAYER:0\nG90\nM83\nG0 X50 Y50 Z0.3 F6000\nG1 X60 Y50 E0.5 F1200\n"
                         "G1 X70 Y50 E5000\nG1 X70 Y60 E0.5\n";
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  const std::optional<ValidationRecord> record = validate_job(p, file, [] { return false; });
  ASSERT_TRUE(record);
  EXPECT_FALSE(record->valid);
  EXPECT_TRUE(contains(record->diagnostics, "flood.gcode:6:")) << record->diagnostics;
  EXPECT_TRUE(contains(record->diagnostics, "max_volumetric_flow")) << record->diagnostics;
}

// `trunnion status` prints what the daemon does not know as unknown, never as 0.
TEST(MachineModel, TheStatusCommandShowsAnUnknownPosition) {
  const nlohmann::json status = {
      {"state", "idle"},
      {"homed", false},
      {"position",
       {{"X", "unknown"}, {"Y", -200.0}, {"Z", "unknown"}, {"B", 0.0}, {"C", 0.0}, {"E", 0.0}}}};
  const std::string text = format_status(status);
  EXPECT_TRUE(contains(text, "X:unknown Y:-200.000 Z:unknown")) << text;
  EXPECT_TRUE(contains(text, "not homed")) << text;
}

}  // namespace
}  // namespace trunnion::host

namespace trunnion::host {
namespace {

// grblHAL: the extruders are axes (U, V), the position the status report's MPos, homing $H;
// the park retracts the active extruder's axis and the return primes it back exactly.
TEST(MachineModel, GrblExtruderAxesStatusReportsAndPark) {
  profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  p.board.dialect = profile::Dialect::grblhal;
  GcodePositionTracker t = board_tracker(p);
  t.feed("$HX");
  EXPECT_TRUE(t.axis_homed(0));
  EXPECT_FALSE(t.axis_homed(1));
  t.feed("$H");
  EXPECT_TRUE(t.homed());
  EXPECT_FALSE(t.position_known());
  t.take_machine_position({1.0, 2.0, 30.0, 4.0, 5.0, 6.0, 7.0});
  EXPECT_TRUE(t.position_known());
  EXPECT_EQ(t.position().e, 6.0);
  EXPECT_EQ(t.second_extruder(), 7.0);
  t.feed("G92 U0 V0");
  t.feed("G1 X2 U12.5 F600");
  EXPECT_EQ(t.position().e, 12.5);
  const std::vector<std::string> park = park_commands(p, t, 1.0, 5.0);
  EXPECT_EQ(park, (std::vector<std::string>{"G90", "G1 U11.5 F2400", "G1 Z35 F600"}));
  const GcodePositionTracker at = t;
  for (const std::string& c : park) t.feed(c);
  const std::vector<std::string> back = unpark_commands(p, at, 1.0, 5.0);
  for (const std::string& c : back) t.feed(c);
  EXPECT_NE(std::find(back.begin(), back.end(), "G92 U11.5"), back.end());
  EXPECT_EQ(t.position().e, 12.5);
  EXPECT_EQ(t.position().joints[2], 30.0);
  for (const std::string& c : back) EXPECT_EQ(c.find('E'), std::string::npos) << c;
  // T1 uses the second axis.
  t.feed("T1");
  t.feed("G1 V3");
  EXPECT_EQ(park_commands(p, t, 1.0, 5.0)[1], "G1 V2 F2400");
}

// board.heaters: none (grblHAL): no heater command passes the checks.
TEST(CommandChecks, NoHeaterCommandReachesABoardWithoutHeaters) {
  profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  p.board.dialect = profile::Dialect::grblhal;
  p.board.heaters = profile::Board::Heaters::none;
  const CommandChecker checks(p);
  const GcodePositionTracker t = board_tracker(p);
  for (const char* c : {"M104 S200", "M109 S200 T0", "M140 S60", "M190 S60", "M105"}) {
    EXPECT_TRUE(contains(checks.check(c, t), "no heaters")) << c;
  }
  EXPECT_EQ(checks.check("G90", t), "");
}

}  // namespace
}  // namespace trunnion::host
