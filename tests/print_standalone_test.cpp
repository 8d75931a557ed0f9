// `trunnion print --profile P --port PORT JOB` without a daemon, against trunnion-simboard on
// a pty: the job prints to the end; a job that does not plan sends nothing; Ctrl-C pauses and
// parks, a second one cancels; after a kill -9, --resume continues from the journal.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "child_process.hpp"
#include "drivers/line_streamer.hpp"
#include "host/plan_command.hpp"
#include "host/print_command.hpp"
#include "job_test_support.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"
#include "serve_test_support.hpp"

namespace trunnion::host {
namespace {

using test::ChildProcess;

// The commands the board executed (its log).
using testing::board_log_commands;

std::size_t count_prefix(const std::vector<std::string>& commands, const std::string& prefix) {
  std::size_t n = 0;
  for (const std::string& c : commands) n += c.rfind(prefix, 0) == 0;
  return n;
}

class PrintStandalone : public ::testing::Test {
 protected:
  void SetUp() override {
    // The reference machine with heaters at temperature at once (the board runs on wall time).
    const std::string text = testing::reference_profile_heated_to();
    ASSERT_FALSE(text.empty());
    profile_path = scratch.write("profile.yaml", text);
    const profile::LoadResult loaded = profile::load_profile(profile_path);
    ASSERT_TRUE(loaded.profile);
    profile = *loaded.profile;
    job = scratch.path() / "jobs" / "small";
    testing::write_waypoint_layers(job, 25);
    board = std::make_unique<ChildProcess>(
        std::vector<std::string>{TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", "marlin",
                                 "--profile", profile_path.string(), "--log", board_log.string()});
    ASSERT_TRUE(test::wait_for_link(link, *board));
  }
  void TearDown() override {
    if (board) board->stop();
  }
  PrintRequest request() const {
    PrintRequest r;
    r.profile_path = profile_path;
    r.job = job;
    r.port = link.string();
    r.state_dir = scratch.path() / "state";
    r.progress_bar = false;
    return r;
  }

  testing::ScratchDirectory scratch;
  std::filesystem::path profile_path, job;
  std::filesystem::path link = scratch.path() / "board", board_log = scratch.path() / "board.log";
  profile::MachineProfile profile;
  std::unique_ptr<ChildProcess> board;
};

TEST_F(PrintStandalone, PrintsTheJobToTheEndWithProgressAndASummary) {
  std::ostringstream out, err;
  ASSERT_EQ(print_standalone(profile, request(), out, err), 0) << err.str() << out.str();
  EXPECT_NE(out.str().find("planned 2 layers"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("layer 2 of 2"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("printed small on the marlin board"), std::string::npos) << out.str();
  EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  EXPECT_GT(count_prefix(board_log_commands(board_log), "G1 "), 40u);
}

TEST_F(PrintStandalone, AJobThatDoesNotPlanSendsNothingToTheBoard) {
  std::ofstream(job / "2.txt", std::ios::app) << "1 2 nonsense\n";
  std::ostringstream out, err;
  EXPECT_EQ(print_standalone(profile, request(), out, err), 1);
  EXPECT_NE(err.str().find("nothing was sent to the board"), std::string::npos) << err.str();
  EXPECT_NE(err.str().find("2.txt:26"), std::string::npos) << err.str();
  EXPECT_TRUE(board_log_commands(board_log).empty());
}

TEST_F(PrintStandalone, CtrlCPausesAndParksThenASecondCancels) {
  std::atomic<int> interrupts{0};
  PrintRequest r = request();
  r.interrupts = &interrupts;
  std::ostringstream out, err;
  int status = -1;
  std::thread printing([&] { status = print_standalone(profile, r, out, err); });
  const auto wait_for = [&](const std::function<bool(const std::vector<std::string>&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(board_log_commands(board_log))) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  };
  ASSERT_TRUE(wait_for([](const auto& c) { return count_prefix(c, "G1 ") > 10; }));
  interrupts = 1;
  // Parked: the park's lift (G1 Z... F600 after the retraction) is executed, then nothing.
  EXPECT_TRUE(wait_for([&](const auto& c) {
    return std::any_of(c.begin(), c.end(), [](const std::string& l) {
      return l.rfind("G1 Z", 0) == 0 && l.find("F600") != std::string::npos;
    });
  }));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const std::size_t paused_at = board_log_commands(board_log).size();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(board_log_commands(board_log).size(), paused_at) << "nothing moves while paused";
  EXPECT_TRUE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  interrupts = 2;
  printing.join();
  EXPECT_EQ(status, 130) << err.str() << out.str();
  const std::vector<std::string> after = board_log_commands(board_log);
  EXPECT_EQ(count_prefix(after, "M104 S0"), 2u);
  EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  EXPECT_NE(out.str().find("Ctrl-C: pausing"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("paused and parked after line"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("Ctrl-C: cancelling"), std::string::npos) << out.str();
}

TEST_F(PrintStandalone, KillNineThenResumeContinuesFromTheJournal) {
  const auto state = scratch.path() / "state";
  {
    ChildProcess cli({TRUNNION_CLI, "print", "--profile", profile_path.string(), "--port",
                      link.string(), "--state-dir", state.string(), job.string()});
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (count_prefix(board_log_commands(board_log), "G1 ") < 15 &&
           std::chrono::steady_clock::now() < give_up) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ASSERT_GE(count_prefix(board_log_commands(board_log), "G1 "), 15u);
    cli.kill_hard();
  }
  ASSERT_TRUE(std::filesystem::exists(state / "journal.json"));
  // Without --resume the journal is not overwritten.
  std::ostringstream out, err;
  EXPECT_EQ(print_standalone(profile, request(), out, err), 1);
  EXPECT_NE(err.str().find("--resume continues it"), std::string::npos) << err.str();
  PrintRequest r = request();
  r.resume = true;
  std::ostringstream out2, err2;
  ASSERT_EQ(print_standalone(profile, r, out2, err2), 0) << err2.str() << out2.str();
  EXPECT_NE(out2.str().find("resuming"), std::string::npos) << out2.str();
  EXPECT_FALSE(std::filesystem::exists(state / "journal.json"));

  // Every planned G1 executed once (the approach's moves aside: they are not the plan's).
  PlanRequest plan;
  plan.job = job;
  plan.gcode_out = scratch.path() / "planned.gcode";
  std::ostringstream plan_out, plan_err;
  ASSERT_EQ(plan_job(profile, plan, plan_out, plan_err), 0) << plan_err.str();
  std::string planned_text;
  ASSERT_TRUE(read_text_file(plan.gcode_out, planned_text));
  std::istringstream planned(planned_text);
  const std::vector<std::string> ran = board_log_commands(board_log);
  std::map<std::string, long> planned_count, ran_count;
  for (const std::string& c : ran) ++ran_count[c];
  std::string line;
  std::size_t checked = 0;
  while (std::getline(planned, line)) {
    line = drivers::gcode_command(line);
    if (line.rfind("G1 ", 0) != 0) continue;
    ++checked;
    ++planned_count[line];
  }
  for (const auto& [command, n] : planned_count) EXPECT_EQ(ran_count[command], n) << command;
  EXPECT_GT(checked, 40u);
}

}  // namespace
}  // namespace trunnion::host
