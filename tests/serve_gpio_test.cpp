// The profile's GPIO lines opened by `trunnion serve --simulate` on simulated chips, driven
// through the API's gpio.trip: the e-stop input puts M112 on the board's wire (the board
// says it halted), the runout sensor pauses the job, reset waits for the e-stop's release.
#include <gtest/gtest.h>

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

class ServeGpio : public ::testing::Test {
 protected:
  void SetUp() override {
    std::filesystem::create_directories(scratch.path() / "jobs" / "small");
    for (int layer = 1; layer <= 2; ++layer) {
      std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                       std::to_string(layer) + ".txt");
      std::ofstream out(scratch.path() / "jobs" / "small" / (std::to_string(layer) + ".txt"));
      std::string line;
      for (int i = 0; i < 120 && std::getline(in, line); ++i) out << line << '\n';
    }
    profile::MachineProfile profile = testing::shipped_profile("bc-table-reference");
    profile.gpio.estop = profile::GpioLine{"gpiochip0", 17, true};
    profile.gpio.filament_runout = profile::GpioLine{"gpiochip0", 18, false};
    profile.gpio.psu = profile::GpioLine{"gpiochip1", 3, false};
    DaemonOptions options = testing::simulated_daemon_options(scratch.path());
    options.chunk_lines = 8;
    options.job_scan_s = 0;
    daemon = std::make_unique<Daemon>(io, profile, options, log);
    ASSERT_TRUE(daemon->start()) << log.str();
    loop = std::thread([this] { io.run(); });
    ASSERT_TRUE(client.connect(options.socket_path, error)) << error;
    ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "idle"; })) << log.str();
  }
  void TearDown() override {
    boost::asio::post(io, [this] { daemon->stop(); });
    if (loop.joinable()) loop.join();
  }
  json call(const std::string& method, json params = json::object()) {
    std::optional<json> answer = client.call(method, params, error);
    EXPECT_TRUE(answer) << error;
    return answer.value_or(json::object());
  }
  bool wait_until(const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(call("status.query")["result"])) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }
  void print_until_lines(std::uint64_t lines) {
    ASSERT_TRUE(call("print.start", {{"job", "small"}}).contains("result"));
    ASSERT_TRUE(wait_until([&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_acknowledged"].get<std::uint64_t>() >= lines;
    }));
  }

  testing::ScratchDirectory scratch;
  boost::asio::io_context io;
  std::ostringstream log;
  std::unique_ptr<Daemon> daemon;
  std::thread loop;
  ApiClient client;
  std::string error;
};

TEST_F(ServeGpio, TheProfilesLinesAreOpened) {
  const json s = call("status.query")["result"];
  ASSERT_TRUE(s.contains("gpio")) << s.dump();
  EXPECT_EQ(s["gpio"]["lines"]["estop"], "gpiochip0 line 17 (active low)");
  EXPECT_EQ(s["gpio"]["lines"]["psu"], "gpiochip1 line 3");
  EXPECT_FALSE(s["gpio"]["estop_latched"].get<bool>());
  const json bad = call("gpio.trip", {{"input", "psu"}});
  ASSERT_TRUE(bad.contains("error"));
  EXPECT_NE(bad["error"]["message"].get<std::string>().find("not an input"), std::string::npos);
}

TEST_F(ServeGpio, AnEstopEdgePutsM112OnTheWireAndResetWaitsForItsRelease) {
  print_until_lines(20);
  ASSERT_TRUE(call("gpio.trip", {{"input", "estop"}}).contains("result"));
  // The board's own answer to M112.
  ASSERT_TRUE(wait_until([](const json& s) { return s["board_halted"].is_string(); }));
  const json s = call("status.query")["result"];
  EXPECT_EQ(s["state"], "e-stopped");
  EXPECT_NE(s["reason"].get<std::string>().find("emergency stop input"), std::string::npos)
      << s.dump();
  EXPECT_TRUE(s["gpio"]["estop_latched"].get<bool>());
  const json refused = call("reset");
  ASSERT_TRUE(refused.contains("error")) << refused.dump();
  EXPECT_NE(refused["error"]["message"].get<std::string>().find("still active"), std::string::npos);
  ASSERT_TRUE(call("gpio.trip", {{"input", "estop"}, {"active", false}}).contains("result"));
  ASSERT_TRUE(wait_until([&](const json&) { return call("reset").contains("result"); }));
  ASSERT_TRUE(wait_until([](const json& s) { return s["state"] == "idle"; }));
}

TEST_F(ServeGpio, ARunoutPausesTheJob) {
  print_until_lines(20);
  ASSERT_TRUE(call("gpio.trip", {{"input", "filament_runout"}}).contains("result"));
  ASSERT_TRUE(wait_until([](const json& s) {
    return s["state"] == "paused" && !s["job"].is_null() && s["job"]["parked"].get<bool>();
  }));
  EXPECT_NE(call("status.query")["result"]["reason"].get<std::string>().find("runout"),
            std::string::npos);
}

}  // namespace
}  // namespace trunnion::host
