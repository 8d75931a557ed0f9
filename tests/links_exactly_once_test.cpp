// Holes in the streaming exactly-once guarantee: a RepRapFirmware board and a lost link (it
// runs a line sent twice), a line the board did not understand, resend requests for lines
// not in flight, and board errors that must stop a job. docs/links.md, "Exactly once".
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "host/simulated_rig.hpp"
#include "sim/fault_spec.hpp"
#include "sim/line_board.hpp"

namespace trunnion::drivers {
namespace {

using host::SimulatedRig;

sim::BoardConfig rrf_board(const std::string& faults) {
  sim::BoardConfig config = sim::reprapfirmware_board({});
  config.faults = *sim::parse_fault_spec(faults).spec;
  return config;
}

// How many times each numbered line of the stream ran on the board.
std::vector<int> runs_per_line(const sim::LineBoard& board, std::size_t lines) {
  std::vector<int> runs(lines + 1, 0);
  for (const sim::LogEntry& entry : board.log()) {
    if (!entry.line_number || *entry.line_number <= 0) continue;
    if (static_cast<std::size_t>(*entry.line_number) <= lines) {
      ++runs[static_cast<std::size_t>(*entry.line_number)];
    }
  }
  return runs;
}

// Extruding moves in M83: every one runs a second time as a second bead.
std::vector<std::string> extruding_moves(int count) {
  std::vector<std::string> commands = {"G90", "M83"};
  for (int i = 0; i < count; ++i) {
    commands.push_back(i % 2 ? "G1 X50 E0.5 F3000" : "G1 X-50 E0.5 F3000");
  }
  return commands;
}

TEST(LinksExactlyOnce, RrfDisconnectWithAnExtrusionInFlightStopsAndNamesTheLine) {
  const std::vector<std::string> commands = extruding_moves(60);
  SimulatedRig rig(rrf_board("disconnect-after=30"), commands, reprapfirmware_streamer());
  rig.reconnect_after_disconnect(1.0);
  ASSERT_TRUE(rig.run(10000.0)) << rig.streamer.describe();
  rig.finish_moves(1000.0);
  EXPECT_EQ(rig.streamer.state(), StreamState::failed);
  EXPECT_NE(rig.streamer.failure().find("whether it ran is unknown"), std::string::npos)
      << rig.streamer.failure();
  EXPECT_NE(rig.streamer.failure().find("line 29 (`G1 "), std::string::npos)
      << rig.streamer.failure();
  EXPECT_EQ(rig.board.statistics().duplicates_executed, 0u);
  const std::vector<int> runs = runs_per_line(rig.board, commands.size());
  for (std::size_t n = 1; n < runs.size(); ++n) EXPECT_LE(runs[n], 1) << "line " << n;
}

TEST(LinksExactlyOnce, RrfDisconnectWithAnAbsoluteMoveInFlightContinues) {
  std::vector<std::string> commands = {"G90", "M82"};
  for (int i = 0; i < 60; ++i) commands.push_back(i % 2 ? "G1 X50 F3000" : "G1 X-50 F3000");
  SimulatedRig rig(rrf_board("disconnect-after=30"), commands, reprapfirmware_streamer());
  rig.reconnect_after_disconnect(1.0);
  ASSERT_TRUE(rig.run(10000.0)) << rig.streamer.describe();
  ASSERT_EQ(rig.streamer.state(), StreamState::done) << rig.streamer.failure();
  EXPECT_EQ(rig.streamer.statistics().reconnects, 1u);
  EXPECT_EQ(rig.streamer.statistics().lines_repeated_after_reconnect, 1u);
  const std::vector<int> runs = runs_per_line(rig.board, commands.size());
  for (std::size_t n = 1; n < runs.size(); ++n) {
    EXPECT_GE(runs[n], 1) << "line " << n;
    // Only a line whose repeat is harmless ran twice.
    if (runs[n] > 1) {
      EXPECT_TRUE(repeat_is_harmless(commands, n - 1)) << "line " << n;
    }
  }
}

TEST(LinksExactlyOnce, RepeatIsHarmlessOnlyForIdempotentCommands) {
  const std::vector<std::string> c = {"G90",   "M83",      "G1 X1 E1",  "G1 X2", "G91",
                                      "G1 X1", "G2 X1 I1", "M104 S200", "T1",    "M999"};
  EXPECT_TRUE(repeat_is_harmless(c, 0));
  EXPECT_FALSE(repeat_is_harmless(c, 2));  // relative extrusion
  EXPECT_TRUE(repeat_is_harmless(c, 3));   // absolute, no E
  EXPECT_FALSE(repeat_is_harmless(c, 5));  // G91
  EXPECT_FALSE(repeat_is_harmless(c, 6));  // an arc
  EXPECT_TRUE(repeat_is_harmless(c, 7));
  EXPECT_TRUE(repeat_is_harmless(c, 8));
  EXPECT_FALSE(repeat_is_harmless(c, 9));  // unknown
  EXPECT_TRUE(repeat_is_harmless({"M82", "G1 X1 E5"}, 1));
}

TEST(LinksExactlyOnce, AnUnknownCommandStopsTheStreamLikeABoardError) {
  // `G13X...`: a corrupted line whose XOR checksum still passed.
  const std::vector<std::string> commands = {"G90",    "G1 X10 F3000", "G13X10", "G1 X20",
                                             "G1 X30", "G1 X40",       "G1 X50", "G1 X60"};
  sim::BoardConfig config;
  SimulatedRig rig(config, commands);
  ASSERT_TRUE(rig.run(1000.0)) << rig.streamer.describe();
  EXPECT_EQ(rig.streamer.state(), StreamState::failed);
  EXPECT_EQ(rig.streamer.statistics().board_errors, 1u);
  ASSERT_EQ(rig.streamer.board_errors().size(), 1u);
  EXPECT_NE(rig.streamer.board_errors()[0].find("line 3 (`G13X10`)"), std::string::npos)
      << rig.streamer.board_errors()[0];
  EXPECT_NE(rig.streamer.failure().find("did not run line 3 (`G13X10`) as written"),
            std::string::npos)
      << rig.streamer.failure();
  // Nothing after the refused line's window: the last line never reached the board.
  for (const sim::LogEntry& entry : rig.board.log()) EXPECT_NE(entry.command, "G1 X60");
}

TEST(LinksExactlyOnce, UnknownCommandCountsOnlyForANumberedLine) {
  LineStreamer streamer({"G1 X1", "G13 X1", "G1 X3"});
  streamer.next_bytes(0.0);
  streamer.on_reply("ok N0 P16 B3", 0.0);
  streamer.next_bytes(0.0);
  streamer.on_reply("ok N1 P16 B3", 0.1);
  // A fragment cut from a line by a corrupted newline: run unnumbered, its ok names no line.
  streamer.on_reply("echo:Unknown command: \"9 Y-13.1\"", 0.1);
  streamer.on_reply("ok P16 B3", 0.1);
  EXPECT_EQ(streamer.state(), StreamState::streaming) << streamer.failure();
  streamer.on_reply("echo:Unknown command: \"G13 X1\"", 0.2);
  streamer.on_reply("ok N2 P16 B3", 0.2);
  EXPECT_EQ(streamer.state(), StreamState::failed);
  EXPECT_NE(streamer.failure().find("line 2 (`G13 X1`)"), std::string::npos)
      << streamer.failure();
  EXPECT_EQ(streamer.confirmed_lines(), 1u);
}

TEST(LinksExactlyOnce, EveryBoardErrorIsCountedWhenTheStreamGoesOn) {
  StreamerConfig config;
  config.stop_on_board_error = false;  // a script the operator typed runs to its end
  std::vector<std::string> commands(250, "M999");
  sim::BoardConfig board;
  SimulatedRig rig(board, commands, config);
  ASSERT_TRUE(rig.run(1000.0)) << rig.streamer.describe();
  EXPECT_EQ(rig.streamer.state(), StreamState::done);
  EXPECT_EQ(rig.streamer.statistics().board_errors, 250u);
  EXPECT_EQ(rig.streamer.board_errors().size(), 250u);
}

TEST(LinksExactlyOnce, ResendRequestsForLinesNotInFlightAreIgnored) {
  LineStreamer streamer({"G1 X1", "G1 X2", "G1 X3", "G1 X4", "G1 X5"});
  EXPECT_EQ(streamer.next_bytes(0.0), numbered_line(0, "M110") + "\n");
  streamer.on_reply("Resend: 0", 0.0);  // spurious, at the very start
  EXPECT_EQ(streamer.state(), StreamState::streaming) << streamer.failure();
  streamer.on_reply("ok N0 P16 B3", 0.0);
  streamer.next_bytes(0.0);  // lines 1..4
  streamer.on_reply("ok N1 P16 B3", 0.1);
  streamer.on_reply("ok N2 P16 B3", 0.1);
  streamer.on_reply("Resend: 1", 0.1);  // already acknowledged
  streamer.on_reply("Resend: 9", 0.1);  // never sent
  EXPECT_EQ(streamer.state(), StreamState::streaming) << streamer.failure();
  EXPECT_EQ(streamer.confirmed_lines(), 2u);
  EXPECT_EQ(streamer.statistics().stale_resends_ignored, 3u);
  streamer.on_reply("ok N3 P16 B3", 0.2);
  streamer.on_reply("ok N4 P16 B3", 0.2);
  EXPECT_EQ(streamer.next_bytes(0.2), numbered_line(5, "G1 X5") + "\n");
  streamer.on_reply("ok N5 P16 B3", 0.3);
  EXPECT_EQ(streamer.state(), StreamState::done);
  EXPECT_EQ(streamer.statistics().lines_resent, 0u);
}

TEST(LinksExactlyOnce, SpuriousResendsOfTheHandshakeDoNotFailTheStream) {
  sim::BoardConfig config;
  config.faults = *sim::parse_fault_spec("resend=0.5").spec;
  std::vector<std::string> commands = {"G90"};
  for (int i = 0; i < 40; ++i) commands.push_back(i % 2 ? "G1 X5 F3000" : "G1 X-5 F3000");
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    config.seed = seed;
    SimulatedRig rig(config, commands);
    ASSERT_TRUE(rig.run(1000.0)) << rig.streamer.describe();
    EXPECT_EQ(rig.streamer.state(), StreamState::done) << seed << ": " << rig.streamer.failure();
  }
}

}  // namespace
}  // namespace trunnion::drivers
