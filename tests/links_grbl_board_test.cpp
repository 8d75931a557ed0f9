// The simulated grblHAL board: character counting against its receive buffer, ok/error:N,
// realtime bytes, grbl's feed rule, G93; and the grbl streamer core streaming to it on
// simulated time with every line in the board's log once, in order.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "drivers/grbl_streamer.hpp"
#include "sim/grbl_board.hpp"

namespace trunnion::test {
namespace {

using sim::GrblBoard;

std::vector<std::string> reply_lines(GrblBoard& board) {
  std::vector<std::string> lines;
  std::string line;
  for (const char c : board.take_output()) {
    if (c == '\r' || c == '\n') {
      if (!line.empty()) lines.push_back(line);
      line.clear();
    } else {
      line.push_back(c);
    }
  }
  return lines;
}

TEST(LinksGrblBoard, BootsWithTheBannerAndResetsOnCtrlX) {
  GrblBoard board;
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"GrblHAL 1.1f ['$' or '$HELP' for help]"}));
  board.receive("G1 X10 F600\nG1 X20\nG1 X", 0.0);
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"ok", "ok"}));
  EXPECT_EQ(board.state(), "Run");
  EXPECT_GT(board.rx_used(), 0u);
  // In motion, as grblHAL's Simulator (tests/data/grblhal/xyzac5-reset.wire): ALARM:3, the
  // banner, the lock message; G-code refused until $X.
  board.receive("\x18", 0.5);
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"ALARM:3", "GrblHAL 1.1f ['$' or '$HELP' for help]",
                                      "[MSG:'$H'|'$X' to unlock]"}));
  EXPECT_EQ(board.state(), "Alarm");
  EXPECT_EQ(board.rx_used(), 0u);
  EXPECT_EQ(board.planner_used(), 0u);
  EXPECT_NEAR(board.position()[0], 5.0, 0.5);  // stopped half way through the first move
  board.receive("G1 X1 F600\n$X\n", 0.6);
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"error:9", "[MSG:Caution: Unlocked]", "ok"}));
  board.receive("\x18", 0.7);  // at rest: the banner alone
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"GrblHAL 1.1f ['$' or '$HELP' for help]"}));
  EXPECT_EQ(board.state(), "Idle");
}

// grblHAL keeps a line's N with its planner block and reports the running block's as Ln.
TEST(LinksGrblBoard, ReportsTheLineNumberOfTheRunningBlock) {
  GrblBoard board;
  reply_lines(board);
  board.receive("N7 G1 X10 F600\nN9 G1 X20\nG1 X30\n", 0.0);
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"ok", "ok", "ok"}));
  EXPECT_EQ(board.log()[0].command, "G1 X10 F600") << "the N is not part of the command";
  EXPECT_NE(board.status_report().find("|Bf:12,127|Ln:7|FS:"), std::string::npos)
      << board.status_report();
  board.advance(1.1);  // into the second move
  EXPECT_NE(board.status_report().find("|Ln:9|"), std::string::npos) << board.status_report();
  board.advance(2.2);  // the third has no N: no Ln
  EXPECT_EQ(board.status_report().find("Ln:"), std::string::npos) << board.status_report();
}

// The reset-after fault in motion: ALARM:3, the banner, the lock message; G-code refused
// with error:9 until $X.
TEST(LinksGrblBoard, AResetFaultInMotionRaisesAnAlarmUntilUnlocked) {
  sim::GrblBoardConfig config;
  config.faults.reset_after_lines = 2;
  GrblBoard board(config);
  reply_lines(board);
  board.receive("G1 X10 F600\nG1 X20\n", 0.0);
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"ok", "ok", "ALARM:3",
                                                          "GrblHAL 1.1f ['$' or '$HELP' for help]",
                                                          "[MSG:'$H'|'$X' to unlock]"}));
  EXPECT_EQ(board.state(), "Alarm");
  board.receive("G1 X5 F600\n$X\nG1 X5 F600\n", 0.1);  // the reset forgot F
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"error:9", "[MSG:Caution: Unlocked]", "ok", "ok"}));
  EXPECT_EQ(board.state(), "Run");
}

TEST(LinksGrblBoard, BytesBeyondTheReceiveBufferAreLost) {
  GrblBoard board;
  board.take_output();
  board.receive(std::string(200, 'G'), 0.0);
  EXPECT_EQ(board.rx_used(), 127u) << "the ring keeps one byte free";
  EXPECT_EQ(board.statistics().rx_overflow_bytes, 73u);
  // The status report shows what is free: 15 blocks, no bytes; MPos has the extruder axes
  // U and V after C.
  board.receive("?", 0.0);
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{
                "<Idle|MPos:0.000,0.000,0.000,0.000,0.000,0.000,0.000|Bf:15,0|FS:0,0>"}));
}

// grblHAL's codes (tests/data/grblhal/xyzac5-errors.wire): after an error every G-code line
// gets the same error until a `$` line or an empty line.
TEST(LinksGrblBoard, AnswersErrorsWithGrblCodesAndLocksAfterOne) {
  GrblBoard board;
  board.take_output();
  board.receive("G1 X10\nG0 X1\n\nM104 S200\n$X\nG1 X1.2.3 F100\n\nQ5\n\nG1 X1 Q2 F100\n\n", 0.0);
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"error:22", "error:22", "ok", "error:20", "ok", "error:2",
                                      "ok", "error:1", "ok", "error:36", "ok"}));
  EXPECT_EQ(board.statistics().errors, 6u);
  board.receive("G1 X1 E2 F100\nG1 X2 F100\n$X\nG92 E0\n$X\nG1 X1 U2 V3 F100\nG4 P0\n", 0.0);
  EXPECT_EQ(reply_lines(board),
            (std::vector<std::string>{"error:36", "error:36", "ok", "error:26", "ok", "ok"}));
  // The dwell is answered once the move before it has run: U and V are the extruder axes.
  while (const std::optional<double> next = board.next_event()) board.advance(*next);
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"ok"}));
  EXPECT_DOUBLE_EQ(board.position()[5], 2.0);
  EXPECT_NE(board.status_report().find("MPos:1.000,0.000,0.000,0.000,0.000,2.000,3.000|"),
            std::string::npos)
      << board.status_report();
  board.receive(std::string(90, ' ') + "G0 X1\n", 0.0);
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"error:11"}));
}

TEST(LinksGrblBoard, FeedIsTheLengthInAllAxesTogetherAndG93IsInverseTime) {
  GrblBoard board;
  board.take_output();
  // 30 mm and 40° together: 50 units at 3000 units/min, from rest to rest at 1500 units/s².
  board.receive("G1 X30 C40 F3000\n", 0.0);
  ASSERT_TRUE(board.next_event());
  const double ramp = 50.0 * 50.0 / 1500.0;
  EXPECT_NEAR(*board.next_event(), 2.0 * 50.0 / 1500.0 + (50.0 - ramp) / 50.0, 1e-9);
  board.advance(*board.next_event());
  EXPECT_EQ(board.state(), "Idle");
  EXPECT_DOUBLE_EQ(board.position()[4], 40.0);
  // G93: F30 means the move takes 1/30 minute, whatever its length.
  board.receive("G93\nG1 X10 B20 F30\n", 10.0);
  ASSERT_TRUE(board.next_event());
  EXPECT_NEAR(*board.next_event(), 12.0, 1e-9);
  board.receive("G1 X0\n", 10.0);  // G93 needs F on every move
  EXPECT_EQ(reply_lines(board), (std::vector<std::string>{"ok", "ok", "ok", "error:22"}));
}

TEST(LinksGrblBoard, FeedHoldStopsTheAxesUntilResumed) {
  GrblBoard board;
  board.take_output();
  board.receive("G1 X100 F6000\n", 0.0);
  const double end = *board.next_event();
  board.advance(0.5);
  board.receive("!", 0.5);
  board.receive("?", 0.6);
  board.advance(5.0);
  board.receive("?", 5.0);
  const std::vector<std::string> held = reply_lines(board);
  ASSERT_EQ(held.size(), 3u);  // ok, two reports
  EXPECT_EQ(held[1].rfind("<Hold:0|", 0), 0u) << held[1];
  EXPECT_EQ(held[1], held[2]) << "the axes moved during the hold";
  EXPECT_FALSE(board.next_event());
  board.receive("~", 5.0);
  ASSERT_TRUE(board.next_event());
  EXPECT_NEAR(*board.next_event(), end + 4.5, 1e-9);
  board.advance(*board.next_event());
  EXPECT_DOUBLE_EQ(board.position()[0], 100.0);
}

// The grbl streamer core against the board, no wire: the board's buffer never overflows and
// every line is executed once, in order.
TEST(LinksGrblBoard, CharacterCountingStreamRunsEveryLineOnceInOrder) {
  std::mt19937 random(7);
  std::uniform_real_distribution<double> coordinate(-40.0, 40.0);
  std::vector<std::string> commands = {"G90", "G94"};
  for (int i = 0; i < 400; ++i) {
    commands.push_back(fmt::format(
        "G1 X{:.3f} Y{:.3f} Z{:.3f} B{:.3f} C{:.3f} F{}", coordinate(random), coordinate(random),
        coordinate(random) + 50.0, coordinate(random), coordinate(random), i % 3 ? 6000 : 1200));
  }
  commands.push_back("G93");
  commands.push_back("G1 X0 Y0 Z10 B0 C0 F120");
  commands.push_back("G94");

  GrblBoard board;
  board.take_output();  // the host waits for the banner before streaming
  drivers::GrblStreamer streamer(commands);
  double now = 0.0;
  std::size_t most_buffered = 0;
  for (int guard = 0; guard < 1'000'000; ++guard) {
    bool activity = false;
    const std::string bytes = streamer.next_bytes(now);
    if (!bytes.empty()) {
      board.receive(bytes, now);
      activity = true;
    }
    most_buffered = std::max(most_buffered, board.rx_used());
    for (const std::string& line : reply_lines(board)) {
      streamer.on_reply(line, now);
      activity = true;
    }
    if (streamer.state() != drivers::GrblState::streaming) break;
    if (activity) continue;
    std::optional<double> next = board.next_event();
    const std::optional<double> deadline = streamer.deadline();
    if (deadline && (!next || *deadline < *next)) next = deadline;
    ASSERT_TRUE(next) << "nothing left to happen at " << now << " s";
    now = std::max(now, *next);
    board.advance(now);
    streamer.on_time(now);
  }
  ASSERT_EQ(streamer.state(), drivers::GrblState::done) << streamer.failure();
  EXPECT_TRUE(streamer.line_errors().empty());
  while (const std::optional<double> next = board.next_event()) board.advance(*next);

  EXPECT_EQ(board.statistics().rx_overflow_bytes, 0u);
  EXPECT_LE(most_buffered, 128u);
  EXPECT_GT(most_buffered, 64u) << "the buffer was never used";
  EXPECT_GT(board.statistics().status_reports, 10u);
  ASSERT_EQ(board.log().size(), commands.size());
  for (std::size_t i = 0; i < commands.size(); ++i) {
    ASSERT_EQ(board.log()[i].command, commands[i]) << "entry " << i;
  }
  EXPECT_DOUBLE_EQ(board.position()[2], 10.0);
  EXPECT_EQ(board.state(), "Idle");
}

}  // namespace
}  // namespace trunnion::test
