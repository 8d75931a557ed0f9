// The daemon over its real unix socket, on the in-process simulated board run faster than
// real time: start, subscribe, pause, resume, cancel a print; e-stop during a move; jogs.
#include <fcntl.h>
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>

#include "host/client.hpp"
#include "host/daemon.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;

// The first `lines` waypoints of model_1's first `layers` layers: a job of a few seconds.
void write_small_job(const std::filesystem::path& dir, int layers, int lines) {
  std::filesystem::create_directories(dir);
  for (int layer = 1; layer <= layers; ++layer) {
    std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                     std::to_string(layer) + ".txt");
    std::ofstream out(dir / (std::to_string(layer) + ".txt"));
    std::string line;
    for (int i = 0; i < lines && std::getline(in, line); ++i) out << line << '\n';
  }
}

class ServeSocket : public ::testing::Test {
 protected:
  void SetUp() override {
    write_small_job(scratch.path() / "jobs" / "small", 2, 120);
    start_daemon();
  }
  void start_daemon() {
    DaemonOptions options = testing::simulated_daemon_options(scratch.path());
    options.chunk_lines = 8;
    options.virtual_port = scratch.path() / "ttyTrunnion";
    options.job_scan_s = 0;  // jobs validate when a test asks, not when a scan finds them
    socket = options.socket_path;
    daemon =
        std::make_unique<Daemon>(*io, testing::shipped_profile("bc-table-reference"), options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io->run(); });
    ASSERT_TRUE(client.connect(socket, error)) << error;
    ASSERT_TRUE(wait_for_state("idle")) << log.str();
  }
  void stop_daemon() {
    boost::asio::post(*io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
    daemon.reset();
    // Handlers the old daemon left queued go with their io_context, never run.
    io = std::make_unique<boost::asio::io_context>();
  }
  void TearDown() override { stop_daemon(); }

  json call(ApiClient& c, const std::string& method, json params = json::object()) {
    std::optional<json> answer = c.call(method, params, error);
    EXPECT_TRUE(answer) << error;
    return answer.value_or(json::object());
  }
  json call(const std::string& method, json params = json::object()) {
    return call(client, method, std::move(params));
  }
  json status() { return call("status.query")["result"]; }

  // Polls the status until `pred` holds; false after 60 s (a hung daemon, not a slow one).
  bool wait_until(const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(status())) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }
  bool wait_for_state(const std::string& state) {
    return wait_until([&](const json& s) { return s["state"] == state; });
  }

  testing::ScratchDirectory scratch;
  std::unique_ptr<boost::asio::io_context> io = std::make_unique<boost::asio::io_context>();
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  std::filesystem::path socket;
  ApiClient client;
  std::string error;
};

TEST_F(ServeSocket, InfoListsTheMethodsAndJobListStaysInside) {
  const json info = call("info");
  EXPECT_EQ(info["result"]["profile"], "bc-table-reference");
  EXPECT_TRUE(info["result"]["simulated"].get<bool>());
  const json jobs = call("job.list")["result"]["jobs"];
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_EQ(jobs[0]["name"], "small");
  const json escape = call("print.start", {{"job", "../state"}});
  ASSERT_TRUE(escape.contains("error"));
  EXPECT_NE(escape["error"]["message"].get<std::string>().find("outside the jobs directory"),
            std::string::npos);
  const json bad = call("jog", {{"axis", "X"}});
  EXPECT_EQ(bad["error"]["code"], -32602);
}

// The console on a plain stdin: each G-code line's replies once, then "ok".
TEST_F(ServeSocket, ConsolePrintsAnM105AnswerOnce) {
  std::istringstream in("M105\nM105\nquit\n");
  std::ostringstream out, err;
  ASSERT_EQ(run_console(ApiEndpoint{socket, {}, {}}, in, out, err), 0) << err.str();
  const std::string text = out.str();
  std::size_t answers = 0;
  for (std::size_t at = 0; (at = text.find("T:", at)) != std::string::npos; ++at) ++answers;
  EXPECT_EQ(answers, 2u) << text;
  EXPECT_TRUE(err.str().empty()) << err.str();
}

TEST_F(ServeSocket, SubscribePauseResumeCancelASimulatedPrint) {
  ApiClient watcher;
  ASSERT_TRUE(watcher.connect(socket, error)) << error;
  const json first = call(watcher, "status.subscribe");
  ASSERT_EQ(first["result"]["state"], "idle");

  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["state"] == "printing" && s["job"].is_object() &&
           s["job"]["lines_acknowledged"].get<int>() > 20;
  })) << log.str();
  // Jogs wait for the end of the job.
  const json jog = call("jog", {{"axis", "X"}, {"distance", 1.0}});
  ASSERT_TRUE(jog.contains("error"));
  EXPECT_EQ(jog["error"]["code"], -32000);

  ASSERT_TRUE(call("print.pause").contains("result"));
  EXPECT_EQ(status()["state"], "paused");
  // Parked once the batch in flight and the park moves are acknowledged; then nothing moves.
  ASSERT_TRUE(wait_until([](const json& s) { return s["job"]["parked"].get<bool>(); }));
  const json paused = status();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_EQ(status()["job"]["lines_acknowledged"], paused["job"]["lines_acknowledged"]);
  EXPECT_EQ(status()["position"], paused["position"]);
  const double parked_z = status()["position"]["Z"].get<double>();

  ASSERT_TRUE(call("print.resume").contains("result"));
  ASSERT_TRUE(wait_until([&](const json& s) {
    return s["job"].is_object() && s["job"]["lines_acknowledged"].get<int>() >
                                       paused["job"]["lines_acknowledged"].get<int>() + 8;
  })) << log.str();
  // Back down from the parking height.
  EXPECT_LT(status()["position"]["Z"].get<double>(), parked_z);

  ASSERT_TRUE(call("print.cancel").contains("result"));
  ASSERT_TRUE(
      wait_until([](const json& s) { return s["state"] == "cancelled" && s["job"].is_null(); }));

  // The watcher saw each state once, as changes only.
  std::vector<std::string> states;
  json seen = first["result"];
  while (states.empty() || states.back() != "cancelled") {
    std::optional<json> m = watcher.next_message(error);
    ASSERT_TRUE(m) << error;
    ASSERT_EQ((*m)["method"], "status.update");
    const json& diff = (*m)["params"];
    EXPECT_FALSE(diff.empty());
    for (const auto& [key, value] : diff.items()) EXPECT_NE(seen[key], value) << key;
    seen.merge_patch(diff);
    if (diff.contains("state")) states.push_back(diff["state"]);
  }
  EXPECT_EQ(states, (std::vector<std::string>{"printing", "paused", "printing", "cancelled"}));
}

TEST_F(ServeSocket, PrintsASmallJobToTheEnd) {
  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  ASSERT_TRUE(wait_for_state("done")) << log.str();
  const json s = status();
  EXPECT_TRUE(s["job"].is_null());
  EXPECT_EQ(s["board_errors"], 0);
  EXPECT_NE(log.str().find("printing -> done"), std::string::npos) << log.str();
}

// A job that breaks a soft limit in its last layer: refused before any of it reaches the
// board (its G28 and heating included), with the waypoint's file:line as the reason.
TEST_F(ServeSocket, AJobThatDoesNotPlanSendsNothingToTheBoard) {
  const std::filesystem::path dir = scratch.path() / "jobs" / "far";
  write_small_job(dir, 2, 100000);
  std::ofstream(dir / "2.txt", std::ios::app) << "900 0 10 0 0 1\n";
  ASSERT_FALSE(status()["homed"].get<bool>());
  ASSERT_TRUE(call("print.start", {{"job", "far"}}).contains("result"));
  ASSERT_TRUE(wait_for_state("error")) << log.str();
  const json s = status();
  const std::string reason = s["reason"].get<std::string>();
  std::cout << "reason: " << reason << "\n";
  EXPECT_NE(reason.find("planning failed: "), std::string::npos) << reason;
  EXPECT_NE(reason.find("2.txt:"), std::string::npos) << reason;
  ASSERT_FALSE(reason.empty());
  EXPECT_NE(reason.back(), '\n');
  EXPECT_FALSE(s["homed"].get<bool>()) << "the job's G28 reached the board";
  EXPECT_EQ(s["temperatures"]["T0"]["target"], 0) << "the job's heating reached the board";
}

// job.validate plans the whole job without writing G-code and keeps the result: print.start
// of the job then streams at once, without a validation pass, even after a restart.
TEST_F(ServeSocket, AValidatedJobStartsWithoutValidating) {
  const json validated = call("job.validate", {{"job", "small"}});
  ASSERT_TRUE(validated.contains("result")) << validated.dump();
  const json& record = validated["result"];
  EXPECT_EQ(record["validation"], "valid");
  EXPECT_TRUE(record["valid"].get<bool>());
  EXPECT_EQ(record["layers"], 2);
  const double planned = record["planned_total_s"].get<double>();
  EXPECT_GT(planned, 1.0);
  const json listed = call("job.list")["result"]["jobs"];
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0]["validation"], "valid");
  EXPECT_EQ(listed[0]["content_hash"], record["content_hash"]);
  EXPECT_TRUE(std::filesystem::exists(scratch.path() / "state" / "validated.json"));

  stop_daemon();  // the record is on disk: a restarted daemon uses it
  start_daemon();
  const json started = call("print.start", {{"job", "small"}});
  ASSERT_TRUE(started.contains("result")) << started.dump();
  EXPECT_EQ(started["result"]["validation"], "pre-validated");
  // The first status after print.start already knows the total and never says validating.
  const json first = status()["job"];
  ASSERT_TRUE(first.is_object());
  EXPECT_EQ(first["validation"], "pre-validated");
  EXPECT_NE(first["planning"], "validating");
  EXPECT_DOUBLE_EQ(first["planned_total_s"].get<double>(), planned);
  EXPECT_EQ(first["layers"], 2);
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["lines_acknowledged"].get<int>() > 0;
  })) << log.str();
  EXPECT_NE(log.str().find("validated before"), std::string::npos) << log.str();
}

// The ETA counts the heat-up the job's first M109 waits for (from the temperature the board
// reported, else ambient), and once it is done only the trajectory's time.
TEST_F(ServeSocket, EtaAtTheStartIncludesHeating) {
  ASSERT_TRUE(call("job.validate", {{"job", "small"}})["result"]["valid"].get<bool>());
  ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
  const json first = status()["job"];
  const double planned = first["planned_total_s"].get<double>();
  const double heating = first["heating_s"].get<double>();
  // 205 °C from 25 °C: 15 s x ln(180 / 1) = 77.9 s, what the simulated board takes.
  EXPECT_NEAR(heating, 77.9, 5.0) << first.dump();
  EXPECT_NEAR(first["eta_s"].get<double>(), planned + heating, 1.0) << first.dump();
  EXPECT_LT(first["percent"].get<double>(), 5.0) << first.dump();
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["lines_acknowledged"].get<int>() > 20;
  })) << log.str();
  const json later = status()["job"];
  EXPECT_EQ(later["heating_s"], 0.0) << later.dump();
  EXPECT_NEAR(later["heating_total_s"].get<double>(), heating, 1.0);
  EXPECT_NEAR(later["eta_s"].get<double>(), planned - later["planned_time_s"].get<double>(), 1e-6);
  // Percent by time counts the heat-up as done.
  EXPECT_GT(later["percent"].get<double>(), 100.0 * heating / (planned + heating) - 1e-6);
  ASSERT_TRUE(call("print.cancel").contains("result"));
}

// Without a record print.start validates first (today's behaviour) and keeps the result.
TEST_F(ServeSocket, AJobWithoutARecordValidatesAtStart) {
  const json started = call("print.start", {{"job", "small"}});
  ASSERT_TRUE(started.contains("result")) << started.dump();
  EXPECT_EQ(started["result"]["validation"], "validating");
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["job"].is_object() && s["job"]["validation"] == "validated at start";
  })) << log.str();
  ASSERT_TRUE(call("print.cancel").contains("result"));
  const json listed = call("job.list")["result"]["jobs"];
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0]["validation"], "valid") << listed.dump();
}

// Changing a job's file makes its record another job's: listed as not validated, and
// validating it again finds what the change broke.
TEST_F(ServeSocket, AChangedJobLosesItsRecord) {
  const json before = call("job.validate", {{"job", "small"}});
  ASSERT_TRUE(before["result"]["valid"].get<bool>()) << before.dump();
  std::ofstream(scratch.path() / "jobs" / "small" / "2.txt", std::ios::app) << "900 0 10 0 0 1\n";
  const json listed = call("job.list")["result"]["jobs"];
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_NE(listed[0]["validation"], "valid") << listed.dump();
  const json after = call("job.validate", {{"job", "small"}});
  ASSERT_TRUE(after.contains("result")) << after.dump();
  EXPECT_EQ(after["result"]["validation"], "invalid");
  EXPECT_FALSE(after["result"]["valid"].get<bool>());
  EXPECT_NE(after["result"]["content_hash"], before["result"]["content_hash"]);
  EXPECT_NE(after["result"]["diagnostics"].get<std::string>().find("2.txt:"), std::string::npos)
      << after.dump();
}

// A job whose record says it does not plan is refused at print.start with the record's
// diagnostics: the printer stays idle and the board hears nothing of it.
TEST_F(ServeSocket, AnInvalidJobIsRefusedBeforeTheBoardHearsIt) {
  const std::filesystem::path dir = scratch.path() / "jobs" / "far";
  write_small_job(dir, 2, 100000);
  std::ofstream(dir / "2.txt", std::ios::app) << "900 0 10 0 0 1\n";
  const json validated = call("job.validate", {{"job", "far"}});
  ASSERT_EQ(validated["result"]["validation"], "invalid") << validated.dump();
  const json refused = call("print.start", {{"job", "far"}});
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  EXPECT_EQ(refused["error"]["code"], -32000);
  const std::string message = refused["error"]["message"].get<std::string>();
  EXPECT_NE(message.find("does not plan"), std::string::npos) << message;
  EXPECT_NE(message.find("2.txt:"), std::string::npos) << message;
  const json s = status();
  EXPECT_EQ(s["state"], "idle");
  EXPECT_TRUE(s["job"].is_null());
  EXPECT_FALSE(s["homed"].get<bool>()) << "the job's G28 reached the board";
  EXPECT_EQ(s["temperatures"]["T0"]["target"], 0) << "the job's heating reached the board";
}

TEST_F(ServeSocket, EmergencyStopDuringAMove) {
  ASSERT_TRUE(call("home").contains("result"));
  // A slow jog: 50 mm at 0.5 mm/s, 100 s of board time. The board acknowledges it once it is
  // in its planner; M400 then waits for the move to end.
  const json jog = call("jog", {{"axis", "Y"}, {"distance", 50.0}, {"speed", 0.5}});
  ASSERT_TRUE(jog.contains("result")) << jog.dump();
  ApiClient waiter;
  ASSERT_TRUE(waiter.connect(socket, error)) << error;
  json waited;
  std::thread wait_for_moves([&] { waited = call(waiter, "gcode.script", {{"script", "M400"}}); });
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const json stop = call("emergency_stop", {{"reason", "test"}});
  EXPECT_EQ(stop["result"]["state"], "e-stopped");
  wait_for_moves.join();
  // The waiting client is told, and the board itself says it halted.
  ASSERT_TRUE(waited.contains("error")) << waited.dump();
  EXPECT_NE(waited["error"]["message"].get<std::string>().find("interrupted"), std::string::npos);
  ASSERT_TRUE(wait_until([](const json& s) { return s["board_halted"].is_string(); }));
  EXPECT_EQ(status()["state"], "e-stopped");
  EXPECT_EQ(status()["reason"], "test");
  EXPECT_TRUE(call("home").contains("error"));
  EXPECT_TRUE(call("jog", {{"axis", "X"}, {"distance", 1.0}}).contains("error"));
  ASSERT_TRUE(call("reset").contains("result"));
  ASSERT_TRUE(wait_for_state("idle")) << log.str();
  EXPECT_TRUE(status()["board_halted"].is_null());
}

TEST_F(ServeSocket, JogsStayWithinSoftLimitsAndMove) {
  ASSERT_TRUE(call("home").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  const double home_x = status()["position"]["X"].get<double>();
  const json far = call("jog", {{"axis", "X"}, {"distance", 10000.0}});
  ASSERT_TRUE(far.contains("error"));
  EXPECT_NE(far["error"]["message"].get<std::string>().find("soft limits"), std::string::npos);
  const json near = call("jog", {{"axis", "X"}, {"distance", 5.0}, {"speed", 50.0}});
  ASSERT_TRUE(near.contains("result")) << near.dump();
  EXPECT_DOUBLE_EQ(status()["position"]["X"].get<double>(), home_x + 5.0);
  const json m114 = call("gcode.script", {{"script", "M114"}});
  ASSERT_TRUE(m114.contains("result")) << m114.dump();
  ASSERT_FALSE(m114["result"]["output"].empty());
  EXPECT_EQ(m114["result"]["output"][0].get<std::string>().rfind(
                fmt::format("X:{:.3f}", home_x + 5.0), 0),
            0u)
      << m114.dump();
}

// Debian's printrun `printcore` (what Pronterface prints with) on the virtual port: connects,
// streams a file with line numbers and checksums (N-1 M110 first) to the end.
TEST_F(ServeSocket, PrintcoreStreamsAFileThroughTheVirtualPort) {
  // scripts/setup.sh installs printrun: without it this is a failure, not a skip.
  ASSERT_EQ(std::system("/usr/bin/python3 -c 'import printrun.printcore' 2>/dev/null"), 0)
      << "printrun is not installed (scripts/setup.sh installs it)";
  std::ofstream gcode(scratch.path() / "small.gcode");
  gcode << "G28\nG90\nM83\nG92 E0\n";
  for (int i = 1; i <= 20; ++i) {
    gcode << "G1 X" << i << " Y" << (i % 5) << " Z" << 10 + i * 0.2 << " B" << i * 0.5 << " C"
          << i * 9 << " E0.1 F3000 ; move " << i << "\n";
  }
  gcode << "M105\nM114\nG1 X20 Y4 Z14 B10 C180 F3000\n";
  gcode.close();
  std::ofstream script(scratch.path() / "print.py");
  script << R"(import sys, time, logging
from printrun.printcore import printcore
from printrun import gcoder
lines = [l.strip() for l in open(sys.argv[2])]
p = printcore(sys.argv[1], 115200)
deadline = time.time() + 30
while not p.online and time.time() < deadline: time.sleep(0.05)
if not p.online: sys.exit("never online")
p.startprint(gcoder.LightGCode(lines))
while p.printing and time.time() < deadline: time.sleep(0.05)
done = not p.printing
p.disconnect()
sys.exit(0 if done else "did not finish")
)";
  script.close();
  const std::string command =
      "timeout 60 /usr/bin/python3 " + (scratch.path() / "print.py").string() + " " +
      (scratch.path() / "ttyTrunnion").string() + " " + (scratch.path() / "small.gcode").string() +
      " > " + (scratch.path() / "printcore.log").string() + " 2>&1";
  const int rc = std::system(command.c_str());
  std::ifstream printcore_log(scratch.path() / "printcore.log");
  const std::string printcore_output((std::istreambuf_iterator<char>(printcore_log)),
                                     std::istreambuf_iterator<char>());
  ASSERT_EQ(rc, 0) << printcore_output << log.str();
  // Every move reached the board: the position is the last line's.
  const json s = status();
  EXPECT_DOUBLE_EQ(s["position"]["X"].get<double>(), 20.0);
  EXPECT_DOUBLE_EQ(s["position"]["B"].get<double>(), 10.0);
  EXPECT_DOUBLE_EQ(s["position"]["C"].get<double>(), 180.0);
  EXPECT_NEAR(s["position"]["E"].get<double>(), 2.0, 1e-9);
}

// A host on the virtual port: lines out, each answer up to its `ok` back.
class VirtualHost {
 public:
  explicit VirtualHost(const std::filesystem::path& port) {
    fd_ = ::open(port.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (fd_ < 0) return;
    termios t{};
    ::tcgetattr(fd_, &t);
    ::cfmakeraw(&t);
    ::tcsetattr(fd_, TCSANOW, &t);
  }
  ~VirtualHost() {
    if (fd_ >= 0) ::close(fd_);
  }
  bool open() const { return fd_ >= 0; }
  // The lines the port answered `command` with, its `ok` (or `ok T:...`) last; empty when
  // nothing came for 30 s.
  std::vector<std::string> ask(const std::string& command) {
    const std::string line = command + "\n";
    if (::write(fd_, line.data(), line.size()) != static_cast<ssize_t>(line.size())) return {};
    std::vector<std::string> lines;
    while (true) {
      const std::size_t end = pending_.find('\n');
      if (end != std::string::npos) {
        std::string got = pending_.substr(0, end);
        pending_.erase(0, end + 1);
        if (!got.empty() && got.back() == '\r') got.pop_back();
        if (got.empty() || got == "start") continue;
        lines.push_back(got);
        if (got.rfind("ok", 0) == 0) return lines;
        continue;
      }
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 30000) <= 0) return {};
      char buffer[512];
      const ssize_t n = ::read(fd_, buffer, sizeof buffer);
      if (n <= 0) return {};
      pending_.append(buffer, static_cast<std::size_t>(n));
    }
  }

 private:
  int fd_ = -1;
  std::string pending_;
};

std::string message_of(const json& answer) {
  return answer.contains("error") ? answer["error"]["message"].get<std::string>() : "";
}

// Issue 20 (2): no motion before a G28 the board acknowledged, and none again after an
// e-stop and a reset, whose position the board reports again instead of a made-up 0.
TEST_F(ServeSocket, MotionWaitsForAHomeTheBoardAcknowledged) {
  const json fresh = status();
  EXPECT_FALSE(fresh["homed"].get<bool>());
  const std::string jog = message_of(call("jog", {{"axis", "X"}, {"distance", 10.0}}));
  EXPECT_NE(jog.find("X is not homed"), std::string::npos) << jog;
  const std::string gcode = message_of(call("gcode.script", {{"script", "G1 X10 F600"}}));
  EXPECT_NE(gcode.find("X is not homed"), std::string::npos) << gcode;
  ASSERT_TRUE(call("home").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  EXPECT_TRUE(status()["homed"].get<bool>());
  EXPECT_EQ(status()["position"]["X"], -200.0);  // the simulated endstop
  ASSERT_TRUE(call("jog", {{"axis", "X"}, {"distance", 10.0}}).contains("result"));
  ASSERT_TRUE(call("emergency_stop").contains("result"));
  const json stopped = status();
  EXPECT_FALSE(stopped["homed"].get<bool>());
  EXPECT_EQ(stopped["position"]["X"], "unknown") << stopped.dump();
  ASSERT_TRUE(call("reset").contains("result"));
  ASSERT_TRUE(wait_for_state("idle")) << log.str();
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  const json after = status();
  EXPECT_FALSE(after["homed"].get<bool>());
  EXPECT_EQ(after["position"]["X"], 0.0) << "the reset board's own M114";
  const std::string again = message_of(call("jog", {{"axis", "X"}, {"distance", 10.0}}));
  EXPECT_NE(again.find("not homed"), std::string::npos) << again;
}

// Issue 20 (3): the gcode method, the console and the virtual port refuse what would leave
// the soft limits, from the board-confirmed position, relative moves too.
TEST_F(ServeSocket, EveryPathRefusesAMoveOutsideTheSoftLimits) {
  ASSERT_TRUE(call("home").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  const std::string far = message_of(call("gcode.script", {{"script", "G1 X1000 F600"}}));
  EXPECT_NE(far.find("X would go to 1000.000 mm, outside its soft limits [-200, 200]"),
            std::string::npos)
      << far;
  // From the endstop at X -200, a relative +450 reaches 250.
  const std::string relative =
      message_of(call("gcode.script", {{"script", "G91\nG1 X100\nG1 X350\nG90"}}));
  EXPECT_NE(relative.find("line 3: G1: X would go to 250.000 mm"), std::string::npos) << relative;
  EXPECT_EQ(status()["position"]["X"], -200.0) << "nothing of the refused script was sent";
  std::istringstream in("G1 Z400 F600\nquit\n");
  std::ostringstream out, err;
  run_console(ApiEndpoint{socket, {}, {}}, in, out, err);
  EXPECT_NE(err.str().find("Z would go to 400.000 mm"), std::string::npos) << err.str();
  VirtualHost host(scratch.path() / "ttyTrunnion");
  ASSERT_TRUE(host.open());
  const std::vector<std::string> answer = host.ask("G1 B150 F600");
  ASSERT_EQ(answer.size(), 2u);
  EXPECT_NE(answer[0].find("B would go to 150.000 deg"), std::string::npos) << answer[0];
  EXPECT_EQ(status()["position"]["B"], 0.0);
}

// Issue 20 (1): a G28 sent through the virtual port is read back: M114 there and the status
// show where the board's endstops put the head, not the position before it.
TEST_F(ServeSocket, AG28ThroughTheVirtualPortIsReadBack) {
  ASSERT_TRUE(call("home").contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) { return s["position_known"].get<bool>(); }));
  ASSERT_TRUE(
      call("jog", {{"axis", "X"}, {"distance", 150.0}, {"speed", 100.0}}).contains("result"));
  EXPECT_EQ(status()["position"]["X"], -50.0);
  VirtualHost host(scratch.path() / "ttyTrunnion");
  ASSERT_TRUE(host.open());
  const std::vector<std::string> homed = host.ask("G28");
  ASSERT_FALSE(homed.empty());
  EXPECT_EQ(homed.back(), "ok");
  const std::vector<std::string> where = host.ask("M114");
  ASSERT_EQ(where.size(), 2u);
  EXPECT_EQ(where[0].rfind("X:-200.000 Y:-200.000 Z:230.000 E:", 0), 0u) << where[0];
  EXPECT_EQ(status()["position"]["X"], -200.0);
}

// Issue 20 (8): the temperatures are polled (at least once a second) with their age; the
// virtual port answers M105 from them, not from a reading taken before the heating.
TEST_F(ServeSocket, TemperaturesAreFreshInTheStatusAndOnTheVirtualPort) {
  // While the M109 waits (one line in flight for the whole heat-up) the status follows the
  // board's reports.
  ApiClient heater;
  ASSERT_TRUE(heater.connect(socket, error)) << error;
  json heated;
  std::thread heat([&] {
    heated = call(heater, "temperature.set", {{"heater", "T0"}, {"target", 200.0}, {"wait", true}});
  });
  const bool rising = wait_until([](const json& s) {
    const json& t0 = s["temperatures"]["T0"];
    return s["state"] == "heating" && t0["actual"].is_number() &&
           t0["actual"].get<double>() > 100.0;
  });
  heat.join();
  EXPECT_TRUE(rising) << "the status kept the temperature from before the M109";
  ASSERT_TRUE(heated.contains("result")) << heated.dump();
  ASSERT_TRUE(wait_until([](const json& s) {
    const json& t0 = s["temperatures"]["T0"];
    return t0["actual"].is_number() && t0["actual"].get<double>() > 195.0;
  })) << status().dump();
  EXPECT_TRUE(status()["temperatures"]["T0"]["age_s"].is_number());
  VirtualHost host(scratch.path() / "ttyTrunnion");
  ASSERT_TRUE(host.open());
  const std::vector<std::string> temps = host.ask("M105");
  ASSERT_EQ(temps.size(), 1u);
  const double reported = std::strtod(temps[0].c_str() + 5, nullptr);  // after "ok T:"
  EXPECT_GT(reported, 195.0) << temps[0];
}

// Issue 20 (1): a move the board refused does not move the model. On RepRapFirmware a G1
// without F under G93 is refused ("move skipped"); the command checks let it pass (nothing
// in it leaves the limits), so only the board's answer can tell.
TEST(ServeBoardRefusal, ARefusedMoveIsReadBackNotBelieved) {
  testing::ScratchDirectory scratch;
  DaemonOptions options = testing::simulated_daemon_options(scratch.path());
  options.profile_path = std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/head-table.yaml";
  options.job_scan_s = 0;
  boost::asio::io_context io;
  std::ostringstream log;
  Daemon daemon(io, testing::shipped_profile("head-table"), options, log);
  ASSERT_TRUE(daemon.start()) << log.str();
  std::thread loop([&] { io.run(); });
  ApiClient client;
  std::string error;
  ASSERT_TRUE(client.connect(options.socket_path, error)) << error;
  const auto call = [&](const std::string& method, json params) {
    return client.call(method, params, error).value_or(json::object());
  };
  const auto wait_until = [&](const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(call("status.query", json::object())["result"])) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  };
  const auto known = [](const json& s) { return s.value("position_known", false); };
  EXPECT_TRUE(wait_until([&](const json& s) { return s["state"] == "idle" && known(s); }))
      << log.str();
  EXPECT_TRUE(call("home", json::object()).contains("result")) << log.str();
  EXPECT_TRUE(wait_until(known));
  const json before = call("status.query", json::object())["result"]["position"];
  const json refused = call("gcode.script", {{"script", "G93\nG1 X100\nG94"}});
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  EXPECT_NE(refused["error"]["message"].get<std::string>().find("move skipped"), std::string::npos)
      << refused.dump();
  EXPECT_TRUE(wait_until(known)) << "the position was not asked again";
  const json after = call("status.query", json::object())["result"]["position"];
  EXPECT_EQ(after["X"], before["X"]) << "the model believed the refused move";
  EXPECT_NE(after["X"], 100.0);
  boost::asio::post(io, [&] { daemon.stop(); });
  loop.join();
}

}  // namespace
}  // namespace trunnion::host
