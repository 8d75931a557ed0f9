// The grblHAL dialect on the wire: GrblSession streaming a planned job (grblhal profile, G93
// inverse time) to the simulated grblHAL board behind the BoardRunner, in process on the
// simulated link and simulated time; and to `trunnion-simboard --dialect grblhal` over a
// real pty, with a feed hold and resume.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <boost/asio/io_context.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "child_process.hpp"
#include "drivers/grbl_session.hpp"
#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "hal/clock.hpp"
#include "hal/serial_port.hpp"
#include "hal/sim_link.hpp"
#include "host/plan_command.hpp"
#include "machine_profiles/profile.hpp"
#include "planned_commands.hpp"
#include "shipped_profile.hpp"
#include "sim/board_runner.hpp"
#include "sim/grbl_board.hpp"
#include "sim/profile_boards.hpp"
#include "sim_report.hpp"
#include "simboard_pty.hpp"

namespace trunnion::test {
namespace {

const std::string kSource = TRUNNION_SOURCE_DIR;

// bc-table-reference with the board speaking grblHAL: no grblhal profile is shipped.
profile::MachineProfile grblhal_profile() {
  profile::MachineProfile profile = trunnion::testing::shipped_profile("bc-table-reference");
  profile.board.dialect = profile::Dialect::grblhal;
  return profile;
}

// The native demo job planned for the grblhal profile, once per run.
const std::vector<std::string>& planned_commands() {
  static const std::vector<std::string> commands =
      trunnion::testing::planned_commands(grblhal_profile(), kSource + "/examples/native_demo");
  return commands;
}

// What grbl refuses with error:20: M codes other than program flow, spindle and coolant
// (the planner's M83, M104, M109: grbl knows no extruder mode nor heater).
bool grbl_refuses(const std::string& command) {
  if (command.empty() || command[0] != 'M') return false;
  const int code = std::stoi(command.substr(1));
  return !((code >= 0 && code <= 5) || (code >= 7 && code <= 9) || code == 30);
}

using trunnion::testing::final_joints;

// The planner writes grblhal G-code grbl runs whole: no M83, no heater lines (comments in the
// file, which the host does not send), no M84 (docs/links.md, "Planned G-code for grblHAL").
void expect_nothing_refused(const drivers::GrblStreamer& streamer,
                            const std::vector<std::string>& commands) {
  for (const std::string& command : commands) EXPECT_FALSE(grbl_refuses(command)) << command;
  EXPECT_TRUE(streamer.line_errors().empty())
      << streamer.line_errors().size() << " refused, first " << streamer.line_errors().front();
}

std::vector<std::string> accepted(const std::vector<std::string>& commands) {
  std::vector<std::string> out;
  for (const std::string& c : commands) {
    if (!grbl_refuses(c)) out.push_back(c);
  }
  return out;
}

TEST(LinksGrblWire, HandshakeAsksAgainAfterABootBannerAndRefusesAnAlarm) {
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  drivers::GrblStreamer streamer({"G90", "G1 X1 F100"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?");
  EXPECT_EQ(streamer.next_bytes(0.1), "") << "nothing before the answer";
  streamer.on_reply("GrblHAL 1.1f ['$' or '$HELP' for help]", 0.2);
  EXPECT_EQ(streamer.state(), drivers::GrblState::streaming) << streamer.failure();
  EXPECT_EQ(streamer.next_bytes(0.2), "?") << "the banner means the query may be lost";
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 0.3);
  EXPECT_EQ(streamer.next_bytes(0.3), "G90\nG1 X1 F100\n");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 0.3);
  streamer.on_reply("ok", 0.4);
  streamer.on_reply("ok", 0.4);
  EXPECT_EQ(streamer.state(), drivers::GrblState::done);

  drivers::GrblStreamer locked({"G90"}, config);
  EXPECT_EQ(locked.next_bytes(0.0), "?");
  locked.on_reply("<Alarm|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 0.1);
  EXPECT_EQ(locked.state(), drivers::GrblState::failed);
  EXPECT_NE(locked.failure().find("$X"), std::string::npos) << locked.failure();
  EXPECT_EQ(locked.next_bytes(0.1), "");
}

// Streams `commands` through GrblSession, the simulated link at 115200 baud and BoardRunner
// to GrblBoard on simulated time: every line runs once, in order, none refused.
void expect_runs_whole_on_grbl_board(const std::vector<std::string>& commands) {
  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedLink link(io, clock, 115200);
  sim::GrblBoard board(sim::grbl_board_config(grblhal_profile()));
  sim::BoardRunner runner(board, link.b(), clock);
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  drivers::GrblStreamer streamer(commands, config);
  drivers::GrblSession session(link.a(), clock, streamer);
  std::size_t most_in_flight = 0;
  session.trace([&](char, hal::Seconds, std::string_view) {
    most_in_flight = std::max(most_in_flight, streamer.bytes_in_flight());
  });
  bool finished = false;
  runner.start();
  session.start([&] { finished = true; });
  ASSERT_TRUE(hal::run_simulation(
      io, clock, [&] { return finished; }, 20000.0))
      << "no end by " << clock.now() << " s; " << streamer.acknowledged_lines() << " of "
      << commands.size() << " acknowledged";
  ASSERT_EQ(streamer.state(), drivers::GrblState::done) << streamer.failure();
  // The board finishes the moves in its planner.
  hal::run_simulation(
      io, clock, [&] { return !board.next_event(); }, clock.now() + 1000.0);

  expect_nothing_refused(streamer, commands);
  EXPECT_EQ(board.statistics().rx_overflow_bytes, 0u);
  EXPECT_LE(most_in_flight, 127u);
  EXPECT_GT(most_in_flight, 64u) << "character counting never filled the buffer";
  EXPECT_GT(board.statistics().status_reports, 10u) << "no status polling";
  const std::vector<std::string> expected = accepted(commands);
  ASSERT_EQ(board.log().size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    ASSERT_EQ(board.log()[i].command, expected[i]) << "entry " << i;
  }
  const std::array<double, 5> joints = final_joints(commands);
  for (std::size_t k = 0; k < 5; ++k) {
    EXPECT_NEAR(board.position()[k], joints[k], 1e-6) << "joint " << k;
  }
  // The model extruder is grblHAL's absolute U axis: the board ends where the last U says.
  double last_e = 0.0;
  for (const std::string& command : commands) {
    const std::size_t e = command.find(" U");
    if (command.rfind("G1 ", 0) == 0 && e != std::string::npos) {
      last_e = std::stod(command.substr(e + 2));
    }
  }
  EXPECT_GT(last_e, 1.0);
  EXPECT_NEAR(board.position()[5], last_e, 1e-6);
  EXPECT_EQ(board.state(), "Idle");
  std::cout << "grbl wire: " << commands.size() << " lines, " << expected.size() << " executed, in "
            << clock.now() << " s simulated; " << board.statistics().underruns << " underruns, "
            << board.statistics().status_reports << " status reports, at most " << most_in_flight
            << " bytes in flight\n";
}

TEST(LinksGrblWire, PlannedJobStreamsToTheGrblBoardEveryLineOnceInOrder) {
  const std::vector<std::string>& commands = planned_commands();
  ASSERT_GT(commands.size(), 100u);
  ASSERT_NE(std::find(commands.begin(), commands.end(), "G93"), commands.end())
      << "the grblhal plan should be in inverse time";

  expect_runs_whole_on_grbl_board(commands);
}

// The whole model_1 plan for a grblhal board runs on the simulated grblHAL board with no
// error: the writer leaves out what grbl refuses.
TEST(LinksGrblWire, Model1PlanRunsWholeOnTheGrblBoard) {
  const std::vector<std::string> commands = trunnion::testing::planned_commands(
      grblhal_profile(), kSource + "/examples/model_1/waypoint");
  ASSERT_GT(commands.size(), 30000u);
  expect_runs_whole_on_grbl_board(commands);
}

TEST(LinksGrblWire, EmergencyStopIsCtrlXAheadOfEverything) {
  std::vector<std::string> commands = {"G90", "G94"};
  for (int i = 0; i < 200; ++i) {
    commands.push_back(fmt::format("G1 X{} Y{} F3000", i % 2 ? 20 : 0, i % 3 ? 10 : 0));
  }
  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedLink link(io, clock, 115200);
  sim::GrblBoard board;
  sim::BoardRunner runner(board, link.b(), clock);
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  drivers::GrblStreamer streamer(commands, config);
  drivers::GrblSession session(link.a(), clock, streamer);
  std::vector<std::string> writes_after;
  bool stopped = false;
  session.trace([&](char direction, hal::Seconds, std::string_view text) {
    if (direction == '>' && stopped) writes_after.emplace_back(text);
  });
  bool finished = false;
  runner.start();
  session.start([&] { finished = true; });
  clock.call_at(2.0, [&] {
    stopped = true;
    session.emergency_stop("test");
  });
  ASSERT_TRUE(hal::run_simulation(
      io, clock, [&] { return finished; }, 60.0));
  hal::run_simulation(
      io, clock, [] { return false; }, clock.now() + 1.0);
  EXPECT_EQ(streamer.state(), drivers::GrblState::failed);
  EXPECT_NE(streamer.failure().find("emergency stop (Ctrl-X) sent: test"), std::string::npos)
      << streamer.failure();
  ASSERT_EQ(writes_after.size(), 1u);
  EXPECT_EQ(writes_after[0], "\x18");
  EXPECT_EQ(board.statistics().resets, 1u);
  EXPECT_EQ(board.planner_used(), 0u);
  EXPECT_LT(board.log().size(), commands.size());
}

// Over a real pty to `trunnion-simboard --dialect grblhal`: short fast moves, a feed hold
// (the board stops, status polls keep the stream alive) and a resume; the board's log holds
// every line once, in order.
TEST(LinksGrblWire, StreamsToTrunnionSimboardGrblhalWithFeedHold) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("trunnion_grbl_pty_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::filesystem::path link = dir / "board";
  const std::filesystem::path log = dir / "board.log";
  ChildProcess board(
      {TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", "grblhal", "--log", log.string()});
  ASSERT_TRUE(wait_for_link(link, board)) << "trunnion-simboard made no pty";

  std::vector<std::string> commands = {"G90", "G94"};
  for (int i = 0; i < 40; ++i) {
    // About 50 ms each: 0.3 mm and 1° from rest to rest at 1500 units/s².
    commands.push_back(fmt::format("G1 X{} C{} F30000", i % 2 ? "0.3" : "0", i));
  }
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<hal::SerialPort> port = hal::SerialPort::open(io, link.string(), 115200);
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  config.reply_timeout_s = 1.0;  // shorter than the hold: the polls must keep it alive
  drivers::GrblStreamer streamer(commands, config);
  drivers::GrblSession session(*port, clock, streamer);
  std::vector<std::string> held_reports;
  bool holding = false;
  session.trace([&](char direction, hal::Seconds, std::string_view text) {
    if (direction == '<' && holding && text.starts_with('<')) held_reports.emplace_back(text);
  });
  bool finished = false;
  std::size_t acknowledged_at_hold = 0, acknowledged_at_resume = 0;
  session.start([&] {
    finished = true;
    io.stop();
  });
  clock.call_at(0.3, [&] {
    session.pause();
    acknowledged_at_hold = streamer.acknowledged_lines();
  });
  clock.call_at(0.6, [&] { holding = true; });  // the `!` has surely taken effect
  clock.call_at(1.8, [&] {
    holding = false;
    acknowledged_at_resume = streamer.acknowledged_lines();
    session.unpause();
  });
  clock.call_at(10.0, [&] { io.stop(); });  // the bound: a hung stream fails, never hangs
  io.run();
  port->close();
  board.stop();

  ASSERT_TRUE(finished) << "no end after " << clock.now() << " s";
  ASSERT_EQ(streamer.state(), drivers::GrblState::done) << streamer.failure();
  EXPECT_TRUE(streamer.line_errors().empty());
  EXPECT_GT(acknowledged_at_hold, 0u);
  EXPECT_LT(acknowledged_at_resume, commands.size()) << "the hold came too late to matter";
  ASSERT_GE(held_reports.size(), 3u) << "no status polls during the hold";
  for (const std::string& report : held_reports) {
    EXPECT_EQ(report.rfind("<Hold:0|", 0), 0u) << report;
    // MPos and Bf the same all through the hold: the axes stood still.
    EXPECT_EQ(report.substr(0, report.find("|FS")),
              held_reports.front().substr(0, held_reports.front().find("|FS")));
  }
  expect_log_holds(read_simboard_log(log), commands);
  std::filesystem::remove_all(dir);
}

// `trunnion sim` runs the board of the profile's dialect with its streamer: the native demo on
// a Marlin, a RepRapFirmware and a grblHAL profile, each taken whole, near the planned time.
TEST(LinksSimDialect, TrunnionSimRunsTheBoardOfTheProfilesDialect) {
  using trunnion::testing::shipped_profile;
  const std::vector<std::pair<std::string, profile::MachineProfile>> cases = {
      {"marlin", shipped_profile("bc-table-reference")},
      {"reprapfirmware", shipped_profile("head-table")},
      {"grblhal", grblhal_profile()}};
  for (const auto& [dialect, profile] : cases) {
    const trunnion::testing::SimOutcome sim =
        trunnion::testing::simulate_model_1(profile, "examples/native_demo");
    ASSERT_FALSE(sim.report.is_null()) << dialect;
    EXPECT_NE(sim.out.find("on the " + dialect + " board"), std::string::npos) << sim.out;
    EXPECT_EQ(sim.report["simulation"]["underruns"], 0) << dialect;
    EXPECT_GT(sim.moving_s, 0.95 * sim.planned_s) << dialect;
    EXPECT_LT(sim.moving_s, 1.6 * sim.planned_s) << dialect;
    std::cout << "sim native_demo on " << dialect << ": " << sim.moving_s << " s moving, plan "
              << sim.planned_s << " s\n";
  }
}

}  // namespace
}  // namespace trunnion::test
