// The daemon's service against what it does not control: bytes that are not UTF-8 in job
// files, job names and board replies; clients that never speak or never read; running out of
// descriptors; symlinks out of the jobs directory. In each the daemon keeps answering.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <fstream>
#include <future>
#include <iostream>
#include <sstream>
#include <thread>

#include "child_process.hpp"
#include "host/api_token.hpp"
#include "host/client.hpp"
#include "host/daemon.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// The first `lines` waypoints of model_1's first `layers` layers.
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

// A raw unix-socket connection to the daemon, non-blocking, for clients that misbehave.
int connect_unix(const std::filesystem::path& path) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  std::snprintf(address.sun_path, sizeof address.sun_path, "%s", path.c_str());
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

int connect_tcp(const boost::asio::ip::tcp::endpoint& to) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const auto address = to.data();
  if (::connect(fd, address, static_cast<socklen_t>(to.size())) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// Whether the daemon closed `fd` by `deadline` (EOF or an error; what it sent before is read).
bool closed_by_peer(int fd, Clock::time_point deadline) {
  char buffer[4096];
  while (Clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::recv(fd, buffer, sizeof buffer, MSG_DONTWAIT);
    if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) return true;
  }
  return false;
}

long resident_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::strtol(line.c_str() + 6, nullptr, 10);
  }
  return -1;
}

class ServeRobust : public ::testing::Test {
 protected:
  // On the in-process simulated board, or on `board_port` when given.
  void start_daemon(DaemonOptions options = {}, std::optional<std::string> board_port = {}) {
    options = testing::simulated_daemon_options(scratch.path(), std::move(options));
    if (board_port) {
      options.simulate = false;
      options.port = board_port;
    }
    socket = options.socket_path;
    daemon =
        std::make_unique<Daemon>(io, testing::shipped_profile("bc-table-reference"), options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io.run(); });
    ASSERT_TRUE(client.connect(socket, error)) << error;
    // Spoken: from now on the connection is not one of those that have said nothing.
    ASSERT_TRUE(answering());
  }
  void TearDown() override {
    if (daemon) boost::asio::post(io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
    daemon.reset();
  }
  json call(const std::string& method, json params = json::object()) {
    std::optional<json> answer = client.call(method, params, error);
    EXPECT_TRUE(answer) << error;
    return answer.value_or(json::object());
  }
  // The daemon answers a status query on the client connected at start.
  bool answering() { return call("status.query").contains("result"); }
  // Polls job.list until `pred` holds for the job named `name`; false after 30 s.
  bool wait_for_listed(const std::string& name, const std::function<bool(const json&)>& pred) {
    const auto give_up = Clock::now() + std::chrono::seconds(30);
    while (Clock::now() < give_up) {
      const json listed = call("job.list");
      for (const json& job : listed["result"]["jobs"]) {
        if (job["name"] == name && pred(job)) return true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }
  std::string log_text() {
    // The loop writes the log; read it from there.
    std::promise<std::string> text;
    boost::asio::post(io, [&] { text.set_value(log.str()); });
    return text.get_future().get();
  }

  testing::ScratchDirectory scratch;
  boost::asio::io_context io;
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  std::filesystem::path socket;
  ApiClient client;
  std::string error;
};

// A planar G-code job with a byte that is not UTF-8: its diagnostics quote the line, escaped.
TEST_F(ServeRobust, AJobFileThatIsNotUtf8IsEscapedNotFatal) {
  DaemonOptions options;
  options.job_scan_s = 0;
  start_daemon(options);
  std::filesystem::create_directories(scratch.path() / "jobs");
  std::ofstream(scratch.path() / "jobs" / "bad.gcode") << "G28\nG1 X\xff Y1 F600\n";
  const json answer = call("job.validate", {{"job", "bad.gcode"}});
  ASSERT_TRUE(answer.contains("result")) << answer;
  EXPECT_EQ(answer["result"]["validation"], "invalid") << answer;
  const std::string diagnostics = answer["result"]["diagnostics"].get<std::string>();
  EXPECT_NE(diagnostics.find("bad.gcode:2"), std::string::npos) << diagnostics;
  EXPECT_NE(diagnostics.find("\\xff"), std::string::npos) << diagnostics;
  // The record was stored (the store's JSON file is escaped too) and is listed.
  EXPECT_TRUE(wait_for_listed("bad.gcode", [](const json& j) { return j["valid"] == false; }));
  EXPECT_TRUE(answering());
}

// A job folder whose name is not UTF-8: listed with the byte escaped, validated by the
// background scan, its record stored; the daemon answers throughout.
TEST_F(ServeRobust, AJobFolderNamedInNotUtf8IsListedEscaped) {
  write_small_job(scratch.path() / "jobs" / "n\xffme", 1, 20);
  DaemonOptions options;
  options.job_scan_s = 0.05;
  start_daemon(options);
  EXPECT_TRUE(wait_for_listed("n\\xffme", [](const json& j) { return j["validation"] == "valid"; }))
      << log_text();
  EXPECT_TRUE(answering());
}

// A board that answers M105 with bytes that are not UTF-8, played by the test on a pty.
TEST_F(ServeRobust, ABoardReplyThatIsNotUtf8IsEscaped) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
  ASSERT_GE(master, 0);
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  const std::string slave = ::ptsname(master);
  termios raw{};
  const int held = ::open(slave.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
  ASSERT_GE(held, 0);
  ::tcgetattr(held, &raw);
  ::cfmakeraw(&raw);
  ::tcsetattr(held, TCSANOW, &raw);
  std::atomic<bool> stop{false};
  // Marlin without ADVANCED_OK: `ok` for every line, M114 and M105 answered first.
  std::thread board([&] {
    std::string partial;
    char buffer[512];
    while (!stop) {
      pollfd p{master, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const ssize_t n = ::read(master, buffer, sizeof buffer);
      if (n <= 0) break;
      for (ssize_t i = 0; i < n; ++i) {
        if (buffer[i] != '\n') {
          partial.push_back(buffer[i]);
          continue;
        }
        std::string reply;
        if (partial.find("M114") != std::string::npos) {
          reply = "X:0.00 Y:0.00 Z:0.00 B:0.00 C:0.00 E:0.00 Count X:0 Y:0 Z:0\nok\n";
        } else if (partial.find("M105") != std::string::npos) {
          reply = "echo:\xff\xfe\nok T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0\n";
        } else {
          reply = "ok\n";
        }
        partial.clear();
        if (::write(master, reply.data(), reply.size()) < 0) return;
      }
    }
  });
  DaemonOptions options;
  options.job_scan_s = 0;
  start_daemon(options, slave);
  const auto give_up = Clock::now() + std::chrono::seconds(20);
  while (call("status.query")["result"]["state"] != "idle" && Clock::now() < give_up) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const json answer = call("gcode.script", {{"script", "M105"}});
  stop = true;
  ASSERT_TRUE(answer.contains("result")) << answer << log_text();
  EXPECT_EQ(answer["result"]["output"][0], "echo:\\xff\\xfe") << answer;
  EXPECT_TRUE(answering());
  boost::asio::post(io, [this] { daemon->stop(); });
  loop.join();
  daemon.reset();
  board.join();
  ::close(held);
  ::close(master);
}

// A client that pipelines requests and never reads an answer is dropped once 1 MiB of
// answers waits for it; the daemon's memory stays bounded and others are answered.
TEST_F(ServeRobust, AClientThatNeverReadsIsDropped) {
  start_daemon();
  const long before_kib = resident_kib();
  const int fd = connect_unix(socket);
  ASSERT_GE(fd, 0);
  const std::string request = "{\"method\": \"status.query\"}\n";
  std::string burst;
  for (int i = 0; i < 256; ++i) burst += request;
  std::size_t written = 0;
  bool dropped = false;
  const auto give_up = Clock::now() + std::chrono::seconds(30);
  // 2 MiB of requests would be about 60 MiB of answers.
  while (written < (2u << 20) && Clock::now() < give_up) {
    pollfd p{fd, POLLOUT, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::send(fd, burst.data(), burst.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) continue;
    if (n < 0) {
      dropped = true;  // EPIPE, ECONNRESET: the daemon closed it
      break;
    }
    written += static_cast<std::size_t>(n);
  }
  ::close(fd);
  EXPECT_TRUE(dropped) << written << " bytes of requests written, never dropped";
  EXPECT_TRUE(answering());
  EXPECT_NE(log_text().find("does not read its answers"), std::string::npos) << log_text();
  // The bound: 1 MiB of answers and 64 KiB of requests per client; 32 MiB is far above
  // that and far below what the answers to the requests written would take.
  const long growth_kib = resident_kib() - before_kib;
  std::cout << "dropped after " << written << " bytes of requests; RSS grew " << growth_kib
            << " KiB\n";
#if !defined(__SANITIZE_ADDRESS__)
  // AddressSanitizer keeps freed memory in quarantine, so RSS says nothing of what is held.
  EXPECT_LT(growth_kib, 32 * 1024);
#endif
}

// 200 connections that never send a byte, half on the unix socket and half over TCP: each
// is closed at its deadline (or sooner, when more than 64 wait), and the daemon answers
// meanwhile.
TEST_F(ServeRobust, SilentClientsAreClosedAndOthersServed) {
  DaemonOptions options;
  options.tcp = "0";
  options.tcp_auth_timeout_s = 0.5;
  start_daemon(options);
  std::vector<int> silent;
  for (int i = 0; i < 100; ++i) {
    silent.push_back(connect_unix(socket));
    silent.push_back(connect_tcp(*daemon->tcp_endpoint()));
  }
  for (const int fd : silent) ASSERT_GE(fd, 0);
  EXPECT_TRUE(answering());
  const auto give_up = Clock::now() + std::chrono::seconds(20);
  std::size_t closed = 0;
  for (const int fd : silent) {
    closed += closed_by_peer(fd, give_up) ? 1 : 0;
    ::close(fd);
  }
  EXPECT_EQ(closed, silent.size());
  EXPECT_TRUE(answering()) << "a client that has spoken is not closed for being idle";
}

// Symlinks leading out of the jobs directory, as a job or inside a job folder, are listed as
// refused and never read: nothing of the outside file reaches an answer, the store or the log.
TEST_F(ServeRobust, NothingOutsideTheJobsDirectoryIsRead) {
  namespace fs = std::filesystem;
  const fs::path outside = scratch.path() / "outside";
  fs::create_directories(outside);
  std::ofstream(outside / "secret.gcode") << "G28\nSECRET-shadow-line root:$6$salt\n";
  std::ofstream(outside / "3.txt") << "SECRET-shadow-line root:$6$salt\n";
  const fs::path jobs = scratch.path() / "jobs";
  write_small_job(jobs / "mixed", 2, 20);
  fs::create_symlink(outside / "secret.gcode", jobs / "evil.gcode");
  fs::create_symlink(outside / "3.txt", jobs / "mixed" / "3.txt");
  fs::create_symlink(outside, jobs / "linked");
  write_small_job(jobs / "fine", 1, 20);
  DaemonOptions options;
  options.job_scan_s = 0.05;
  start_daemon(options);
  // Once the fine job validated, the scan has had its chance to read the others.
  EXPECT_TRUE(wait_for_listed("fine", [](const json& j) { return j["validation"] == "valid"; }))
      << call("job.list");
  const json listed = call("job.list");
  ASSERT_TRUE(listed.contains("result")) << listed;
  EXPECT_EQ(listed.dump().find("SECRET"), std::string::npos) << listed;
  for (const json& job : listed["result"]["jobs"]) {
    if (job["name"] == "fine") continue;
    EXPECT_EQ(job["validation"], "refused") << job;
    EXPECT_NE(job.value("error", "").find("outside the jobs directory"), std::string::npos) << job;
  }
  for (const char* name : {"evil.gcode", "mixed", "linked", "linked/secret.gcode", "../outside"}) {
    for (const char* method : {"job.validate", "print.start"}) {
      const json refused = call(method, {{"job", name}});
      ASSERT_TRUE(refused.contains("error")) << method << " " << name << ": " << refused;
      EXPECT_EQ(refused["error"]["code"], -32000) << refused;
      EXPECT_EQ(refused.dump().find("SECRET"), std::string::npos) << refused;
    }
  }
  EXPECT_EQ(call("status.query")["result"]["state"], "idle");
  std::ifstream store(scratch.path() / "state" / "validated.json");
  const std::string stored((std::istreambuf_iterator<char>(store)),
                           std::istreambuf_iterator<char>());
  EXPECT_EQ(stored.find("SECRET"), std::string::npos) << stored;
  EXPECT_EQ(log_text().find("SECRET"), std::string::npos) << log_text();
}

// Out of descriptors (a child daemon under `prlimit --nofile`): 80 TCP connections that never
// authenticate exhaust them, accept fails with EMFILE, and the daemon still takes a client.
TEST(ServeRobustLimits, AcceptErrorsDoNotStopService) {
  testing::ScratchDirectory scratch;
  // A free port for the child's listener.
  boost::asio::io_context io;
  boost::asio::ip::tcp::acceptor probe(
      io, boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), 0));
  const unsigned short port = probe.local_endpoint().port();
  probe.close();
  const std::string token = "robust-test-token";
  ::setenv(api_token_env, token.c_str(), 1);
  const std::filesystem::path socket = scratch.path() / "run" / "trunnion.sock";
  const std::filesystem::path log = scratch.path() / "serve.log";
  const std::string command = std::string("exec /usr/bin/prlimit --nofile=40:40 -- ") +
                              TRUNNION_CLI + " serve --simulate --profile " + TRUNNION_SOURCE_DIR +
                              "/machine_profiles/bc-table-reference.yaml --socket " +
                              socket.string() + " --state-dir " +
                              (scratch.path() / "state").string() +
                              " --tcp 127.0.0.1:" + std::to_string(port) + " 2> " + log.string();
  test::ChildProcess daemon({"/bin/sh", "-c", command});
  ::unsetenv(api_token_env);
  const boost::asio::ip::tcp::endpoint to(boost::asio::ip::make_address("127.0.0.1"), port);
  // Up once the TCP listener is (it opens after the unix socket).
  const auto give_up = Clock::now() + std::chrono::seconds(20);
  int ready = -1;
  while (ready < 0 && Clock::now() < give_up && daemon.running()) {
    ready = connect_tcp(to);
    if (ready < 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_GE(ready, 0) << "the daemon did not start";
  ::close(ready);
  std::vector<int> silent;
  for (int i = 0; i < 80; ++i) {
    const int fd = connect_tcp(to);
    ASSERT_GE(fd, 0);
    silent.push_back(fd);
  }
  // A client after them is answered while they are all still connected.
  auto answered = std::async(std::launch::async, [&] {
    ApiClient client;
    std::string error;
    if (!client.connect_tcp("127.0.0.1:" + std::to_string(port), token, error)) return error;
    const std::optional<json> info = client.call("info", json::object(), error);
    if (!info) return error;
    return std::string(info->contains("result") ? "answered" : info->dump());
  });
  const bool in_time = answered.wait_for(std::chrono::seconds(20)) == std::future_status::ready;
  for (const int fd : silent) ::close(fd);
  if (!in_time) daemon.kill_hard();  // unblocks the client
  EXPECT_TRUE(in_time) << "no answer within 20 s";
  EXPECT_EQ(answered.get(), "answered");
  EXPECT_TRUE(daemon.running() || !in_time);
  daemon.stop();
  // The descriptors did run out: the case is the one it means to be.
  std::ifstream in(log);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("cannot accept a client: Too many open files"), std::string::npos) << text;
}

}  // namespace
}  // namespace trunnion::host
