// The virtual port's session on a real pty, with the daemon played by the test: what the
// host hears for the model's answers, a forwarded command, a refusal, a failure and M112.
#include "host/virtual_port_session.hpp"

#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <chrono>
#include <deque>
#include <sstream>

#include "hal/pty.hpp"
#include "job_test_support.hpp"

namespace trunnion::host {
namespace {

class VirtualPortSessionTest : public ::testing::Test {
 protected:
  VirtualPortSessionTest() {
    VirtualPortSession::Daemon d;
    d.model = [this] { return model; };
    d.submit = [this](const std::string& command, bool query,
                      VirtualPortSession::Answered answered) {
      submitted.push_back(command + (query ? " (query)" : ""));
      if (!refusal.empty()) return refusal;
      pending.push_back(std::move(answered));
      return std::string();
    };
    d.emergency_stop = [this](const std::string& reason) { stops.push_back(reason); };
    session = std::make_unique<VirtualPortSession>(io, log, std::move(d));
    std::string error;
    EXPECT_TRUE(session->open(link, error)) << error;
    host = hal::open_terminal(io, link.string());
    read_host();
  }
  ~VirtualPortSessionTest() override { session->close(); }

  void read_host() {
    host->async_read_some(buffer, [this](const boost::system::error_code& ec, std::size_t n) {
      if (ec) return;
      for (std::size_t i = 0; i < n; ++i) {
        const char c = static_cast<char>(buffer[i]);
        if (c == '\n') {
          heard.push_back(partial);
          partial.clear();
        } else {
          partial.push_back(c);
        }
      }
      read_host();
    });
  }

  void say(const std::string& line) {
    const std::string bytes = line + "\n";
    host->async_write(std::span(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()),
                      [](const boost::system::error_code&, std::size_t) {});
  }

  // The next `n` lines the host hears (the loop runs until then; 10 s is a failure).
  std::vector<std::string> hear(std::size_t n) {
    bool late = false;
    boost::asio::steady_timer deadline(io, std::chrono::seconds(10));
    deadline.async_wait([&](const boost::system::error_code& ec) {
      if (!ec) late = true;  // a cancelled wait runs later, after this frame
    });
    while (heard.size() < n && !late) io.run_one();
    deadline.cancel();
    EXPECT_GE(heard.size(), n) << "the host heard too little in 10 s";
    std::vector<std::string> out;
    while (!heard.empty() && out.size() < n) {
      out.push_back(heard.front());
      heard.pop_front();
    }
    return out;
  }

  // Until the daemon side has `n` commands.
  void await_submitted(std::size_t n) {
    bool late = false;
    boost::asio::steady_timer deadline(io, std::chrono::seconds(10));
    deadline.async_wait([&](const boost::system::error_code& ec) {
      if (!ec) late = true;  // a cancelled wait runs later, after this frame
    });
    while (submitted.size() + stops.size() < n && !late) io.run_one();
    deadline.cancel();
    ASSERT_GE(submitted.size() + stops.size(), n);
  }

  testing::ScratchDirectory scratch;
  std::filesystem::path link = scratch.path() / "ttyTRUNNION";
  boost::asio::io_context io;
  std::ostringstream log;
  VirtualBoardState model;
  std::string refusal;
  std::vector<std::string> submitted;
  std::vector<std::string> stops;
  std::vector<VirtualPortSession::Answered> pending;
  std::unique_ptr<VirtualPortSession> session;
  std::unique_ptr<hal::DescriptorStream> host;
  std::array<std::uint8_t, 256> buffer{};
  std::string partial;
  std::deque<std::string> heard;
};

TEST_F(VirtualPortSessionTest, GreetsAndAnswersFromTheModel) {
  EXPECT_EQ(hear(1), std::vector<std::string>{"start"});
  model.hotend[0] = 204.5;
  model.hotend_target[0] = 205.0;
  model.joints[0] = 12.0;
  say("M105");
  EXPECT_EQ(hear(1), std::vector<std::string>{virtual_m105(model)});
  say("M114");
  EXPECT_EQ(hear(2), (std::vector<std::string>{virtual_m114(model), "ok"}));
  EXPECT_TRUE(submitted.empty());
  EXPECT_NE(log.str().find("virtual port " + link.string()), std::string::npos) << log.str();
}

TEST_F(VirtualPortSessionTest, ForwardsACommandAndPassesTheBoardsLinesOn) {
  hear(1);
  say("G1 X5 F600");
  await_submitted(1);
  EXPECT_EQ(submitted, std::vector<std::string>{"G1 X5 F600"});
  ASSERT_EQ(pending.size(), 1u);
  pending[0]({true, "", {"echo:busy: processing", "ok"}});
  EXPECT_EQ(hear(2), (std::vector<std::string>{"echo:busy: processing", "ok"}));
  say("G1 X6");
  await_submitted(2);
  pending[1]({false, "no answer within 5 s", {}});
  EXPECT_EQ(hear(2), (std::vector<std::string>{"Error:no answer within 5 s", "ok"}));
}

TEST_F(VirtualPortSessionTest, SaysWhyTheDaemonRefusedACommand) {
  hear(1);
  refusal = "X 900 is beyond its soft limit 300";
  say("G1 X900");
  EXPECT_EQ(hear(2),
            (std::vector<std::string>{
                "Error:trunnion refused G1 X900: X 900 is beyond its soft limit 300", "ok"}));
  EXPECT_TRUE(pending.empty());
}

TEST_F(VirtualPortSessionTest, AsksTheBoardWhenTheModelDoesNotKnowThenAnswersFromIt) {
  hear(1);
  model.position_known = false;
  say("M114");
  await_submitted(1);
  EXPECT_EQ(submitted, std::vector<std::string>{"M114 (query)"});
  model.position_known = true;
  model.joints[2] = 7.25;  // what the board's answer put in the model
  pending[0]({true, "", {"X:0.00 Y:0.00 Z:7.25 E:0.00 Count X:0 Y:0 Z:0", "ok"}});
  EXPECT_EQ(hear(2), (std::vector<std::string>{virtual_m114(model), "ok"}));
}

TEST_F(VirtualPortSessionTest, EmergencyStopReachesTheDaemon) {
  hear(1);
  say("M112");
  await_submitted(1);
  EXPECT_EQ(stops, std::vector<std::string>{"M112 on the virtual port"});
  EXPECT_EQ(hear(1), std::vector<std::string>{"Error:Printer halted. kill() called!"});
  EXPECT_TRUE(submitted.empty());
}

TEST_F(VirtualPortSessionTest, CloseRemovesTheLink) {
  hear(1);
  EXPECT_TRUE(std::filesystem::is_symlink(link));
  session->close();
  EXPECT_FALSE(std::filesystem::exists(link));
}

}  // namespace
}  // namespace trunnion::host
