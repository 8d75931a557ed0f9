// The simulated Marlin board as a pure state machine: bytes in, replies out, time advanced
// by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "drivers/line_streamer.hpp"
#include "sim/fault_spec.hpp"
#include "sim/line_board.hpp"

namespace trunnion::sim {
namespace {

using drivers::numbered_line;

int count(const std::string& text, const std::string& what) {
  int n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) {
    ++n;
  }
  return n;
}

struct Board {
  explicit Board(BoardConfig config = {}) : board(std::move(config)) { board.take_output(); }
  // Sends line `number` with its checksum; returns what the board said.
  std::string send(long number, const std::string& command, double now = 0.0) {
    board.receive(numbered_line(number, command) + "\n", now);
    return board.take_output();
  }
  LineBoard board;
};

TEST(LinksBoard, AnswersOkOnlyWhenAMoveEnteredThePlanner) {
  Board b;
  std::string replies = b.send(0, "M110");
  // Long moves: each takes seconds, so the planner fills and stays full.
  for (long n = 1; n <= 18; ++n) {
    replies += b.send(n, "G1 X" + std::to_string(n % 2 == 0 ? 0 : 100) + " F600");
  }
  EXPECT_EQ(count(replies, "ok N"), 1 + 16);  // M110 and the 16 planner blocks
  EXPECT_NE(replies.find("ok N16 P0 B"), std::string::npos);
  EXPECT_EQ(b.board.planner_depth(), 16u);
  EXPECT_NE(b.board.describe().find("2 commands buffered"), std::string::npos)
      << b.board.describe();
  // The waiting move keeps the host informed; when the first block completes, the next
  // move takes its place and is answered.
  std::string later;
  while (later.find("ok") == std::string::npos) {
    b.board.advance(*b.board.next_event());
    later += b.board.take_output();
  }
  EXPECT_NE(later.find("busy: processing\n"), std::string::npos);
  EXPECT_NE(later.find("ok N17 P0 B3\n"), std::string::npos) << later;
}

TEST(LinksBoard, BuffersFourCommandsAndLeavesTheRestUnread) {
  Board b;
  b.send(0, "M110");
  std::string replies;
  for (long n = 1; n <= 16; ++n)
    replies += b.send(n, "G1 X" + std::to_string(n % 2 * 100) + " F600");
  for (long n = 17; n <= 22; ++n)
    replies += b.send(n, "G1 X" + std::to_string(n % 2 * 100) + " F600");
  EXPECT_NE(b.board.describe().find("4 commands buffered"), std::string::npos)
      << b.board.describe();
  EXPECT_EQ(b.board.describe().find(" 0 bytes unparsed"), std::string::npos);
}

TEST(LinksBoard, M114ReportsTheRotaryAxes) {
  Board b;
  b.send(0, "M110");
  b.send(1, "G92 X1 Y2 Z3 B4 C5 E6");
  const std::string reply = b.send(2, "M114");
  EXPECT_EQ(reply, "X:1.000 Y:2.000 Z:3.000 B:4.0000 C:5.0000 E:6.00000\nok N2 P16 B4\n");
}

TEST(LinksBoard, M105ReportsTemperaturesOnItsOk) {
  Board b;
  b.board.receive("M105\n", 0.0);
  const std::string reply = b.board.take_output();
  EXPECT_EQ(reply.rfind("ok T:25.0 /0.0 B:25.0 /0.0", 0), 0u) << reply;
}

// Seconds the board plans for one move from rest, read from its next event.
double move_seconds(const std::string& move) {
  Board b;
  b.send(0, "M110");
  b.send(1, move);
  const double start = *b.board.next_event();  // after the planner's first-move delay
  b.board.advance(start);
  return *b.board.next_event() - start;
}

TEST(LinksBoard, TimesMovesWithMarlinsFeedRuleAndItsAcceleration) {
  // XYZ length at F: 100 mm at 100 mm/s with 1500 mm/s²: ramps of 1/15 s each, then cruise.
  EXPECT_NEAR(move_seconds("G1 X60 Y80 F6000"),
              2.0 / 15.0 + (100.0 - 100.0 * 100.0 / 1500.0) / 100.0, 1e-9);
  // Only rotary axes: F is degrees per minute; 90° at 10°/s with 1350°/s².
  EXPECT_NEAR(move_seconds("G1 C90 F600"), 2.0 * 10.0 / 1350.0 + (90.0 - 100.0 / 1350.0) / 10.0,
              1e-9);
  // Rotaries ride along a linear move: its XYZ length alone sets the time.
  EXPECT_NEAR(move_seconds("G1 X100 C90 F6000"), move_seconds("G1 X100 F6000"), 1e-12);
  // Extrusion only: the E length at F.
  EXPECT_NEAR(move_seconds("G1 E10 F600"), 2.0 * 10.0 / 3000.0 + (10.0 - 100.0 / 3000.0) / 10.0,
              1e-9);
  // Too short to cruise: a triangle.
  EXPECT_NEAR(move_seconds("G1 X1 F6000"), 2.0 * std::sqrt(1.0 / 1500.0), 1e-9);
}

TEST(LinksBoard, AMoveOutsideTheSoftLimitsIsAnError) {
  BoardConfig config;
  config.soft_limits[0] = {true, -200.0, 200.0};
  Board b(config);
  b.send(0, "M110");
  const std::string reply = b.send(1, "G1 X250 F3000");
  EXPECT_NE(reply.find("Error:Move out of soft limits: X250.0000 outside [-200, 200]"),
            std::string::npos)
      << reply;
  EXPECT_NE(reply.find("ok N1"), std::string::npos);
  EXPECT_EQ(b.board.position()[0], 0.0);
  EXPECT_EQ(b.board.statistics().limit_errors, 1u);
}

TEST(LinksBoard, AChecksumMismatchAsksForTheLineAgain) {
  Board b;
  b.send(0, "M110");
  b.board.receive("N1 G28*0\n", 0.0);
  EXPECT_EQ(b.board.take_output(), "Error:checksum mismatch, Last Line: 0\nResend: 1\nok\n");
  // A line out of order, and a checksum without a line number, are refused the same way.
  EXPECT_NE(b.send(2, "G28").find("Line Number is not Last Line Number+1"), std::string::npos);
  b.board.receive("G28*5\n", 0.0);
  EXPECT_NE(b.board.take_output().find("No Line Number with checksum"), std::string::npos);
  EXPECT_EQ(b.board.statistics().resends_requested, 3u);
}

TEST(LinksBoard, DropsADuplicateLineWithAnOk) {
  Board b;
  b.send(0, "M110");
  b.send(1, "G92 X5");
  EXPECT_EQ(b.send(1, "G92 X5"), "ok N1 P16 B4\n");
  EXPECT_EQ(b.board.statistics().duplicates_dropped, 1u);
  EXPECT_EQ(b.board.log().size(), 2u);  // M110 and the first G92 only
  EXPECT_EQ(b.board.log().back().command, "G92 X5");
  EXPECT_EQ(b.board.log().back().line_number, 1);
}

TEST(LinksBoard, RefusesLinesOverMarlinsLengthLimit) {
  Board b;
  b.send(0, "M110");
  const std::string reply = b.send(1, "G1 X1 ; " + std::string(100, 'x'));
  EXPECT_NE(reply.find("Line too long"), std::string::npos) << reply;
  EXPECT_NE(reply.find("Resend: 1"), std::string::npos);
}

TEST(LinksBoard, M109WaitsForTheHeaterAndSaysBusy) {
  Board b;
  b.send(0, "M110");
  std::string replies = b.send(1, "M109 S205");
  double now = 0.0;
  while (auto next = b.board.next_event()) {
    now = *next;
    b.board.advance(now);
    replies += b.board.take_output();
  }
  // First order: 180 K to go, within 1 K after tau * ln(180).
  EXPECT_NEAR(now, 15.0 * std::log(180.0), 1e-6);
  EXPECT_EQ(count(replies, "busy: processing"), static_cast<int>(now / 2.0));
  EXPECT_NE(replies.find("ok N1"), std::string::npos);
  EXPECT_NEAR(b.board.temperature(0, now), 204.0, 1e-6);
}

TEST(LinksBoard, G28HomesToTheEndstopsAfterTheQueuedMoves) {
  BoardConfig config;
  config.home_position = {-200.0, -200.0, 230.0, 0.0, 0.0, 0.0};
  Board b(config);
  b.send(0, "M110");
  b.send(1, "G1 X10 F600");
  EXPECT_EQ(b.send(2, "G28"), "");  // waits for the move, then homes
  while (auto next = b.board.next_event()) b.board.advance(*next);
  EXPECT_NE(b.board.take_output().find("ok N2"), std::string::npos);
  EXPECT_EQ(b.board.position()[0], -200.0);
  EXPECT_EQ(b.board.position()[2], 230.0);
}

TEST(LinksBoard, CountsAnUnderrunWhenThePlannerRunsDryMidJob) {
  Board b;
  b.send(0, "M110");
  b.send(1, "G1 X10 F600");
  b.board.advance(*b.board.next_event());  // the move starts
  const double done = *b.board.next_event();
  b.board.advance(done + 0.5);  // the host is late with the next line
  b.send(2, "G1 X20 F600", done + 0.5);
  EXPECT_EQ(b.board.statistics().underruns, 1u);
}

TEST(LinksBoard, M112KillsAtOnceAheadOfTheQueue) {
  Board b;
  b.send(0, "M110");
  for (long n = 1; n <= 20; ++n) b.send(n, "G1 X" + std::to_string(n % 2 * 100) + " F600");
  b.board.receive("M112\n", 1.0);
  EXPECT_NE(b.board.take_output().find("kill() called"), std::string::npos);
  EXPECT_TRUE(b.board.statistics().killed);
  EXPECT_EQ(b.board.planner_depth(), 0u);
  EXPECT_EQ(b.send(21, "G28", 2.0), "");  // dead until reset
}

TEST(LinksBoard, AResetFaultPrintsTheBootBanner) {
  BoardConfig config;
  config.faults = *parse_fault_spec("reset-after=2").spec;
  Board b(config);
  b.send(0, "M110");
  EXPECT_NE(b.send(1, "G92 X1").find("start\n"), std::string::npos);
  EXPECT_EQ(b.board.statistics().resets, 1u);
}

TEST(LinksFaultSpec, ParsesRatesAndCountsAndExplainsMistakes) {
  const FaultSpecResult spec = parse_fault_spec(
      "corrupt=0.01,drop=0.005,resend=0.005,lose-ok=0.001,stall-after=10,reset-after=20,"
      "disconnect-after=30");
  ASSERT_TRUE(spec.spec) << spec.error;
  EXPECT_EQ(spec.spec->corrupt_per_byte, 0.01);
  EXPECT_EQ(spec.spec->lose_ok_per_reply, 0.001);
  EXPECT_EQ(spec.spec->disconnect_after_lines, 30u);
  EXPECT_TRUE(parse_fault_spec("").spec);
  EXPECT_EQ(parse_fault_spec("corrupt=2").error,
            "fault corrupt=2: expected a rate between 0 and 1");
  EXPECT_NE(parse_fault_spec("explode=1").error.find("unknown fault 'explode'"), std::string::npos);
  EXPECT_NE(parse_fault_spec("stall-after=x").error.find("whole number"), std::string::npos);
  EXPECT_NE(parse_fault_spec("drop").error.find("no '=value'"), std::string::npos);
}

TEST(LinksFaultSpec, ReceivedLinesSplitIntoNumberCommandAndChecksum) {
  const ReceivedLine line = split_received_line(
      "N12 G1 X5 ; note*" + std::to_string(drivers::line_checksum("N12 G1 X5 ; note")));
  EXPECT_EQ(line.line_number, 12);
  EXPECT_EQ(line.command, "G1 X5");
  EXPECT_EQ(line.checksum, line.computed_checksum);
  EXPECT_TRUE(split_received_line("G1 X5*300").checksum_malformed);
}

}  // namespace
}  // namespace trunnion::sim
