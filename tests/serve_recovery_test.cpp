// `kill -9` and SIGTERM of `trunnion serve` while it drives trunnion-simboard on a pty (a
// separate process that survives it); a new daemon finds the journal, `resume` continues,
// and the board's log shows every planned line exactly once, in order.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "child_process.hpp"
#include "drivers/line_streamer.hpp"
#include "host/client.hpp"
#include "host/journal.hpp"
#include "host/plan_command.hpp"
#include "job_test_support.hpp"
#include "machine_profiles/line_numbers.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;
using test::ChildProcess;

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) out.push_back(line);
  return out;
}

// Commands a host repeats on purpose (mode settings) or the daemon adds (line numbering,
// position queries): not counted.
bool modal(const std::string& c) {
  return c == "G90" || c == "G91" || c == "M82" || c == "M83" || c == "G21" || c == "G94" ||
         c == "G93" || c.rfind("G92", 0) == 0 || c.rfind("M110", 0) == 0 || c == "M114" ||
         c == "M105";
}

struct Daemon {
  std::unique_ptr<ChildProcess> process;
  ApiClient client;
};

// The reference machine with heaters that are at temperature at once (the board runs on wall
// time here), a job of 2 x 60 waypoints, trunnion-simboard on a pty, and the daemon as a
// separate process that can be killed.
class ServeRecovery : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string profile_text;
    ASSERT_TRUE(read_text_file(
        std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml",
        profile_text));
    for (const std::string from : {"temperature: 205", "temperature: 215", "temperature: 150"}) {
      const auto at = profile_text.find(from);
      ASSERT_NE(at, std::string::npos) << from;
      profile_text.replace(at, from.size(), from.substr(0, from.find(':') + 1) + " 25.5");
    }
    base_profile_text = profile_text;
    profile_path = scratch.write("profile.yaml", profile_text);
    std::filesystem::create_directories(jobs);
    for (int layer = 1; layer <= 2; ++layer) {
      std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                       std::to_string(layer) + ".txt");
      std::ofstream out(jobs / (std::to_string(layer) + ".txt"));
      std::string line;
      for (int i = 0; i < 60 && std::getline(in, line); ++i) out << line << '\n';
    }
  }

  // The profile's board speaks `name` (marlin, reprapfirmware), and so does the board; the
  // heaters' targets are `temperature` (°C) instead of 25.5.
  void use_dialect(const std::string& name, const std::string& temperature = "25.5") {
    dialect = name;
    std::string text = base_profile_text;
    const std::string from = "dialect: marlin";
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos);
    text.replace(at, from.size(), "dialect: " + name);
    for (std::size_t t = text.find("temperature: 25.5"); t != std::string::npos;
         t = text.find("temperature: 25.5", t + 1)) {
      text.replace(t + 13, 4, temperature);
    }
    profile_path = scratch.write("profile.yaml", text);
  }

  // The job's commands as the daemon counts them (comments and blank lines left out).
  std::vector<std::string> planned_job_commands() {
    const profile::LoadResult loaded = profile::load_profile(profile_path);
    EXPECT_TRUE(loaded.profile);
    if (!loaded.profile) return {};
    PlanRequest request;
    request.job = jobs;
    request.gcode_out = scratch.path() / "counted.gcode";
    std::ostringstream out, err;
    EXPECT_EQ(plan_job(*loaded.profile, request, out, err), 0) << err.str();
    std::string text;
    EXPECT_TRUE(read_text_file(request.gcode_out, text));
    std::vector<std::string> commands;
    for (const std::string& line : lines_of(text)) {
      const std::string command(drivers::gcode_command(line));
      if (!command.empty()) commands.push_back(command);
    }
    return commands;
  }

  std::unique_ptr<ChildProcess> start_board(const std::filesystem::path& log) {
    auto board = std::make_unique<ChildProcess>(
        std::vector<std::string>{TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", dialect,
                                 "--profile", profile_path.string(), "--log", log.string()});
    EXPECT_TRUE(test::wait_for_link(link, *board));
    return board;
  }

  void start_daemon(Daemon& d, std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {TRUNNION_CLI,  "serve",
                                     "--profile",   profile_path.string(),
                                     "--port",      link.string(),
                                     "--socket",    socket.string(),
                                     "--state-dir", (scratch.path() / "state").string(),
                                     "--jobs-dir",  (scratch.path() / "jobs").string()};
    args.insert(args.end(), extra.begin(), extra.end());
    d.process = std::make_unique<ChildProcess>(args);
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (!d.client.connect(socket, error) && std::chrono::steady_clock::now() < give_up) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }

  bool wait_until(Daemon& d, const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < give_up) {
      std::optional<json> s = d.client.call("status.query", json::object(), error);
      if (!s) return false;
      if (pred((*s)["result"])) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }

  // The restarted daemon's `recovered` status once it is idle (null when it never gets there).
  json recovery_once_idle(Daemon& d) {
    json recovered;
    if (!wait_until(d, [&](const json& s) {
          recovered = s["recovered"];
          return s["state"] == "idle";
        })) {
      return json();
    }
    return recovered;
  }

  // Starts the job and kills the daemon (-9) once the board acknowledged at least 40 lines;
  // the number it had acknowledged then.
  std::uint64_t print_and_kill(std::vector<std::string> extra) {
    std::uint64_t killed_after = 0;
    Daemon first;
    start_daemon(first, std::move(extra));
    EXPECT_TRUE(wait_until(first, [](const json& s) { return s["state"] == "idle"; })) << error;
    const std::optional<json> started = first.client.call("print.start", {{"job", "small"}}, error);
    EXPECT_TRUE(started && started->contains("result")) << error;
    EXPECT_TRUE(wait_until(first, [&](const json& s) {
      if (s["job"].is_null()) return false;
      killed_after = s["job"]["lines_acknowledged"].get<std::uint64_t>();
      return killed_after >= 40;
    })) << error;
    first.process->kill_hard();
    EXPECT_TRUE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
    return killed_after;
  }

  // Starts the job on `d` and waits until the board acknowledged at least 40 lines.
  void print_until_40_lines(Daemon& d) {
    ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "idle"; })) << error;
    const std::optional<json> started = d.client.call("print.start", {{"job", "small"}}, error);
    ASSERT_TRUE(started && started->contains("result")) << error;
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_acknowledged"].get<std::uint64_t>() >= 40;
    })) << error;
  }

  // A restarted daemon resumes the journal's job and runs it to the end.
  void resume_to_done(Daemon& d, std::uint64_t expected_after) {
    const json recovered = recovery_once_idle(d);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    EXPECT_EQ(recovered["resumes_after_line"].get<std::uint64_t>(), expected_after);
    const std::optional<json> resumed = d.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    EXPECT_TRUE((*resumed)["result"].value("was_paused", false)) << resumed->dump();
    json last;
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      last = s;
      return s["state"] == "done" || s["state"] == "error";
    })) << error;
    EXPECT_EQ(last["state"], "done") << last.dump();
    EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  }

  // Every command the board's log shows it ran, in order.
  static std::vector<std::string> logged_commands(const std::filesystem::path& log) {
    std::vector<std::string> out;
    std::string text;
    if (!read_text_file(log, text)) return out;
    for (const std::string& entry : lines_of(text)) {
      std::istringstream fields(entry);
      std::string time, number, command;
      std::getline(fields, time, '\t');
      std::getline(fields, number, '\t');
      std::getline(fields, command, '\t');
      out.push_back(command);
    }
    return out;
  }

  // Every planned command in the boards' logs exactly once, in order (the recovery's own
  // commands are told apart by word order or are modal).
  void expect_every_line_once(const std::vector<std::filesystem::path>& logs) {
    const profile::LoadResult loaded = profile::load_profile(profile_path);
    ASSERT_TRUE(loaded.profile);
    PlanRequest request;
    request.job = jobs;
    request.gcode_out = scratch.path() / "planned.gcode";
    std::ostringstream out, err;
    ASSERT_EQ(plan_job(*loaded.profile, request, out, err), 0) << err.str();
    std::string planned_text;
    ASSERT_TRUE(read_text_file(request.gcode_out, planned_text));
    std::vector<std::string> planned;
    for (std::string line : lines_of(planned_text)) {
      line = drivers::gcode_command(line);
      if (!line.empty() && !modal(line)) planned.push_back(line);
    }
    std::vector<std::string> executed;
    for (const std::filesystem::path& log : logs) {
      std::string log_text;
      ASSERT_TRUE(read_text_file(log, log_text));
      for (const std::string& entry : lines_of(log_text)) {
        std::istringstream fields(entry);
        std::string time, number, command;
        std::getline(fields, time, '\t');
        std::getline(fields, number, '\t');
        std::getline(fields, command, '\t');
        if (!modal(command)) executed.push_back(command);
      }
    }
    ASSERT_GT(planned.size(), 100u);
    std::map<std::string, int> planned_count, executed_count;
    for (const std::string& c : planned) ++planned_count[c];
    for (const std::string& c : executed) ++executed_count[c];
    for (const auto& [command, n] : planned_count) {
      EXPECT_EQ(executed_count[command], n) << command;
    }
    // In order: the plan is a subsequence of the logs.
    std::size_t next = 0;
    for (const std::string& c : executed) {
      if (next < planned.size() && c == planned[next]) ++next;
    }
    EXPECT_EQ(next, planned.size());
  }

  testing::ScratchDirectory scratch;
  std::string base_profile_text;
  std::string dialect = "marlin";
  std::filesystem::path profile_path;
  const std::filesystem::path jobs = scratch.path() / "jobs" / "small";
  const std::filesystem::path link = scratch.path() / "board";
  const std::filesystem::path socket = scratch.path() / "trunnion.sock";
  std::string error;
};

// The board resets too (as a Marlin board does when the new daemon opens its port): it ran
// what it had received, then forgot position, modes and heaters. The daemon sees it, makes
// the operator home, and resumes after the journal's write-ahead bound with the full
// approach; across both boards' logs every planned line ran once. Batches of the default 32
// lines: the bound follows each line number as it is written, not the batch.
TEST_F(ServeRecovery, BoardResetTooHomeThenResume) {
  const auto first_log = scratch.path() / "board1.log";
  const auto second_log = scratch.path() / "board2.log";
  std::unique_ptr<ChildProcess> board = start_board(first_log);
  print_and_kill({});
  // The board drains what it received, then reboots: a new board on the same link.
  std::uintmax_t size = 0;
  for (int stable = 0; stable < 10;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const std::uintmax_t now = std::filesystem::file_size(first_log);
    stable = now == size ? stable + 1 : 0;
    size = now;
  }
  board->stop();
  board = start_board(second_log);
  {
    Daemon second;
    start_daemon(second);
    const json recovered = recovery_once_idle(second);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_TRUE(recovered["position_lost"].get<bool>()) << recovered.dump();
    EXPECT_TRUE(recovered["needs_homing"].get<bool>()) << recovered.dump();
    const std::optional<json> refused = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(refused && refused->contains("error")) << error;
    EXPECT_NE((*refused)["error"]["message"].get<std::string>().find("home it first"),
              std::string::npos)
        << refused->dump();
    const std::optional<json> homed = second.client.call("home", {{"axes", "XYZBC"}}, error);
    ASSERT_TRUE(homed && homed->contains("result")) << error << (homed ? homed->dump() : "");
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    EXPECT_TRUE((*resumed)["result"]["board_reset"].get<bool>());
    ASSERT_TRUE(wait_until(second, [](const json& s) { return s["state"] == "done"; })) << error;
    second.process->stop();
  }
  board->stop();
  // The reheat and the approach reached the new board.
  std::string second_text;
  ASSERT_TRUE(read_text_file(second_log, second_text));
  EXPECT_NE(second_text.find("M109 T0 S25.5"), std::string::npos);
  EXPECT_NE(second_text.find("G28 X Y Z B C"), std::string::npos);
  expect_every_line_once({first_log, second_log});
}

}  // namespace
}  // namespace trunnion::host

namespace trunnion::host {
namespace {

// The kill -9 / SIGTERM matrix over the line-protocol dialects: every planned line ran once
// on the board, in order (grblHAL's row: ServeRecoveryGrbl below).
// Slow: each runs the job on a board in wall time, 10 to 15 s (names short: the socket's path
// holds them and a unix socket's path has at most 107 bytes).
class ServeRecoveryMatrix : public ServeRecovery,
                            public ::testing::WithParamInterface<std::string> {
 protected:
  void SetUp() override {
    ServeRecovery::SetUp();
    use_dialect(GetParam());
  }
};

// kill -9 mid-print. The journal is synced only when the job starts (its write-ahead copy,
// not synced, follows each line sent): the board may have lines past the journal's
// acknowledged count, and the restarted daemon finds them from the board's M114.
TEST_P(ServeRecoveryMatrix, KillNinePrintingResume) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  const std::uint64_t killed_after = print_and_kill({"--journal-interval", "600"});
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    const json recovered = recovery_once_idle(second);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    // At most what the board had acknowledged: the rest is found from the board's M114.
    EXPECT_LE(recovered["resumes_after_line"].get<std::uint64_t>(), killed_after);
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result")) << error;
    json last;
    ASSERT_TRUE(wait_until(second, [&](const json& s) {
      last = s;
      return s["state"] == "done" || s["state"] == "error";
    })) << error;
    EXPECT_EQ(last["state"], "done") << last.dump();
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

// Paused and parked, then kill -9: the board ran exactly the acknowledged lines and stands
// parked, off the job's path. The restarted daemon continues after them, the approach
// (reheat, lift, over, descend, prime) bringing the head back.
TEST_P(ServeRecoveryMatrix, KillNineParkedResume) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  std::uint64_t paused_after = 0;
  {
    Daemon first;
    start_daemon(first);
    print_until_40_lines(first);
    const std::optional<json> paused =
        first.client.call("print.pause", {{"reason", "test"}}, error);
    ASSERT_TRUE(paused && paused->contains("result")) << error;
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      if (s["job"].is_null() || !s["job"]["parked"].get<bool>()) return false;
      paused_after = s["job"]["lines_acknowledged"].get<std::uint64_t>();
      return true;
    })) << error;
    first.process->kill_hard();
  }
  {
    Daemon second;
    start_daemon(second);
    resume_to_done(second, paused_after);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
  const std::vector<std::string> logged = logged_commands(board_log);
  EXPECT_NE(std::find(logged.begin(), logged.end(), "M109 T0 S25.5"), logged.end());
}

// SIGTERM mid-print: the daemon pauses, parks, turns the heaters off
// (board.shutdown_heaters: off), syncs the journal and exits; a new daemon resumes it.
TEST_P(ServeRecoveryMatrix, SigtermParksCoolsResumes) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  {
    Daemon first;
    start_daemon(first);
    print_until_40_lines(first);
    EXPECT_EQ(first.process->stop(), 0);
  }
  std::string journal_text;
  ASSERT_TRUE(read_text_file(scratch.path() / "state" / "journal.json", journal_text));
  std::string journal_error;
  const std::optional<JobJournal> journal = decode_journal(journal_text, journal_error);
  ASSERT_TRUE(journal) << journal_error;
  EXPECT_EQ(journal->state, "paused");
  EXPECT_EQ(journal->lines_sent, journal->lines_acknowledged);
  EXPECT_EQ(journal->targets[0], 25.5);  // kept for the resume's reheat
  // After the job's last line before the stop: the park (retract, lift), then heaters off.
  const std::vector<std::string> logged = logged_commands(board_log);
  const auto off = std::find(logged.begin(), logged.end(), "M104 T0 S0");
  ASSERT_NE(off, logged.end());
  EXPECT_NE(std::find(off, logged.end(), "M140 S0"), logged.end());
  EXPECT_NE(std::find(logged.begin(), off, "G1 E-1 F2400"), off);
  {
    Daemon second;
    start_daemon(second);
    resume_to_done(second, journal->lines_acknowledged);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

// kill -9 in the job's first batch, which holds its homing and its first M109 (2.7 s from
// ambient to 26.2 °C): none of it acknowledged. The board finishes what it received; the
// restarted daemon finds it from its M114, or, when that position matches no line up to the
// journal's write-ahead bound, stops and says so (never skips to the end).
TEST_P(ServeRecoveryMatrix, KillNineHeatingResume) {
  use_dialect(GetParam(), "26.2");
  const std::vector<std::string> commands = planned_job_commands();
  const auto m109 = std::find_if(commands.begin(), commands.end(),
                                 [](const std::string& c) { return c.rfind("M109", 0) == 0; });
  ASSERT_NE(m109, commands.end());
  const auto heat_line = static_cast<std::uint64_t>(m109 - commands.begin()) + 1;
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  {
    Daemon first;
    start_daemon(first, {"--journal-interval", "600"});
    ASSERT_TRUE(wait_until(first, [](const json& s) { return s["state"] == "idle"; })) << error;
    const std::optional<json> started = first.client.call("print.start", {{"job", "small"}}, error);
    ASSERT_TRUE(started && started->contains("result")) << error;
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_sent"].get<std::uint64_t>() >= heat_line &&
             s["job"]["lines_acknowledged"].get<std::uint64_t>() < heat_line;
    })) << error;
    first.process->kill_hard();
  }
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    const json recovered = recovery_once_idle(second);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result")) << error;
    json last;
    ASSERT_TRUE(wait_until(second, [&](const json& s) {
      last = s;
      return s["state"] == "done" || s["state"] == "error";
    })) << error;
    second.process->stop();
    if (last["state"] == "error") {
      // The board's position matched no line up to the write-ahead bound: stopped, saying so.
      EXPECT_NE(last["reason"].get<std::string>().find("matches no line of the job between"),
                std::string::npos)
          << last.dump();
      return;
    }
    EXPECT_EQ(last["state"], "done") << last.dump();
  }
  board->stop();
  expect_every_line_once({board_log});
}

INSTANTIATE_TEST_SUITE_P(Dialect, ServeRecoveryMatrix,
                         ::testing::Values("marlin", "reprapfirmware"),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           return info.param;
                         });

// The matrix's grblHAL row: trunnion-simboard --dialect grblhal, the daemon streaming with
// grbl's character counting. Its board has no heaters, so no heating state and no heater
// lines; the park retracts the extruder's axis (U). Every planned line ran once, in order.
class ServeRecoveryGrbl : public ServeRecovery {
 protected:
  void SetUp() override {
    ServeRecovery::SetUp();
    use_dialect("grblhal");
  }
};

TEST_F(ServeRecoveryGrbl, KillNinePrintingResume) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  const std::uint64_t killed_after = print_and_kill({"--journal-interval", "600"});
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    const json recovered = recovery_once_idle(second);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    EXPECT_LE(recovered["resumes_after_line"].get<std::uint64_t>(), killed_after);
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result")) << error;
    json last;
    ASSERT_TRUE(wait_until(second, [&](const json& s) {
      last = s;
      return s["state"] == "done" || s["state"] == "error";
    })) << error;
    EXPECT_EQ(last["state"], "done") << last.dump();
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

TEST_F(ServeRecoveryGrbl, KillNineParkedResume) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  std::uint64_t paused_after = 0;
  {
    Daemon first;
    start_daemon(first);
    print_until_40_lines(first);
    ASSERT_TRUE(first.client.call("print.pause", {{"reason", "test"}}, error)) << error;
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      if (s["job"].is_null() || !s["job"]["parked"].get<bool>()) return false;
      paused_after = s["job"]["lines_acknowledged"].get<std::uint64_t>();
      return true;
    })) << error;
    first.process->kill_hard();
  }
  {
    Daemon second;
    start_daemon(second);
    resume_to_done(second, paused_after);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
  const std::vector<std::string> logged = logged_commands(board_log);
  EXPECT_EQ(std::find_if(logged.begin(), logged.end(),
                         [](const std::string& c) { return c.rfind("M10", 0) == 0; }),
            logged.end());
}

TEST_F(ServeRecoveryGrbl, SigtermParksResumes) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  {
    Daemon first;
    start_daemon(first);
    print_until_40_lines(first);
    EXPECT_EQ(first.process->stop(), 0);
  }
  std::string journal_text;
  ASSERT_TRUE(read_text_file(scratch.path() / "state" / "journal.json", journal_text));
  std::string journal_error;
  const std::optional<JobJournal> journal = decode_journal(journal_text, journal_error);
  ASSERT_TRUE(journal) << journal_error;
  EXPECT_EQ(journal->state, "paused");
  EXPECT_EQ(journal->lines_sent, journal->lines_acknowledged);
  // The park after the job's last line: the extruder axis back by 1 mm, then Z lifted.
  const std::vector<std::string> logged = logged_commands(board_log);
  const auto retract = std::find_if(logged.rbegin(), logged.rend(), [](const std::string& c) {
    return c.rfind("G1 U", 0) == 0 && c.find("F2400") != std::string::npos;
  });
  ASSERT_NE(retract, logged.rend());
  ASSERT_NE(retract, logged.rbegin());
  EXPECT_EQ(std::prev(retract)->rfind("G1 Z", 0), 0u) << *std::prev(retract);
  {
    Daemon second;
    start_daemon(second);
    resume_to_done(second, journal->lines_acknowledged);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

// The grbl board was replaced while the daemon was dead (a power cycle): the new one stands at
// its power-on origin, so the daemon makes the operator home ($H) and resumes after the
// write-ahead bound with the full approach; both boards' logs hold every line once.
TEST_F(ServeRecoveryGrbl, BoardResetTooHomeThenResume) {
  const auto first_log = scratch.path() / "board1.log";
  const auto second_log = scratch.path() / "board2.log";
  std::unique_ptr<ChildProcess> board = start_board(first_log);
  print_and_kill({});
  std::uintmax_t size = 0;
  for (int stable = 0; stable < 10;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const std::uintmax_t now = std::filesystem::file_size(first_log);
    stable = now == size ? stable + 1 : 0;
    size = now;
  }
  board->stop();
  board = start_board(second_log);
  {
    Daemon second;
    start_daemon(second);
    const json recovered = recovery_once_idle(second);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_TRUE(recovered["position_lost"].get<bool>()) << recovered.dump();
    EXPECT_TRUE(recovered["needs_homing"].get<bool>()) << recovered.dump();
    const std::optional<json> refused = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(refused && refused->contains("error")) << error;
    const std::optional<json> homed = second.client.call("home", json::object(), error);
    ASSERT_TRUE(homed && homed->contains("result")) << error << (homed ? homed->dump() : "");
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    EXPECT_TRUE((*resumed)["result"]["board_reset"].get<bool>());
    json last;
    ASSERT_TRUE(wait_until(second, [&](const json& s) {
      last = s;
      return s["state"] == "done" || s["state"] == "error";
    })) << error;
    EXPECT_EQ(last["state"], "done") << last.dump();
    second.process->stop();
  }
  board->stop();
  const std::vector<std::string> logged = logged_commands(second_log);
  EXPECT_NE(std::find(logged.begin(), logged.end(), "$H"), logged.end());
  expect_every_line_once({first_log, second_log});
}

// The board's port goes away (the board process ends): disconnected. `estop` then says no
// board got the M112; once the board is back, `connect` leaves disconnected.
TEST_F(ServeRecovery, DisconnectedIsLeftByConnectAndEstopSaysNothingWasSent) {
  const auto board_log = scratch.path() / "board.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  Daemon d;
  start_daemon(d);
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "idle"; })) << error;
  board->stop();
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "disconnected"; })) << error;
  board = start_board(board_log);
  const std::optional<json> connected = d.client.call("connect", json::object(), error);
  ASSERT_TRUE(connected && connected->contains("result")) << error << connected->dump();
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "idle"; })) << error;
  board->stop();
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "disconnected"; })) << error;
  const std::optional<json> stopped = d.client.call("emergency_stop", json::object(), error);
  ASSERT_TRUE(stopped) << error;
  ASSERT_TRUE(stopped->contains("error")) << stopped->dump();
  EXPECT_NE((*stopped)["error"]["message"].get<std::string>().find("no M112 reached"),
            std::string::npos)
      << stopped->dump();
  d.process->stop();
}

// The link goes away mid-print: the job becomes a recovered one, resumable once the board is
// back (here a new board: it must be homed first).
TEST_F(ServeRecovery, ALinkLostMidPrintLeavesAResumableJob) {
  std::unique_ptr<ChildProcess> board = start_board(scratch.path() / "board1.log");
  Daemon d;
  start_daemon(d);
  print_until_40_lines(d);
  board->stop();
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "disconnected"; })) << error;
  const json lost = d.client.call("status.query", json::object(), error).value_or(json());
  ASSERT_TRUE(lost["result"]["recovered"].is_object()) << lost.dump();
  EXPECT_TRUE(lost["result"]["job"].is_null());
  board = start_board(scratch.path() / "board2.log");
  ASSERT_TRUE(d.client.call("connect", json::object(), error)) << error;
  json recovered;
  ASSERT_TRUE(wait_until(d, [&](const json& s) {
    recovered = s["recovered"];
    return s["state"] == "idle";
  })) << error;
  ASSERT_TRUE(recovered.is_object());
  EXPECT_TRUE(recovered["needs_homing"].get<bool>()) << recovered.dump();
  const std::optional<json> refused = d.client.call("print.resume", json::object(), error);
  ASSERT_TRUE(refused && refused->contains("error")) << error;
  EXPECT_NE((*refused)["error"]["message"].get<std::string>().find("home it first"),
            std::string::npos)
      << refused->dump();
  d.process->stop();
}

}  // namespace
}  // namespace trunnion::host
