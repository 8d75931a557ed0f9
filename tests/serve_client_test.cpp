// The clients' side of a daemon that misbehaves or goes away: a call times out with a message
// that says so, and the console reconnects after a restart instead of exiting.
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <sstream>
#include <thread>

#include "host/client.hpp"
#include "host/daemon.hpp"
#include "host/text_escape.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

TEST(TextEscape, BytesThatAreNotUtf8BecomeHexAndTextStays) {
  EXPECT_EQ(escape_invalid_utf8("G1 X\xff"), "G1 X\\xff");
  EXPECT_EQ(escape_invalid_utf8("205 \xc2\xb0"
                                "C \xe2\x82\xac \xf0\x9f\x94\xa5"),
            "205 \xc2\xb0"
            "C \xe2\x82\xac \xf0\x9f\x94\xa5");
  EXPECT_EQ(escape_invalid_utf8("\xc0\xaf"), "\\xc0\\xaf");                    // overlong '/'
  EXPECT_EQ(escape_invalid_utf8("\xed\xa0\x80"), "\\xed\\xa0\\x80");           // a surrogate
  EXPECT_EQ(escape_invalid_utf8("\xe2\x82"), "\\xe2\\x82");                    // cut short
  EXPECT_EQ(escape_invalid_utf8("\xf4\x90\x80\x80"), "\\xf4\\x90\\x80\\x80");  // past U+10FFFF
  const json j = {{"n\xffme", json::array({"echo:\xff\xfe", 1})}};
  EXPECT_EQ(dump_json(j), R"({"n\\xffme":["echo:\\xff\\xfe",1]})");
  // Every pair of bytes: the escaped text is UTF-8 and dumps without throwing.
  for (int a = 0; a < 256; ++a) {
    for (int b = 0; b < 256; ++b) {
      const std::string text{static_cast<char>(a), static_cast<char>(b)};
      ASSERT_TRUE(is_utf8(escape_invalid_utf8(text))) << a << " " << b;
      ASSERT_NO_THROW(dump_json(json(text))) << a << " " << b;
    }
  }
}

// A unix socket that listens and never accepts: connect succeeds (the backlog), nothing answers.
class DeafListener {
 public:
  explicit DeafListener(const std::filesystem::path& path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un address{};
    address.sun_family = AF_UNIX;
    std::snprintf(address.sun_path, sizeof address.sun_path, "%s", path.c_str());
    ok_ = ::bind(fd_, reinterpret_cast<const sockaddr*>(&address), sizeof address) == 0 &&
          ::listen(fd_, 8) == 0;
  }
  ~DeafListener() { ::close(fd_); }
  bool ok() const { return ok_; }

 private:
  int fd_ = -1;
  bool ok_ = false;
};

TEST(ApiClientTimeout, ADaemonThatNeverAnswersTimesOutWithAMessage) {
  testing::ScratchDirectory scratch;
  const std::filesystem::path path = scratch.path() / "deaf.sock";
  DeafListener deaf(path);
  ASSERT_TRUE(deaf.ok());
  ApiClient client;
  client.set_timeout(0.2);
  std::string error;
  ASSERT_TRUE(client.connect(path, error)) << error;
  EXPECT_FALSE(client.call("info", json::object(), error));
  EXPECT_NE(error.find("no answer from the daemon within 0.2 s"), std::string::npos) << error;

  ApiEndpoint where{path, {}, {}};
  where.timeout_s = 0.2;
  std::ostringstream out, err;
  EXPECT_EQ(run_client(where, "status.query", json::object(), out, err), 2);
  EXPECT_NE(err.str().find("status.query: no answer from the daemon within 0.2 s"),
            std::string::npos)
      << err.str();
}

// Lines typed at the console, one at a time: reading blocks until the test gives the next.
class LineFeed final : public std::streambuf {
 public:
  void push(const std::string& line) {
    const std::lock_guard lock(mutex_);
    queued_ += line + "\n";
    ready_.notify_all();
  }

 protected:
  int_type underflow() override {
    std::unique_lock lock(mutex_);
    ready_.wait(lock, [this] { return !queued_.empty(); });
    current_ = std::move(queued_);
    queued_.clear();
    setg(current_.data(), current_.data(), current_.data() + current_.size());
    return traits_type::to_int_type(current_[0]);
  }

 private:
  std::mutex mutex_;
  std::condition_variable ready_;
  std::string queued_, current_;
};

// What the console prints, read by the test while the console writes.
class SharedText final : public std::streambuf {
 public:
  // Waits until `text` occurs `times` times; false after 30 s.
  bool wait_for(const std::string& text, std::size_t times = 1) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, std::chrono::seconds(30), [&] { return count(text) >= times; });
  }
  std::string str() {
    const std::lock_guard lock(mutex_);
    return text_;
  }

 protected:
  int_type overflow(int_type c) override {
    if (c == traits_type::eof()) return traits_type::not_eof(c);
    const std::lock_guard lock(mutex_);
    text_.push_back(traits_type::to_char_type(c));
    changed_.notify_all();
    return c;
  }

 private:
  std::size_t count(const std::string& text) const {
    std::size_t n = 0;
    for (std::size_t at = 0; (at = text_.find(text, at)) != std::string::npos; at += text.size()) {
      ++n;
    }
    return n;
  }
  std::mutex mutex_;
  std::condition_variable changed_;
  std::string text_;
};

class ConsoleReconnect : public ::testing::Test {
 protected:
  void start_daemon() {
    DaemonOptions options = testing::simulated_daemon_options(scratch.path());
    options.job_scan_s = 0;
    socket = options.socket_path;
    daemon =
        std::make_unique<Daemon>(*io, testing::shipped_profile("bc-table-reference"), options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io->run(); });
  }
  void stop_daemon() {
    if (daemon) boost::asio::post(*io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
    daemon.reset();
    // Handlers the old daemon left queued go with their io_context, never run.
    io = std::make_unique<boost::asio::io_context>();
  }
  void TearDown() override { stop_daemon(); }

  testing::ScratchDirectory scratch;
  std::unique_ptr<boost::asio::io_context> io = std::make_unique<boost::asio::io_context>();
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  std::filesystem::path socket;
};

TEST_F(ConsoleReconnect, TheConsoleCarriesOnAfterTheDaemonRestarts) {
  start_daemon();
  LineFeed feed;
  std::istream in(&feed);
  SharedText out_text, err_text;
  std::ostream out(&out_text), err(&err_text);
  ApiEndpoint where{socket, {}, {}};
  where.reconnect_s = 30.0;
  int exit_status = -1;
  std::thread console([&] { exit_status = run_console(where, in, out, err); });
  feed.push("status");
  EXPECT_TRUE(out_text.wait_for("state: ", 1)) << err_text.str();
  stop_daemon();
  start_daemon();
  feed.push("status");
  EXPECT_TRUE(out_text.wait_for("state: ", 2)) << out_text.str() << err_text.str();
  EXPECT_NE(out_text.str().find("reconnected to the daemon"), std::string::npos) << out_text.str();
  feed.push("jobs");
  EXPECT_TRUE(out_text.wait_for("jobs in ")) << out_text.str() << err_text.str();
  feed.push("frobnicate");
  EXPECT_TRUE(err_text.wait_for("unknown command 'frobnicate'")) << err_text.str();
  feed.push("quit");
  console.join();
  EXPECT_EQ(exit_status, 0) << err_text.str();
}

// `trunnion console` on a terminal (a pty made by util-linux `script`), typed at through a pipe.
class TerminalConsole {
 public:
  explicit TerminalConsole(const std::string& command) {
    int to_child[2], from_child[2];
    if (::pipe(to_child) != 0 || ::pipe(from_child) != 0) return;
    pid_ = ::fork();
    if (pid_ == 0) {
      ::dup2(to_child[0], STDIN_FILENO);
      ::dup2(from_child[1], STDOUT_FILENO);
      ::dup2(from_child[1], STDERR_FILENO);
      ::close(to_child[1]);
      ::close(from_child[0]);
      ::execl("/usr/bin/script", "script", "-qfec", command.c_str(), "/dev/null", nullptr);
      ::_exit(127);
    }
    ::close(to_child[0]);
    ::close(from_child[1]);
    in_ = to_child[1];
    out_ = from_child[0];
  }
  ~TerminalConsole() {
    if (in_ >= 0) ::close(in_);
    if (out_ >= 0) ::close(out_);
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  void type(const std::string& line) {
    const std::string text = line + "\r";
    EXPECT_EQ(::write(in_, text.data(), text.size()), static_cast<ssize_t>(text.size()));
  }
  // Reads what the console prints until `text` has appeared; false after 30 s.
  bool wait_for(const std::string& text) {
    const auto give_up = Clock::now() + std::chrono::seconds(30);
    while (output_.find(text, seen_) == std::string::npos) {
      if (Clock::now() > give_up) return false;
      pollfd p{out_, POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      char buffer[4096];
      const ssize_t n = ::read(out_, buffer, sizeof buffer);
      if (n <= 0) return false;
      output_.append(buffer, static_cast<std::size_t>(n));
    }
    seen_ = output_.find(text, seen_) + text.size();
    return true;
  }
  // The console's exit status; -1 when it did not exit within 30 s.
  int wait_for_exit() {
    const auto give_up = Clock::now() + std::chrono::seconds(30);
    int status = 0;
    while (Clock::now() < give_up) {
      char buffer[4096];
      pollfd p{out_, POLLIN, 0};
      if (::poll(&p, 1, 10) > 0 && ::read(out_, buffer, sizeof buffer) > 0) continue;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
    }
    return -1;
  }
  const std::string& output() const { return output_; }

 private:
  pid_t pid_ = -1;
  int in_ = -1, out_ = -1;
  std::string output_;
  std::size_t seen_ = 0;
};

TEST_F(ConsoleReconnect, TheTerminalConsoleSubscribesAgainAfterARestart) {
  start_daemon();
  ::setenv("XDG_STATE_HOME", scratch.path().c_str(), 1);  // its history file
  TerminalConsole console(std::string("TERM=dumb ") + TRUNNION_CLI + " console --socket " +
                          socket.string());
  ::unsetenv("XDG_STATE_HOME");
  ASSERT_TRUE(console.wait_for("state: ")) << console.output();
  stop_daemon();
  start_daemon();
  EXPECT_TRUE(console.wait_for("reconnected to the daemon")) << console.output();
  console.type("jobs");
  EXPECT_TRUE(console.wait_for("jobs in ")) << console.output();
  console.type("quit");
  EXPECT_EQ(console.wait_for_exit(), 0) << console.output();
}

}  // namespace
}  // namespace trunnion::host
