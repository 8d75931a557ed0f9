// The daemon driving a grblHAL board (`board.dialect: grblhal`): the in-process simulated
// GrblBoard, faster than real time, watched through what it received and its log. Homing is
// `$H`, the position the board's status report, the e-stop Ctrl-X (then an alarm the board
// keeps until homed), no heater command ever reaches it, and a job runs every line once.
#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include "host/client.hpp"
#include "host/daemon.hpp"
#include "job_test_support.hpp"
#include "planned_commands.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"
#include "sim/grbl_board.hpp"
#include "sim/profile_boards.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;

// bc-table-reference with the board speaking grblHAL (no heaters on it).
profile::MachineProfile grblhal_profile() {
  profile::MachineProfile profile = trunnion::testing::shipped_profile("bc-table-reference");
  profile.board.dialect = profile::Dialect::grblhal;
  profile.board.heaters = profile::Board::Heaters::none;
  profile.gpio.estop = profile::GpioLine{"gpiochip0", 17, true};
  return profile;
}

// What the simulated board saw, shared with the test thread: every byte received, every
// command it ran (its log) and its state after each.
struct BoardRecord {
  std::mutex mutex;
  std::string received;
  std::vector<std::string> commands;
  std::string state;
  sim::JointPosition position{};
};

class RecordedGrblBoard final : public sim::SimulatedBoard {
 public:
  RecordedGrblBoard(const sim::GrblBoardConfig& config, std::shared_ptr<BoardRecord> record)
      : board_(config), record_(std::move(record)) {
    board_.on_log([this](const sim::LogEntry& entry) {
      std::lock_guard lock(record_->mutex);
      record_->commands.push_back(entry.command);
    });
  }
  void receive(std::string_view bytes, sim::Seconds now) override {
    {
      std::lock_guard lock(record_->mutex);
      record_->received += bytes;
    }
    board_.receive(bytes, now);
    note();
  }
  void advance(sim::Seconds now) override {
    board_.advance(now);
    note();
  }
  std::string take_output() override { return board_.take_output(); }
  std::optional<sim::Seconds> next_event() const override { return board_.next_event(); }
  void on_log(std::function<void(const sim::LogEntry&)>) override {}

 private:
  void note() {
    std::lock_guard lock(record_->mutex);
    record_->state = board_.state();
    record_->position = board_.position();
  }
  sim::GrblBoard board_;
  std::shared_ptr<BoardRecord> record_;
};

class ServeGrbl : public ::testing::Test {
 protected:
  void SetUp() override {
    testing::write_waypoint_layers(scratch.path() / "jobs" / "small", 40);
    DaemonOptions options = testing::simulated_daemon_options(scratch.path());
    options.chunk_lines = 8;
    options.job_scan_s = 0;
    options.simulated_board = [record = record](const profile::MachineProfile& p) {
      return std::make_unique<RecordedGrblBoard>(sim::grbl_board_config(p), record);
    };
    daemon = std::make_unique<Daemon>(io, profile, options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io.run(); });
    ASSERT_TRUE(client.connect(options.socket_path, error)) << error;
    ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "idle"; })) << log.str();
  }
  void TearDown() override {
    boost::asio::post(io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
    daemon.reset();
  }

  json call(const std::string& method, json params = json::object()) {
    std::optional<json> answer = client.call(method, params, error);
    EXPECT_TRUE(answer) << error;
    return answer.value_or(json::object());
  }
  json status() { return call("status.query")["result"]; }
  bool wait_until(const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(status())) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
  }
  std::vector<std::string> board_commands() {
    std::lock_guard lock(record->mutex);
    return record->commands;
  }
  std::string board_received() {
    std::lock_guard lock(record->mutex);
    return record->received;
  }
  std::string board_state() {
    std::lock_guard lock(record->mutex);
    return record->state;
  }
  static std::string message(const json& answer) {
    return answer.contains("error") ? answer["error"]["message"].get<std::string>() : "";
  }
  // The commands the board ran from the first of the job's on.
  std::vector<std::string> job_part_of_log(const std::vector<std::string>& planned) {
    const std::vector<std::string> logged = board_commands();
    auto first = std::find(logged.begin(), logged.end(), planned.front());
    return {first, logged.end()};
  }

  testing::ScratchDirectory scratch;
  std::shared_ptr<BoardRecord> record = std::make_shared<BoardRecord>();
  profile::MachineProfile profile = grblhal_profile();
  boost::asio::io_context io;
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  ApiClient client;
  std::string error;
};

TEST_F(ServeGrbl, HomesWithDollarHAndShowsTheBoardsPosition) {
  json s = status();
  EXPECT_EQ(s["heaters"], "none");
  EXPECT_TRUE(s["temperatures"].is_null()) << s.dump();
  EXPECT_EQ(s["board_state"], "Idle");
  EXPECT_FALSE(s["homed"].get<bool>());
  // Nothing moves before homing.
  const json early = call("jog", {{"axis", "X"}, {"distance", 10.0}});
  EXPECT_NE(message(early).find("not homed"), std::string::npos) << early.dump();

  const json homed = call("home");
  ASSERT_TRUE(homed.contains("result")) << homed.dump() << log.str();
  const std::vector<std::string> after_home = board_commands();
  ASSERT_FALSE(after_home.empty());
  EXPECT_EQ(after_home.back(), "$H");
  s = status();
  EXPECT_TRUE(s["homed"].get<bool>()) << s.dump();
  // The board's endstops (X and Y min, Z max): from its status report, not from a G28.
  EXPECT_DOUBLE_EQ(s["position"]["X"].get<double>(), -200.0) << s.dump();
  EXPECT_DOUBLE_EQ(s["position"]["Y"].get<double>(), -200.0);
  EXPECT_DOUBLE_EQ(s["position"]["Z"].get<double>(), 230.0);

  const json beyond = call("jog", {{"axis", "X"}, {"distance", -10.0}});
  EXPECT_NE(message(beyond).find("outside the soft limits"), std::string::npos) << beyond.dump();
  EXPECT_EQ(board_commands().size(), after_home.size());  // nothing reached the board

  const json jog = call("jog", {{"axis", "X"}, {"distance", 10.0}, {"speed", 50.0}});
  ASSERT_TRUE(jog.contains("result")) << jog.dump();
  // M114 is grbl's status report once the move ran: the board's MPos.
  const json where = call("gcode.script", {{"script", "M114"}});
  ASSERT_TRUE(where.contains("result")) << where.dump();
  s = status();
  EXPECT_DOUBLE_EQ(s["position"]["X"].get<double>(), -190.0) << s.dump();
  {
    std::lock_guard lock(record->mutex);
    EXPECT_DOUBLE_EQ(record->position[0], -190.0);
  }
  // No heater command reaches grbl, whichever path it takes.
  EXPECT_NE(
      message(call("temperature.set", {{"heater", "T0"}, {"target", 200.0}})).find("no heaters"),
      std::string::npos);
  EXPECT_NE(message(call("gcode.script", {{"script", "M104 S200"}})).find("no heaters"),
            std::string::npos);
  const std::string received = board_received();
  EXPECT_EQ(received.find("M10"), std::string::npos) << received;
  EXPECT_EQ(received.find("M114"), std::string::npos) << received;
}

// A line grbl refuses comes back with grbl's own text; its error lock, which would refuse
// every later line, is ended (an empty line) before the next command, which runs.
TEST_F(ServeGrbl, ARefusedLineReportsGrblsTextAndTheLockIsLifted) {
  ASSERT_TRUE(call("home").contains("result"));
  const json refused = call("gcode.script", {{"script", "G1 X-195 F600 E1"}});
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  EXPECT_NE(message(refused).find("error:36"), std::string::npos) << refused.dump();
  EXPECT_NE(message(refused).find("grbl refused line 1 ('G1 X-195 F600 E1')"), std::string::npos)
      << refused.dump();
  EXPECT_EQ(status()["state"], "idle");
  // After a refusal the position is the board's again once its status report came.
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  const json jog = call("jog", {{"axis", "X"}, {"distance", 10.0}, {"speed", 50.0}});
  ASSERT_TRUE(jog.contains("result")) << jog.dump() << log.str();
  const std::vector<std::string> logged = board_commands();
  ASSERT_FALSE(logged.empty());
  EXPECT_EQ(logged.back().rfind("G1 X-190 ", 0), 0u) << logged.back();
  EXPECT_EQ(status()["board_errors"], 1);
}

// Ctrl-X while a move runs: grbl raises an alarm and stays locked; after `reset` the daemon
// shows it and nothing moves until the board is homed again.
TEST_F(ServeGrbl, EmergencyStopIsCtrlXAndTheAlarmNeedsHoming) {
  ASSERT_TRUE(call("home").contains("result")) << log.str();
  ASSERT_TRUE(call("jog", {{"axis", "X"}, {"distance", 300.0}, {"speed", 2.0}}).contains("result"));
  ASSERT_EQ(board_state(), "Run");
  const json stopped = call("emergency_stop");
  ASSERT_TRUE(stopped.contains("result")) << stopped.dump();
  EXPECT_EQ(stopped["result"]["sent"], "Ctrl-X");
  ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "e-stopped"; }));
  for (const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
       board_state() != "Alarm" && std::chrono::steady_clock::now() < give_up;) {
    std::this_thread::yield();
  }
  EXPECT_EQ(board_state(), "Alarm");
  const std::string received = board_received();
  ASSERT_FALSE(received.empty());
  EXPECT_EQ(received.back(), '\x18');  // nothing after it
  EXPECT_EQ(received.find("M112"), std::string::npos);

  ASSERT_TRUE(call("reset").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "idle"; })) << log.str();
  json s = status();
  EXPECT_EQ(s["board_state"], "Alarm") << s.dump();
  EXPECT_FALSE(s["homed"].get<bool>());
  const std::string text = format_status(s);
  EXPECT_NE(text.find("grbl: Alarm (locked: `trunnion home` unlocks it)"), std::string::npos)
      << text;
  EXPECT_NE(text.find("heaters: none"), std::string::npos) << text;
  EXPECT_NE(message(call("jog", {{"axis", "X"}, {"distance", 1.0}})).find("not homed"),
            std::string::npos);
  ASSERT_TRUE(call("home").contains("result")) << log.str();
  s = status();
  EXPECT_EQ(s["board_state"], "Idle") << s.dump();
  EXPECT_TRUE(s["homed"].get<bool>());
}

// The GPIO e-stop input mid-job: Ctrl-X is the last byte grbl received, the job stops with
// its journal, and the board holds its alarm.
TEST_F(ServeGrbl, TheGpioEstopMidJobIsCtrlX) {
  ASSERT_TRUE(call("home").contains("result"));
  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["lines_acknowledged"].get<int>() >= 20;
  }));
  ASSERT_TRUE(call("gpio.trip", {{"input", "estop"}}).contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "e-stopped"; }));
  // The byte crosses the simulated wire after the daemon has stopped.
  for (const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
       board_received().find('\x18') == std::string::npos &&
       std::chrono::steady_clock::now() < give_up;) {
    std::this_thread::yield();
  }
  const std::string received = board_received();
  ASSERT_FALSE(received.empty());
  EXPECT_EQ(received.back(), '\x18');  // nothing after it
  EXPECT_EQ(received.find("M112"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  const json s = status();
  EXPECT_FALSE(s["homed"].get<bool>());
  EXPECT_TRUE(s["gpio"]["estop_latched"].get<bool>());
}

// A job to its end: the board ran exactly the planned lines, in order, nothing else.
TEST_F(ServeGrbl, PrintsAJobEveryLineOnce) {
  ASSERT_TRUE(call("home").contains("result"));
  const std::vector<std::string> planned =
      testing::planned_commands(profile, scratch.path() / "jobs" / "small");
  ASSERT_GT(planned.size(), 50u);
  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  json last;
  ASSERT_TRUE(wait_until([&](const json& s) {
    last = s;
    return s["state"] == "done" || s["state"] == "error";
  }));
  ASSERT_EQ(last["state"], "done") << last.dump() << log.str();
  EXPECT_EQ(job_part_of_log(planned), planned);
}

// Pause parks (the extruder axis retracted, Z lifted) after the batch in flight; resume comes
// back and primes; every planned line ran once, in order.
TEST_F(ServeGrbl, PauseParksWithTheExtruderAxisAndResumes) {
  ASSERT_TRUE(call("home").contains("result"));
  const std::vector<std::string> planned =
      testing::planned_commands(profile, scratch.path() / "jobs" / "small");
  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["lines_acknowledged"].get<int>() >= 30;
  }));
  ASSERT_TRUE(call("print.pause").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["parked"].get<bool>();
  })) << log.str();
  ASSERT_TRUE(call("print.resume").contains("result"));
  json last;
  ASSERT_TRUE(wait_until([&](const json& s) {
    last = s;
    return s["state"] == "done" || s["state"] == "error";
  }));
  ASSERT_EQ(last["state"], "done") << last.dump() << log.str();
  const std::vector<std::string> logged = job_part_of_log(planned);
  std::size_t next = 0;
  std::vector<std::string> extra;
  for (const std::string& c : logged) {
    if (next < planned.size() && c == planned[next]) {
      ++next;
    } else {
      extra.push_back(c);
    }
  }
  EXPECT_EQ(next, planned.size());
  // The park and the return, on U (grbl has no E), and nothing of the job twice.
  ASSERT_GE(extra.size(), 4u);
  bool retract = false, prime = false;
  for (const std::string& c : extra) {
    EXPECT_EQ(c.find('E'), std::string::npos) << c;
    EXPECT_EQ(
        std::find(planned.begin(), planned.end(), c) != planned.end() && c.rfind("G9", 0) != 0,
        false)
        << c;
    if (c.rfind("G1 U", 0) == 0 && !retract) {
      retract = true;
    } else if (c.rfind("G1 U", 0) == 0) {
      prime = true;
    }
  }
  EXPECT_TRUE(retract && prime);
}

}  // namespace
}  // namespace trunnion::host
