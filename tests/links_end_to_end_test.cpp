// Host and board together on the simulated serial link at 115200 baud, in simulated time:
// the whole model_1 plan with faults, resets, stalls and an emergency stop.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>

#include "drivers/board_profile.hpp"
#include "host/plan_command.hpp"
#include "host/simulated_rig.hpp"
#include "machine_profiles/profile.hpp"
#include "planned_commands.hpp"
#include "shipped_profile.hpp"
#include "sim/profile_boards.hpp"

namespace trunnion::test {
using host::SimulatedRig;
namespace {

const std::string kSource = TRUNNION_SOURCE_DIR;

profile::MachineProfile reference_profile() {
  return trunnion::testing::shipped_profile("bc-table-reference");
}

// The model_1 plan's commands, planned once per test run.
const std::vector<std::string>& model_1_commands() {
  static const std::vector<std::string> commands = trunnion::testing::planned_commands(
      reference_profile(), kSource + "/examples/model_1/waypoint");
  return commands;
}

using trunnion::testing::final_joints;

// Every numbered line exactly once and in order, each as it was planned — except the
// lines whose corruption Marlin's XOR checksum could not see, which the board flags.
void expect_log_holds_every_line_once_in_order(const sim::LineBoard& board,
                                               const std::vector<std::string>& commands) {
  std::size_t next = 1;
  for (const sim::LogEntry& entry : board.log()) {
    if (!entry.line_number || *entry.line_number == 0) continue;  // pokes, the M110
    ASSERT_EQ(*entry.line_number, static_cast<long>(next)) << "at " << entry.time << " s";
    if (!entry.corrupted) {
      ASSERT_EQ(entry.command, commands[next - 1]);
    }
    ++next;
  }
  EXPECT_EQ(next - 1, commands.size());
}

// Every board error the streamer reports names a line the board ran corrupted.
void expect_errors_name_corrupted_lines(const SimulatedRig& rig) {
  for (const std::string& error : rig.streamer.board_errors()) {
    ASSERT_EQ(error.rfind("line ", 0), 0u) << error;
    const long number = std::stol(error.substr(5));
    bool corrupted = false;
    for (const sim::LogEntry& entry : rig.board.log()) {
      corrupted = corrupted || (entry.line_number == number && entry.corrupted);
    }
    EXPECT_TRUE(corrupted) << error;
  }
}

std::string figures(const SimulatedRig& rig) {
  const auto& s = rig.streamer.statistics();
  const auto& b = rig.board.statistics();
  std::ostringstream text;
  text << rig.streamer.confirmed_lines() << " lines in " << rig.clock.now()
       << " s simulated; faults: " << b.corrupted_bytes << " corrupted bytes, " << b.dropped_lines
       << " dropped lines, " << b.spurious_resends << " spurious resends; host: " << s.lines_sent
       << " transmissions, " << s.lines_resent << " resent, " << s.resend_requests
       << " resend requests honoured, " << s.stale_resends_ignored << " stale ignored, "
       << s.timeouts << " timeouts; board: " << b.duplicates_dropped << " duplicates dropped, "
       << b.corrupted_lines_accepted << " corrupted lines passed the checksum, " << b.underruns
       << " underruns";
  return text.str();
}

TEST(LinksEndToEnd, Model1PlanSurvivesCorruptionDropsAndSpuriousResends) {
  const std::vector<std::string>& commands = model_1_commands();
  sim::BoardConfig config = sim::board_config(reference_profile());
  config.faults = *sim::parse_fault_spec("corrupt=0.01,drop=0.005,resend=0.005").spec;
  config.seed = 5;
  // A line the XOR checksum let through corrupted may not run as written; the stream would
  // stop at it (LinksExactlyOnce). Here the link is what is tested: such lines are counted.
  drivers::StreamerConfig streamer;
  streamer.stop_on_board_error = false;
  SimulatedRig rig(config, commands, streamer);
  ASSERT_TRUE(rig.run(20000.0)) << rig.streamer.describe() << " / " << rig.board.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  std::cout << "model_1 with faults: " << figures(rig) << '\n';
  RecordProperty("figures", figures(rig));
  EXPECT_GT(rig.board.statistics().corrupted_bytes, 10000u);
  EXPECT_GT(rig.board.statistics().dropped_lines, 100u);
  EXPECT_GT(rig.board.statistics().spurious_resends, 100u);
  expect_log_holds_every_line_once_in_order(rig.board, commands);
  const std::array<double, 5> expected = final_joints(commands);
  for (std::size_t k = 0; k < 5; ++k) EXPECT_EQ(rig.board.position()[k], expected[k]) << k;
  // The XOR checksum's blind spot: two corrupted bytes flipped alike. Rare (about 1 in 255
  // lines with two corruptions), not zero; the board counts each.
  EXPECT_LT(rig.board.statistics().corrupted_lines_accepted, 100u);
  // Each board error is one of those lines, named by its number.
  EXPECT_LE(rig.streamer.board_errors().size(), rig.board.statistics().corrupted_lines_accepted);
  expect_errors_name_corrupted_lines(rig);
}

TEST(LinksEndToEnd, EveryRateFaultAtOnceOnAPlanLikeJob) {
  // The first 6000 lines of model_1 with lost oks added to corruption, drops and spurious
  // resends.
  const std::vector<std::string>& plan = model_1_commands();
  const std::vector<std::string> commands(plan.begin(), plan.begin() + 6000);
  sim::BoardConfig config = sim::board_config(reference_profile());
  config.faults =
      *sim::parse_fault_spec("corrupt=0.01,drop=0.005,resend=0.005,lose-ok=0.01").spec;
  config.seed = 11;
  drivers::StreamerConfig streamer;
  streamer.stop_on_board_error = false;  // as above
  SimulatedRig rig(config, commands, streamer);
  ASSERT_TRUE(rig.run(20000.0)) << rig.streamer.describe() << " / " << rig.board.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  EXPECT_GT(rig.board.statistics().lost_oks, 50u);
  std::cout << "6000 lines, every rate fault: " << figures(rig) << '\n';
  expect_log_holds_every_line_once_in_order(rig.board, commands);
  expect_errors_name_corrupted_lines(rig);
}

TEST(LinksEndToEnd, Model1PlanStreamsWithoutUnderrunsAt115200) {
  const std::vector<std::string>& commands = model_1_commands();
  SimulatedRig rig(sim::board_config(reference_profile()), commands);
  ASSERT_TRUE(rig.run(20000.0)) << rig.streamer.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  std::cout << "model_1 clean: " << figures(rig) << ", "
            << rig.link.statistics().bytes_a_to_b / static_cast<double>(commands.size())
            << " bytes per line\n";
  EXPECT_EQ(rig.board.statistics().underruns, 0u);
  EXPECT_EQ(rig.streamer.statistics().resend_requests, 0u);
  // The M110 is repeated because the boot banner arrived after it had gone out; that is the
  // handshake, not a resend, so a clean link shows none.
  EXPECT_EQ(rig.streamer.statistics().lines_resent, 0u);
  EXPECT_EQ(rig.streamer.statistics().lines_sent, commands.size() + 2);  // M110 twice
  expect_log_holds_every_line_once_in_order(rig.board, commands);
}

std::vector<std::string> long_moves(int count) {
  std::vector<std::string> commands = {"G28", "G90"};
  for (int i = 0; i < count; ++i) commands.push_back(i % 2 ? "G1 X50 F3000" : "G1 X-50 F3000");
  return commands;
}

TEST(LinksEndToEnd, ABoardResetMidJobStopsTheStreamAndSaysWhy) {
  sim::BoardConfig config;
  config.faults = *sim::parse_fault_spec("reset-after=50").spec;
  SimulatedRig rig(config, long_moves(200));
  ASSERT_TRUE(rig.run(1000.0));
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::failed);
  EXPECT_NE(rig.streamer.failure().find("the board reset"), std::string::npos)
      << rig.streamer.failure();
  // Nothing was sent after the banner: the rebooted board took no line.
  EXPECT_EQ(rig.board.statistics().lines_accepted, 50u);
}

TEST(LinksEndToEnd, AStalledBoardMakesTheHostGiveUpWithAClearError) {
  sim::BoardConfig config;
  config.faults = *sim::parse_fault_spec("stall-after=30").spec;
  SimulatedRig rig(config, long_moves(200));
  ASSERT_TRUE(rig.run(1000.0));
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::failed);
  EXPECT_NE(rig.streamer.failure().find("no reply from the board for 20.0 s after 3 pokes"),
            std::string::npos)
      << rig.streamer.failure();
  EXPECT_EQ(rig.streamer.statistics().pokes, 3u);
}

TEST(LinksEndToEnd, ADisconnectHoldsThenContinuesWithNothingLostOrDoubled) {
  sim::BoardConfig config;
  config.faults = *sim::parse_fault_spec("disconnect-after=80").spec;
  const std::vector<std::string> commands = long_moves(200);
  SimulatedRig rig(config, commands);
  rig.reconnect_after_disconnect(1.0);  // a new cable, the same board
  ASSERT_TRUE(rig.run(10000.0)) << rig.streamer.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  EXPECT_EQ(rig.streamer.statistics().reconnects, 1u);
  expect_log_holds_every_line_once_in_order(rig.board, commands);
}

TEST(LinksEndToEnd, ALinkThatStaysAwayFailsTheStream) {
  sim::BoardConfig config;
  config.faults = *sim::parse_fault_spec("disconnect-after=30").spec;
  SimulatedRig rig(config, long_moves(100));
  rig.session.reconnect_with([]() -> hal::ByteStream* { return nullptr; }, 0.5, 5.0);
  ASSERT_TRUE(rig.run(10000.0));
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::failed);
  EXPECT_NE(rig.streamer.failure().find("not back after 5 s"), std::string::npos)
      << rig.streamer.failure();
}

TEST(LinksEndToEnd, LostOksAreRecoveredByPokes) {
  sim::BoardConfig config;
  config.advanced_ok = false;  // plain ok counting: a lost ok is only found by a poke
  config.faults = *sim::parse_fault_spec("lose-ok=0.01").spec;
  const std::vector<std::string> commands = long_moves(300);
  SimulatedRig rig(config, commands);
  ASSERT_TRUE(rig.run(100000.0)) << rig.streamer.describe();
  ASSERT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  EXPECT_GT(rig.board.statistics().lost_oks, 0u);
  expect_log_holds_every_line_once_in_order(rig.board, commands);
}

TEST(LinksEndToEnd, EmergencyStopReachesTheBoardAheadOfTheQueue) {
  SimulatedRig rig({}, long_moves(200));
  bool stopped_at_two_seconds = false;
  rig.clock.call_at(2.0, [&] {
    stopped_at_two_seconds = true;
    rig.session.emergency_stop();
  });
  ASSERT_TRUE(rig.run(100.0));
  EXPECT_TRUE(stopped_at_two_seconds);
  EXPECT_TRUE(rig.board.statistics().killed);
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::stopped);
  // One line batch at most ahead of it, then 5 bytes at 115200 baud.
  const sim::LogEntry& kill = rig.board.log().back();
  EXPECT_EQ(kill.command, "M112");
  EXPECT_LT(kill.time - 2.0, 0.02);
  std::cout << "M112 latency on the wire: " << (kill.time - 2.0) * 1000.0 << " ms\n";
}

}  // namespace
}  // namespace trunnion::test
