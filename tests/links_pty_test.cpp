// trunnion-simboard as a separate process on a real pty, streamed to through the serial
// backend and Boost.Asio in wall time. Bounded: the stream must end within a few seconds and
// the board process is always killed and reaped.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <boost/asio/io_context.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "child_process.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/pty.hpp"
#include "hal/serial_port.hpp"
#include "simboard_pty.hpp"

namespace trunnion::test {
namespace {

std::vector<std::string> short_fast_moves() {
  std::vector<std::string> commands = {"G28", "G90", "M83", "G92 E0"};
  // Short fast moves (about 30 ms each): the board's real-time execution stays well
  // inside the tests' bounds. Each lays a bead of 10 mm³/s (`trunnion stream` checks it
  // against the profile's max_volumetric_flow).
  for (int i = 0; i < 120; ++i) {
    commands.push_back(std::string("G1 X") + (i % 2 ? "0.3" : "0") + " C" + std::to_string(i * 3) +
                       " E0.0025 F30000");
  }
  return commands;
}

// Streams short_fast_moves() to a trunnion-simboard process with `faults`, then checks the
// board's log: every line exactly once, in order.
void stream_to_simboard(const std::string& name, const std::string& faults, bool reconnect,
                        const std::string& dialect = "marlin") {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("trunnion_" + name + "_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::filesystem::path link = dir / "board";
  const std::filesystem::path log = dir / "board.log";
  ChildProcess board({TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", dialect, "--log",
                      log.string(), "--faults", faults, "--seed", "3"});
  ASSERT_TRUE(wait_for_link(link, board)) << "trunnion-simboard made no pty";
  const std::vector<std::string> commands = short_fast_moves();
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  SimboardPort port(io, link);
  drivers::StreamerConfig config;
  if (dialect == "reprapfirmware") {
    config = drivers::reprapfirmware_streamer();
    config.reply_timeout_s = 0.3;  // each line the board drops costs one timeout
  } else {
    config.reply_timeout_s = 1.0;
  }
  drivers::LineStreamer streamer(commands, config);
  drivers::StreamSession session(port.current(), clock, streamer);
  if (reconnect) session.reconnect_with(port.reopener(), 0.1, 5.0);
  bool finished = false;
  session.start([&] {
    finished = true;
    io.stop();
  });
  clock.call_at(8.0, [&] { io.stop(); });  // the bound: a hung stream fails, never hangs
  io.run();
  const double seconds = clock.now();
  port.close();
  board.stop();

  ASSERT_TRUE(finished) << "no end after " << seconds << " s: " << streamer.describe();
  ASSERT_EQ(streamer.state(), drivers::StreamState::done) << streamer.failure();
  EXPECT_EQ(streamer.statistics().reconnects, reconnect ? 1u : 0u);
  std::size_t next = 1;
  for (const SimboardLogEntry& entry : read_simboard_log(log)) {
    if (entry.number == "-" || entry.number == "N0") continue;
    ASSERT_EQ(entry.number, "N" + std::to_string(next));
    ASSERT_EQ(entry.command, commands[next - 1]);
    ++next;
  }
  EXPECT_EQ(next - 1, commands.size());
  std::cout << name << ": " << commands.size() << " lines in " << seconds << " s, "
            << streamer.statistics().lines_resent << " resent, " << streamer.statistics().reconnects
            << " reconnects\n";
  std::filesystem::remove_all(dir);
}

// A pty carries bytes at any rate: 250000 baud (ac-table-trt's), which termios has no
// constant for, opens and passes bytes both ways.
TEST(LinksPty, AnyBaudOpensOnAPseudoTerminal) {
  boost::asio::io_context io;
  std::unique_ptr<hal::PtyMaster> board = hal::PtyMaster::open(io, true);
  std::unique_ptr<hal::SerialPort> port;
  ASSERT_NO_THROW(port = hal::SerialPort::open(io, board->slave_path(), 250000));
  const std::string hello = "?";
  std::array<std::uint8_t, 16> buffer{};
  std::size_t received = 0;
  port->async_write(std::span(reinterpret_cast<const std::uint8_t*>(hello.data()), hello.size()),
                    [](const boost::system::error_code&, std::size_t) {});
  board->async_read_some(buffer, [&](const boost::system::error_code& ec, std::size_t n) {
    if (!ec) received = n;
  });
  io.run_for(std::chrono::seconds(5));  // the bound: a byte that never comes fails below
  ASSERT_EQ(received, 1u);
  EXPECT_EQ(buffer[0], '?');
}

TEST(LinksPty, StreamsToTrunnionSimboardOnAPseudoTerminal) {
  stream_to_simboard("pty", "corrupt=0.002,drop=0.01,resend=0.01", false);
}

// The RepRapFirmware board drops a corrupted line without a word: the streamer's one line in
// flight times out, pokes, and is sent again.
TEST(LinksPty, StreamsToTrunnionSimboardReprapfirmware) {
  stream_to_simboard("pty_rrf", "corrupt=0.001,drop=0.01", false, "reprapfirmware");
}

TEST(LinksPty, HoldsWhenThePtyGoesAwayAndContinuesOnTheNewOne) {
  stream_to_simboard("pty_disconnect", "disconnect-after=40", true);
}

// `trunnion stream` as a user runs it, against trunnion-simboard: exit 0 when every line
// was acknowledged, 1 with the reason when the board stops answering.
TEST(LinksCli, TrunnionStreamExitStatusSaysWhetherEveryLineWasAcknowledged) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("trunnion_cli_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::string profile =
      std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml";
  const std::filesystem::path gcode = dir / "job.gcode";
  {
    std::ofstream out(gcode);
    // No G28: homing from the profile's endstops takes seconds, longer than the short
    // reply timeout that keeps the stalled case quick.
    out << "; a short job\n";
    for (const std::string& command : short_fast_moves()) {
      if (command != "G28") out << command << '\n';
    }
  }
  for (const bool stall : {false, true}) {
    const std::filesystem::path link = dir / (stall ? "stalling" : "board");
    ChildProcess board({TRUNNION_SIMBOARD, "--pty", link.string(), "--profile", profile, "--faults",
                        stall ? "stall-after=20" : "corrupt=0.002,drop=0.01"});
    ASSERT_TRUE(wait_for_link(link, board));
    ChildProcess stream({TRUNNION_CLI, "stream", "--profile", profile, "--port", link.string(),
                         "--reply-timeout", "0.5", "--homed", gcode.string()});
    EXPECT_EQ(stream.wait_for_exit(std::chrono::seconds(8)), stall ? 1 : 0)
        << (stall ? "stalled board" : "healthy board");
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace trunnion::test
