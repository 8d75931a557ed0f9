// The RepRapFirmware dialect: the simulated board answering as RRF 3.5 on its USB channel,
// the streamer's RRF rules (CRC-16, one line in flight, silence while a command waits), and
// the whole model_1 plan for the head-table machine (board.dialect: reprapfirmware) through
// both with faults. docs/links.md, "RepRapFirmware behaviour", gives the sources.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <array>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/board_profile.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/marlin_reply.hpp"
#include "gcode/words.hpp"
#include "host/simulated_rig.hpp"
#include "planned_commands.hpp"
#include "shipped_profile.hpp"
#include "sim/line_board.hpp"
#include "sim/profile_boards.hpp"
#include "sim_report.hpp"

namespace trunnion::test {
namespace {

using drivers::numbered_line;
using drivers::numbered_line_crc;
using sim::LineBoard;

const std::string kSource = TRUNNION_SOURCE_DIR;

struct RrfBoard {
  RrfBoard() : board(sim::reprapfirmware_board({})) {}
  std::string send_raw(const std::string& bytes, double now = 0.0) {
    board.receive(bytes, now);
    return board.take_output();
  }
  std::string send(long number, const std::string& command, double now = 0.0) {
    return send_raw(numbered_line_crc(number, command) + "\n", now);
  }
  LineBoard board;
};

TEST(LinksRrf, LineCrcIsCrc16Xmodem) {
  EXPECT_EQ(gcode::line_crc16("123456789"), 0x31C3);  // the CRC-16/XMODEM check value
  EXPECT_EQ(gcode::line_crc16(""), 0);
  const std::string line = numbered_line_crc(7, "G1 X1");
  EXPECT_EQ(line, "N7 G1 X1*" + fmt::format("{:05}", gcode::line_crc16("N7 G1 X1")));
  EXPECT_EQ(line.size() - line.find('*'), 6u);  // always five digits
}

TEST(LinksRrf, BoardPrintsNoBannerAndAnswersPlainOk) {
  RrfBoard b;
  EXPECT_EQ(b.board.take_output(), "");
  EXPECT_EQ(b.send(0, "M575 P0 S6"), "ok\n");
  EXPECT_EQ(b.send(1, "G90"), "ok\n");
  EXPECT_EQ(b.send(2, "G1 X10 F600"), "ok\n");
}

TEST(LinksRrf, BadChecksumIsDroppedWithoutAWord) {
  RrfBoard b;
  std::string line = numbered_line_crc(1, "G1 X10 F600");
  line[line.size() - 1] = line.back() == '0' ? '1' : '0';  // a wrong CRC
  EXPECT_EQ(b.send_raw(line + "\n"), "");
  EXPECT_EQ(b.board.statistics().lines_discarded, 1u);
  EXPECT_EQ(b.board.position()[0], 0.0);
  // A 4-digit checksum is neither XOR nor CRC: dropped too.
  EXPECT_EQ(b.send_raw("N1 G1 X10*1234\n"), "");
  // Before M575 asks for CRCs, the XOR checksum and no checksum at all are accepted.
  EXPECT_EQ(b.send_raw(numbered_line(1, "G1 X10 F600") + "\n"), "ok\n");
  EXPECT_EQ(b.send_raw("N2 G1 X20\n"), "ok\n");
  EXPECT_EQ(b.board.position()[0], 20.0);
}

TEST(LinksRrf, AfterM575S6OnlyLinesWithAGoodCrcRun) {
  RrfBoard b;
  EXPECT_EQ(b.send(0, "M575 P0 S6"), "ok\n");
  EXPECT_EQ(b.send_raw(numbered_line(1, "G1 X10 F600") + "\n"), "");  // XOR: refused
  EXPECT_EQ(b.send_raw("N1 G1 X10\n"), "");                           // no checksum
  EXPECT_EQ(b.send_raw("G1 X10\n"), "");                              // no N
  // A corrupted N: without M575 the rest would run unchecked, '*' and all.
  EXPECT_EQ(b.send_raw("O1 G1 X10*12345\n"), "");
  EXPECT_EQ(b.board.statistics().lines_discarded, 4u);
  EXPECT_EQ(b.board.position()[0], 0.0);
  EXPECT_EQ(b.send(1, "G1 X10 F600"), "ok\n");
  EXPECT_EQ(b.board.position()[0], 10.0);
}

TEST(LinksRrf, NoLineNumberCheckSoALineSentTwiceRunsTwice) {
  RrfBoard b;
  b.send(0, "M575 P0 S6");
  b.send(1, "M83");
  EXPECT_EQ(b.send(2, "G1 X1 E0.5 F600"), "ok\n");
  EXPECT_EQ(b.send(2, "G1 X1 E0.5 F600"), "ok\n");  // Marlin would drop it
  EXPECT_EQ(b.send(7, "G1 X2 E0.5"), "ok\n");       // nor does a gap matter
  EXPECT_DOUBLE_EQ(b.board.position()[5], 1.5);
  EXPECT_EQ(b.board.statistics().duplicates_executed, 1u);
  EXPECT_EQ(b.board.statistics().resends_requested, 0u);
}

TEST(LinksRrf, ReportsInRrfFormats) {
  RrfBoard b;
  b.send(0, "G1 X1 Y2 Z3 B4 C5 F600");
  const std::string m105 = b.send(1, "M105");
  EXPECT_EQ(m105.rfind("ok T:25.0 /0.0 T0:25.0 /0.0 T1:25.0 /0.0 B:25.0 /0.0", 0), 0u) << m105;
  const std::string m114 = b.send(2, "M114");
  EXPECT_EQ(m114.rfind("X:1.000 Y:2.000 Z:3.000 B:4.000 C:5.000 E:0.000 E0:0.0 E1:0.0 Count ", 0),
            0u)
      << m114;
  EXPECT_NE(m114.find(" Machine 1.000 2.000 3.000 4.000 5.000 Bed comp 0.000\nok\n"),
            std::string::npos)
      << m114;
  const std::string m115 = b.send(3, "M115");
  EXPECT_EQ(m115.rfind("FIRMWARE_NAME: RepRapFirmware for Duet 3", 0), 0u) << m115;
  EXPECT_NE(m115.find(" FIRMWARE_VERSION: 3.5 "), std::string::npos);
  EXPECT_EQ(m115.substr(m115.size() - 4), "\nok\n");
  EXPECT_EQ(b.send(4, "M999 S1"), "Error: M999 S1: Command is not supported\nok\n");
}

TEST(LinksRrf, InverseTimeNeedsAnFOnEveryMove) {
  RrfBoard b;
  b.send(0, "G93");
  EXPECT_EQ(b.send(1, "G1 X10 F60"), "ok\n");  // one second
  const std::string missing = b.send(2, "G1 X20");
  EXPECT_EQ(missing.rfind("Error: G1: inverse time mode needs an F", 0), 0u) << missing;
  EXPECT_EQ(b.board.position()[0], 10.0);
  b.send(3, "G94");
  EXPECT_EQ(b.send(4, "G1 X20"), "ok\n");  // units per minute: the last F stands
}

TEST(LinksRrf, ReadsOneCommandAtATimeAndSaysNothingWhileHeating) {
  RrfBoard b;
  std::string replies = b.send(0, "M109 S200 T0");
  replies += b.send(1, "G1 X10 F600");
  EXPECT_EQ(replies, "");  // M109 holds the channel; the G1 waits in the serial buffer
  EXPECT_NE(b.board.describe().find("1 commands buffered"), std::string::npos)
      << b.board.describe();
  std::string later;
  double t = 0.0;
  while (later.find("ok\nok\n") == std::string::npos && t < 300.0) {
    t += 1.0;
    b.board.advance(t);
    later += b.board.take_output();
  }
  EXPECT_EQ(later, "ok\nok\n");  // no `busy:` in between
  EXPECT_GT(t, 60.0);
}

TEST(LinksRrf, M112IsReadInTurnAndStopsTheBoard) {
  RrfBoard b;
  EXPECT_EQ(b.send(0, "M112"), "Emergency Stop! Reset the controller to continue.\n");
  EXPECT_TRUE(b.board.statistics().killed);
  EXPECT_EQ(b.send(1, "G1 X10 F600"), "");
  const drivers::MarlinReply reply =
      drivers::parse_marlin_reply("Emergency Stop! Reset the controller to continue.");
  EXPECT_EQ(reply.kind, drivers::ReplyKind::error);
  EXPECT_TRUE(reply.halted);
}

std::vector<std::string> moves(int n) {
  std::vector<std::string> commands;
  for (int i = 0; i < n; ++i) commands.push_back("G1 X" + std::to_string(i) + " F600");
  return commands;
}

TEST(LinksRrf, StreamerKeepsOneCrcLineInFlightAndResendsAfterAPoke) {
  drivers::LineStreamer streamer(moves(3), drivers::reprapfirmware_streamer());
  EXPECT_EQ(streamer.next_bytes(0.0), numbered_line_crc(0, "M575 P0 S6") + "\n");
  streamer.on_reply("ok", 0.1);
  EXPECT_EQ(streamer.next_bytes(0.1), numbered_line_crc(1, "G1 X0 F600") + "\n");
  EXPECT_EQ(streamer.next_bytes(0.1), "");  // one line in flight
  streamer.on_reply("ok", 0.2);
  EXPECT_EQ(streamer.next_bytes(0.2), numbered_line_crc(2, "G1 X1 F600") + "\n");
  // Line 2 was dropped (bad CRC): silence, then a poke with its own CRC.
  ASSERT_TRUE(streamer.deadline());
  EXPECT_NEAR(*streamer.deadline(), 5.2, 1e-9);
  streamer.on_time(5.2);
  EXPECT_EQ(streamer.next_bytes(5.2), "\n" + numbered_line_crc(0, "M105") + "\n");
  streamer.on_reply("ok T:25.0 /0.0 T0:25.0 /0.0 B:25.0 /0.0", 5.3);
  EXPECT_EQ(streamer.next_bytes(5.3), numbered_line_crc(2, "G1 X1 F600") + "\n");
  streamer.on_reply("ok", 5.4);
  EXPECT_EQ(streamer.next_bytes(5.4), numbered_line_crc(3, "G1 X2 F600") + "\n");
  streamer.on_reply("ok", 5.5);
  EXPECT_EQ(streamer.state(), drivers::StreamState::done);
  EXPECT_EQ(streamer.statistics().lines_resent, 1u);
}

TEST(LinksRrf, StreamerAllowsTheSilenceOfACommandThatWaits) {
  drivers::LineStreamer streamer({"M109 S200 T0", "G1 X1 F600"},
                                 drivers::reprapfirmware_streamer());
  streamer.next_bytes(0.0);
  streamer.on_reply("ok", 0.1);
  streamer.next_bytes(0.1);  // the M109
  EXPECT_NEAR(streamer.deadline().value_or(0.0), 600.1, 1e-9);
  streamer.on_reply("ok", 90.0);
  streamer.next_bytes(90.0);
  EXPECT_NEAR(streamer.deadline().value_or(0.0), 95.0, 1e-9);
  // The emergency stop carries a CRC too: after M575 S6 the board takes nothing without one.
  streamer.emergency_stop("test");
  EXPECT_EQ(streamer.next_bytes(91.0), "\n" + numbered_line_crc(0, "M112") + "\n");
}

profile::MachineProfile head_table() {
  return testing::shipped_profile("head-table");
}

const std::vector<std::string>& head_table_model_1() {
  static const std::vector<std::string> commands =
      trunnion::testing::planned_commands(head_table(), kSource + "/examples/model_1/waypoint");
  return commands;
}

TEST(LinksRrf, Model1PlanSurvivesCorruptionAndDropsOnTheRrfBoard) {
  const std::vector<std::string>& commands = head_table_model_1();
  sim::BoardConfig config = sim::board_config(head_table());
  ASSERT_EQ(config.firmware, sim::LineFirmware::reprapfirmware);
  config.faults = *sim::parse_fault_spec("corrupt=0.01,drop=0.005").spec;
  config.seed = 5;
  drivers::StreamerConfig streamer = drivers::streamer_config(head_table());
  ASSERT_EQ(streamer.protocol, drivers::LineProtocol::reprapfirmware);
  // The default 5 s reply timeout: a move waits silently for room in the board's queue, up to
  // the length of the move ahead, so a shorter one gives up on a board that is only busy.
  host::SimulatedRig rig(config, commands, streamer);
  const bool ran = rig.run(1e6);
  ASSERT_TRUE(ran) << rig.streamer.describe() << " / " << rig.board.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done)
      << rig.streamer.failure() << " / " << rig.streamer.describe() << " / "
      << rig.board.describe();
  const auto& b = rig.board.statistics();
  const auto& s = rig.streamer.statistics();
  std::ostringstream figures;
  figures << commands.size() << " lines in " << rig.clock.now() << " s simulated; "
          << b.corrupted_bytes << " corrupted bytes, " << b.dropped_lines << " dropped lines, "
          << b.lines_discarded << " discarded by the CRC, " << b.corrupted_lines_accepted
          << " corrupted lines accepted, " << b.duplicates_executed << " run twice; "
          << s.lines_resent << " resent, " << s.timeouts << " timeouts, " << b.underruns
          << " underruns";
  std::cout << "model_1 on reprapfirmware with faults: " << figures.str() << '\n';
  RecordProperty("figures", figures.str());
  EXPECT_GT(b.corrupted_bytes, 10000u);
  EXPECT_GT(b.dropped_lines, 100u);
  EXPECT_GT(b.lines_discarded, 1000u);
  EXPECT_EQ(b.duplicates_executed, 0u);
  std::size_t next = 1;
  for (const sim::LogEntry& entry : rig.board.log()) {
    if (!entry.line_number || *entry.line_number == 0) continue;  // M575, pokes
    ASSERT_EQ(*entry.line_number, static_cast<long>(next)) << "at " << entry.time << " s";
    // Every line as planned, those the board flags as touched by the corrupt fault included:
    // CRC-16 let no changed command through (Marlin's XOR let some pass). A flagged line that
    // ran as planned had its corruption where it does no harm: its newline turned into a
    // blank or '\r', or a poke's leading newline into a blank.
    ASSERT_EQ(entry.command, commands[next - 1]) << "corrupted: " << entry.corrupted;
    ++next;
  }
  EXPECT_EQ(next - 1, commands.size());
  EXPECT_TRUE(rig.streamer.board_errors().empty());
}

// `trunnion sim` on the head-table profile: the planned RRF G-code (G93, F on every G1,
// M83, M104/M109, T) is all taken by the RRF board, and it moves for the planned time.
TEST(LinksRrf, Model1TakesThePlannedTimeOnTheRrfBoard) {
  const testing::SimOutcome sim = testing::simulate_model_1(head_table());
  ASSERT_FALSE(sim.report.is_null());
  EXPECT_NE(sim.out.find("on the reprapfirmware board"), std::string::npos) << sim.out;
  std::cout << "model_1 on reprapfirmware: " << sim.moving_s << " s moving, plan " << sim.planned_s
            << " s, " << sim.report["simulation"]["underruns"] << " underruns\n";
  RecordProperty("board_moving_over_planned", std::to_string(sim.moving_s / sim.planned_s));
  EXPECT_GT(sim.moving_s, 0.99 * sim.planned_s);
  EXPECT_LT(sim.moving_s, 1.03 * sim.planned_s);
  EXPECT_EQ(sim.report["simulation"]["underruns"], 0);
}

}  // namespace
}  // namespace trunnion::test
