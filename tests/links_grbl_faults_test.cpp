// The grblHAL board's faults and what the host does about each: a disconnect and return (in
// process and over a real pty to trunnion-simboard), lost oks, a stall, a reset mid-job,
// dropped lines and corrupted bytes on a link without checksums (docs/links.md, "grbl
// faults").
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "child_process.hpp"
#include "drivers/grbl_session.hpp"
#include "drivers/grbl_streamer.hpp"
#include "hal/clock.hpp"
#include "hal/serial_port.hpp"
#include "hal/sim_link.hpp"
#include "host/simulated_rig.hpp"
#include "sim/fault_spec.hpp"
#include "simboard_pty.hpp"

namespace trunnion::test {
using host::SimulatedGrblRig;
namespace {

// 5-axis moves to places no two of which are the same, each about 0.1 s on the board.
std::vector<std::string> distinct_moves(int count) {
  std::vector<std::string> commands = {"G90", "G94"};
  for (int i = 1; i <= count; ++i) {
    commands.push_back(fmt::format("G1 X{:.3f} Y{:.3f} Z{:.3f} B{:.3f} C{:.3f} F6000",
                                   (i % 7) * 1.5 + i * 0.01, (i % 5) * 1.1, i * 0.02, (i % 3) * 0.5,
                                   i * 0.7));
  }
  return commands;
}

sim::GrblBoardConfig with_faults(const std::string& spec, std::uint64_t seed = 7) {
  sim::GrblBoardConfig config;
  const sim::FaultSpecResult parsed = sim::parse_fault_spec(spec);
  EXPECT_TRUE(parsed.spec) << parsed.error;
  config.faults = *parsed.spec;
  config.seed = seed;
  return config;
}

drivers::GrblStreamerConfig host_config() {
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  config.number_lines = true;
  config.reply_timeout_s = 1.0;
  return config;
}

void expect_every_line_once_in_order(const std::vector<sim::LogEntry>& log,
                                     const std::vector<std::string>& commands) {
  ASSERT_EQ(log.size(), commands.size());
  for (std::size_t i = 0; i < commands.size(); ++i) {
    ASSERT_EQ(log[i].command, commands[i]) << "entry " << i;
  }
}

TEST(LinksGrblFaults, ADisconnectHoldsThenContinuesWithNothingLostOrDoubled) {
  const std::vector<std::string> commands = distinct_moves(200);
  SimulatedGrblRig rig(with_faults("disconnect-after=60"), commands, host_config());
  rig.reconnect_after_disconnect(1.0);
  ASSERT_TRUE(rig.run(1000.0));
  ASSERT_EQ(rig.streamer.state(), drivers::GrblState::done) << rig.streamer.failure();
  rig.finish_moves(100.0);
  EXPECT_EQ(rig.streamer.reconnects(), 1u);
  // The lines grbl ran while nobody listened were found out from MPos, not sent again.
  EXPECT_GT(rig.streamer.answers_lost(), 0u);
  expect_every_line_once_in_order(rig.board.log(), commands);
  std::cout << "grbl disconnect: " << rig.streamer.answers_lost() << " answers lost, "
            << rig.streamer.lines_resent() << " lines sent again, " << rig.clock.now()
            << " s simulated\n";
}

TEST(LinksGrblFaults, LostOksAreFoundOutFromAnIdleStatusReport) {
  const std::vector<std::string> commands = distinct_moves(300);
  SimulatedGrblRig rig(with_faults("lose-ok=0.02"), commands, host_config());
  ASSERT_TRUE(rig.run(1000.0));
  ASSERT_EQ(rig.streamer.state(), drivers::GrblState::done) << rig.streamer.failure();
  rig.finish_moves(100.0);
  EXPECT_GT(rig.board.statistics().lost_oks, 0u);
  EXPECT_EQ(rig.streamer.answers_lost(), rig.board.statistics().lost_oks);
  EXPECT_EQ(rig.board.statistics().rx_overflow_bytes, 0u) << "a lost ok never overfills";
  expect_every_line_once_in_order(rig.board.log(), commands);
}

TEST(LinksGrblFaults, AStalledBoardFailsTheStreamAfterTheReplyTimeout) {
  SimulatedGrblRig rig(with_faults("stall-after=30"), distinct_moves(200), host_config());
  ASSERT_TRUE(rig.run(100.0));
  EXPECT_EQ(rig.streamer.state(), drivers::GrblState::failed);
  EXPECT_NE(rig.streamer.failure().find("no reply from grbl for 1.0 s"), std::string::npos)
      << rig.streamer.failure();
  EXPECT_TRUE(rig.board.statistics().stalled);
  EXPECT_EQ(rig.board.log().size(), 30u);
}

TEST(LinksGrblFaults, AResetMidJobStopsTheStreamAndNothingMoreIsSent) {
  SimulatedGrblRig rig(with_faults("reset-after=40"), distinct_moves(200), host_config());
  std::vector<std::string> writes_after;
  rig.session.trace([&](char direction, hal::Seconds, std::string_view text) {
    if (direction == '>' && rig.streamer.state() != drivers::GrblState::streaming) {
      writes_after.emplace_back(text);
    }
  });
  ASSERT_TRUE(rig.run(100.0));
  const double failed_at = rig.clock.now();
  hal::run_simulation(
      rig.io, rig.clock, [] { return false; }, failed_at + 2.0);
  EXPECT_EQ(rig.streamer.state(), drivers::GrblState::failed);
  // Mid-motion: ALARM:3 first (grbl's reset in motion), then the banner; the host stops at
  // the alarm and says why.
  EXPECT_NE(rig.streamer.failure().find("ALARM:3"), std::string::npos) << rig.streamer.failure();
  EXPECT_EQ(rig.board.statistics().fault_resets, 1u);
  EXPECT_EQ(rig.board.state(), "Alarm");
  EXPECT_TRUE(writes_after.empty()) << writes_after.front();
  EXPECT_EQ(rig.board.log().size(), 40u) << "lines after the reset were sent";
}

// No checksum on grbl: a dropped line is not answered, which the host cannot tell from a
// lost ok; it counts it as one, and only a position that differs at an Idle report gives it
// away.
TEST(LinksGrblFaults, ADroppedLineLooksLikeALostOk) {
  const std::vector<std::string> commands = distinct_moves(200);
  SimulatedGrblRig rig(with_faults("drop=0.02", 11), commands, host_config());
  ASSERT_TRUE(rig.run(1000.0));
  rig.finish_moves(100.0);
  const std::uint64_t dropped = rig.board.statistics().dropped_lines;
  ASSERT_GT(dropped, 0u);
  if (rig.streamer.state() == drivers::GrblState::done) {
    EXPECT_EQ(rig.streamer.answers_lost(), dropped);
    EXPECT_EQ(rig.board.log().size(), commands.size() - dropped);
  } else {
    EXPECT_NE(rig.streamer.failure().find("lost or changed on the way"), std::string::npos)
        << rig.streamer.failure();
  }
  std::cout << "grbl drop: " << dropped << " dropped, stream "
            << (rig.streamer.state() == drivers::GrblState::done ? "done" : rig.streamer.failure())
            << "\n";
}

// A corrupted byte the parser refuses comes back as error:N against its line; one that
// makes another valid command runs unnoticed.
TEST(LinksGrblFaults, CorruptedBytesShowOnlyWhenGrblRefusesTheLine) {
  const std::vector<std::string> commands = distinct_moves(200);
  SimulatedGrblRig rig(with_faults("corrupt=0.002", 5), commands, host_config());
  ASSERT_TRUE(rig.run(1000.0));
  rig.finish_moves(100.0);
  ASSERT_GT(rig.board.statistics().corrupted_bytes, 0u);
  const bool noticed =
      rig.streamer.state() != drivers::GrblState::done || !rig.streamer.line_errors().empty();
  EXPECT_TRUE(noticed) << "seed 5 corrupts a line grbl refuses";
  std::size_t changed = 0;
  for (std::size_t i = 0; i < rig.board.log().size() && i < commands.size(); ++i) {
    changed += rig.board.log()[i].command != commands[i];
  }
  std::cout << "grbl corrupt: " << rig.board.statistics().corrupted_bytes << " bytes, "
            << rig.streamer.line_errors().size() << " refused, " << changed
            << " log entries differ, stream "
            << (rig.streamer.state() == drivers::GrblState::done ? "done" : rig.streamer.failure())
            << "\n";
}

// Over a real pty: trunnion-simboard --dialect grblhal with disconnect-after; the pty goes
// away, a new one appears a second later, the host reopens it, works out what grbl ran, and
// the board's log holds every line once, in order.
TEST(LinksGrblFaults, PtyDisconnectAndReturnToTrunnionSimboardGrblhal) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("trunnion_grbl_reconnect_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::filesystem::path link = dir / "board";
  const std::filesystem::path log = dir / "board.log";
  ChildProcess board({TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", "grblhal", "--log",
                      log.string(), "--faults", "disconnect-after=25"});
  ASSERT_TRUE(wait_for_link(link, board)) << "trunnion-simboard made no pty";
  std::vector<std::string> commands = {"G90", "G94"};
  for (int i = 1; i <= 60; ++i) {
    // About 40 ms each: short moves to distinct places.
    commands.push_back(fmt::format("G1 X{:.2f} C{} F30000", (i % 2) * 0.3 + i * 0.01, i));
  }
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  SimboardPort port(io, link);
  drivers::GrblStreamer streamer(commands, host_config());
  drivers::GrblSession session(port.current(), clock, streamer);
  session.reconnect_with(port.reopener(), 0.1, 5.0);
  bool finished = false;
  session.start([&] {
    finished = true;
    io.stop();
  });
  clock.call_at(15.0, [&] { io.stop(); });  // the bound: a hung stream fails, never hangs
  io.run();
  port.close();
  board.stop();
  ASSERT_TRUE(finished) << "no end after " << clock.now() << " s";
  ASSERT_EQ(streamer.state(), drivers::GrblState::done) << streamer.failure();
  EXPECT_EQ(streamer.reconnects(), 1u);
  expect_log_holds(read_simboard_log(log), commands);
  std::cout << "grbl pty reconnect: " << streamer.answers_lost() << " answers lost, "
            << streamer.lines_resent() << " sent again, " << clock.now() << " s\n";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace trunnion::test
