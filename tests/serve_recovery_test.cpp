// `kill -9` and SIGTERM of `trunnion serve` while it drives trunnion-simboard on a pty (a
// separate process that survives it), and the board's own faults (a reset, a lost link)
// under a running daemon: `resume` continues, and the board's log shows every planned line
// exactly once, in order, or the job stopped saying why.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>
#include <tuple>

#include "child_process.hpp"
#include "drivers/line_streamer.hpp"
#include "host/client.hpp"
#include "host/journal.hpp"
#include "host/plan_command.hpp"
#include "job_test_support.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"
#include "serve_test_support.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;
using test::ChildProcess;
using testing::board_log_commands;

// Commands a host repeats on purpose (mode settings) or the daemon adds (line numbering,
// position queries): not counted.
bool modal(const std::string& c) {
  return c == "G90" || c == "G91" || c == "M82" || c == "M83" || c == "G21" || c == "G94" ||
         c == "G93" || c.rfind("G92", 0) == 0 || c.rfind("M110", 0) == 0 || c == "M114" ||
         c == "M105";
}

bool starts_with(const std::string& text, const std::string& prefix) {
  return text.rfind(prefix, 0) == 0;
}

struct Daemon {
  std::unique_ptr<ChildProcess> process;
  ApiClient client;
};

// The reference machine with heaters that are at temperature at once (the board runs on wall
// time here), a job of 2 x 60 waypoints whose second layer is printed by the support
// extruder (one tool change: retract, lift, T0 off, T1, its M109, travel, descend, prime),
// trunnion-simboard on a pty, and the daemon as a separate process that can be killed.
class ServeRecovery : public ::testing::Test {
 protected:
  void SetUp() override {
    use_dialect("marlin");
    testing::write_waypoint_layers(jobs, 60);
    std::ofstream(jobs / "job.yaml") << "format: trunnion-job\nversion: 1\nname: small\n"
                                        "layers:\n  - file: 1.txt\n"
                                        "  - { file: 2.txt, tool: support }\n";
  }

  // The profile's board speaks `name` (marlin, reprapfirmware), and so does the board; the
  // model and support hotends heat to `model_c` and `support_c` (°C; the simulated board
  // takes 15 s · ln(ΔT / 1 °C) above ambient's 25 °C, none below 26 °C).
  void use_dialect(const std::string& name, const std::string& model_c = "25.5",
                   const std::string& support_c = "25.8") {
    dialect = name;
    std::string text = testing::reference_profile_heated_to(model_c, support_c, "25.2");
    const std::string from = "dialect: marlin";
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos);
    text.replace(at, from.size(), "dialect: " + name);
    profile_path = scratch.write("profile.yaml", text);
  }

  // The job's commands as the daemon counts them (comments and blank lines left out).
  std::vector<std::string> planned_commands() {
    const profile::LoadResult loaded = profile::load_profile(profile_path);
    EXPECT_TRUE(loaded.profile);
    if (!loaded.profile) return {};
    PlanRequest request;
    request.job = jobs;
    request.gcode_out = scratch.path() / "planned.gcode";
    std::ostringstream out, err;
    EXPECT_EQ(plan_job(*loaded.profile, request, out, err), 0) << err.str();
    std::string text;
    EXPECT_TRUE(read_text_file(request.gcode_out, text));
    std::vector<std::string> commands;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);) {
      const std::string command(drivers::gcode_command(line));
      if (!command.empty()) commands.push_back(command);
    }
    return commands;
  }

  std::unique_ptr<ChildProcess> start_board(const std::filesystem::path& log,
                                            const std::string& faults = "") {
    std::vector<std::string> args = {TRUNNION_SIMBOARD,     "--pty", link.string(),
                                     "--dialect",           dialect, "--profile",
                                     profile_path.string(), "--log", log.string()};
    if (!faults.empty()) args.insert(args.end(), {"--faults", faults});
    auto board = std::make_unique<ChildProcess>(args);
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

  // The daemon's status once the job ended (done or error); null when it never does.
  json status_at_end(Daemon& d) {
    json last;
    if (!wait_until(d, [&](const json& s) {
          last = s;
          return s["state"] == "done" || s["state"] == "error";
        })) {
      return json();
    }
    return last;
  }

  // Waits until the board's log (the commands it executed) satisfies `pred`.
  bool wait_for_board(const std::filesystem::path& log,
                      const std::function<bool(const std::vector<std::string>&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < give_up) {
      if (pred(board_log_commands(log))) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
  }

  // Waits until the board's log has stopped growing: a board the host left ran what it had.
  static void wait_for_board_drained(const std::filesystem::path& log) {
    std::uintmax_t size = 0;
    for (int stable = 0; stable < 10;) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      const std::uintmax_t now = std::filesystem::file_size(log);
      stable = now == size ? stable + 1 : 0;
      size = now;
    }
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

  // Starts the job on `d` and waits until the board acknowledged at least 40 lines.
  void print_until_40_lines(Daemon& d) {
    start_job(d);
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_acknowledged"].get<std::uint64_t>() >= 40;
    })) << error;
  }

  void start_job(Daemon& d) {
    ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "idle"; })) << error;
    const std::optional<json> started = d.client.call("print.start", {{"job", "small"}}, error);
    ASSERT_TRUE(started && started->contains("result")) << error;
  }

  // A job started on a daemon that is killed (-9) once the board's log satisfies `pred`.
  void print_and_kill_when(const std::filesystem::path& board_log,
                           const std::function<bool(const std::vector<std::string>&)>& pred) {
    Daemon first;
    start_daemon(first, {"--journal-interval", "600"});
    start_job(first);
    ASSERT_TRUE(wait_for_board(board_log, pred));
    first.process->kill_hard();
    EXPECT_TRUE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  }

  // A restarted daemon resumes the job it found, which ends done (true) or stops saying
  // that the board's position matches no line it could have run (false). With
  // `origin_is_reset`, a board still at its power-on origin after lines went to it (none had
  // moved it yet) is taken as one that reset: homed first.
  bool resume_after_kill(Daemon& d, bool origin_is_reset = false) {
    const json recovered = recovery_once_idle(d);
    EXPECT_TRUE(recovered.is_object()) << error;
    if (!recovered.is_object()) return false;
    if (origin_is_reset && recovered["position_lost"].get<bool>()) {
      home_then_resume(d);
      return !::testing::Test::HasFailure();
    }
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    const std::optional<json> resumed = d.client.call("print.resume", json::object(), error);
    EXPECT_TRUE(resumed && resumed->contains("result")) << error;
    const json last = status_at_end(d);
    if (!last.is_object()) return false;
    if (last["state"] == "error") {
      EXPECT_NE(last["reason"].get<std::string>().find("matches no line of the job between"),
                std::string::npos)
          << last.dump();
      return false;
    }
    EXPECT_EQ(last["state"], "done") << last.dump();
    return true;
  }

  // A restarted daemon resumes the journal's paused job and runs it to the end.
  void resume_paused_to_done(Daemon& d, std::uint64_t expected_after) {
    const json recovered = recovery_once_idle(d);
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_FALSE(recovered["position_lost"].get<bool>());
    EXPECT_EQ(recovered["resumes_after_line"].get<std::uint64_t>(), expected_after);
    const std::optional<json> resumed = d.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    EXPECT_TRUE((*resumed)["result"].value("was_paused", false)) << resumed->dump();
    EXPECT_EQ(status_at_end(d)["state"], "done");
    EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
  }

  // A board that reset: the recovered job needs homing, resume is refused until then, and
  // after `home` it runs to the end with the full approach.
  void home_then_resume(Daemon& d) {
    json recovered;
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      recovered = s["recovered"];
      return s["state"] == "idle";
    })) << error;
    ASSERT_TRUE(recovered.is_object()) << error;
    EXPECT_TRUE(recovered["position_lost"].get<bool>()) << recovered.dump();
    EXPECT_TRUE(recovered["needs_homing"].get<bool>()) << recovered.dump();
    const std::optional<json> refused = d.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(refused && refused->contains("error")) << error;
    EXPECT_NE((*refused)["error"]["message"].get<std::string>().find("home it first"),
              std::string::npos)
        << refused->dump();
    const std::optional<json> homed = d.client.call("home", {{"axes", "XYZBC"}}, error);
    ASSERT_TRUE(homed && homed->contains("result")) << error << (homed ? homed->dump() : "");
    const std::optional<json> resumed = d.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    EXPECT_TRUE((*resumed)["result"]["board_reset"].get<bool>());
    EXPECT_EQ(status_at_end(d)["state"], "done");
  }

  // Every planned command in the boards' logs exactly once, in order (the recovery's own
  // commands are told apart by word order or are modal; its tool select after a board reset
  // follows its G21, which no planned one does).
  void expect_every_line_once(const std::vector<std::filesystem::path>& logs) {
    std::vector<std::string> planned;
    for (const std::string& c : planned_commands()) {
      if (!modal(c)) planned.push_back(c);
    }
    std::vector<std::string> executed;
    for (const std::filesystem::path& log : logs) {
      std::string before;
      for (const std::string& c : board_log_commands(log)) {
        const bool approach_tool = before == "G21" && starts_with(c, "T");
        if (!modal(c) && !approach_tool) executed.push_back(c);
        before = c;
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

  // The journal the daemon left in its state directory.
  JobJournal journal_on_disk() {
    std::string text, journal_error;
    EXPECT_TRUE(read_text_file(scratch.path() / "state" / "journal.json", text));
    const std::optional<JobJournal> journal = decode_journal(text, journal_error);
    EXPECT_TRUE(journal) << journal_error;
    return journal.value_or(JobJournal{});
  }

  // Each hotend the journal has a target for was heated again by the resume's approach (its
  // M109 in the approach's word order), and only those.
  void expect_reheated_to(const JobJournal& journal) {
    const std::vector<std::string> logged = board_log_commands(board_log);
    EXPECT_GT(std::max(journal.targets[0], journal.targets[1]), 0.0);
    for (int t = 0; t < 2; ++t) {
      const double target = journal.targets[static_cast<std::size_t>(t)];
      const bool reheated = std::any_of(logged.begin(), logged.end(), [&](const std::string& c) {
        return starts_with(c, "M109 T" + std::to_string(t) + " S");
      });
      EXPECT_EQ(reheated, target > 0) << "T" << t << " at " << target;
      if (target > 0) {
        std::ostringstream expected;
        expected << "M109 T" << t << " S" << target;
        EXPECT_TRUE(has(logged, expected.str())) << expected.str();
      }
    }
  }

  static bool has(const std::vector<std::string>& commands, const std::string& c) {
    return std::find(commands.begin(), commands.end(), c) != commands.end();
  }

  testing::ScratchDirectory scratch;
  std::string dialect = "marlin";
  std::filesystem::path profile_path;
  const std::filesystem::path jobs = scratch.path() / "jobs" / "small";
  const std::filesystem::path link = scratch.path() / "board";
  const std::filesystem::path socket = scratch.path() / "trunnion.sock";
  const std::filesystem::path board_log = scratch.path() / "board.log";
  std::string error;
};

// The board's port goes away (the board process ends): disconnected. `estop` then says no
// board got the M112; once the board is back, `connect` leaves disconnected.
TEST_F(ServeRecovery, DisconnectedIsLeftByConnectAndEstopSaysNothingWasSent) {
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

// The kill -9 / SIGTERM matrix: every state the daemon can be stopped in, or the board can
// fail in, on every dialect the daemon drives; each ends with every planned line run once on
// the board, in order, or with the job stopped and a reason. One entry of kDialects is one
// more dialect, one row of kMoments one more state. Slow (ctest label `slow`): each runs the job on
// a board in wall time.
class ServeRecoveryMatrix;

// A state the daemon is stopped in or the board fails in, and the case that runs it.
struct MomentRow {
  const char* name;  // short: the socket's path holds it, at most 107 bytes
  void (ServeRecoveryMatrix::*run)();
};

void PrintTo(const MomentRow& row, std::ostream* out) {
  *out << row.name;
}

const std::string kDialects[] = {"marlin", "reprapfirmware"};

class ServeRecoveryMatrix
    : public ServeRecovery,
      public ::testing::WithParamInterface<std::tuple<MomentRow, std::string>> {
 protected:
  void SetUp() override {
    ServeRecovery::SetUp();
    use_dialect(std::get<1>(GetParam()));
  }

 public:
  // Each case, one per row of kMoments.
  void kill_while_printing();
  void kill_in_first_heating();
  void kill_in_later_heating();
  void kill_while_parked();
  void sigterm_while_printing();
  void kill_after_tool_change();
  void kill_in_travel();
  void board_resets_mid_job();
  void killed_then_board_reset();
  void link_lost_mid_job();
};

// The journal is synced only when the job starts (its write-ahead copy, not synced, follows
// each line sent): the board may have lines past the journal's acknowledged count, and the
// restarted daemon finds them from the board's M114.
void ServeRecoveryMatrix::kill_while_printing() {
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  std::uint64_t killed_after = 0;
  {
    Daemon first;
    start_daemon(first, {"--journal-interval", "600"});
    start_job(first);
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      if (s["job"].is_null()) return false;
      killed_after = s["job"]["lines_acknowledged"].get<std::uint64_t>();
      return killed_after >= 40;
    })) << error;
    first.process->kill_hard();
  }
  Daemon second;
  start_daemon(second, {"--journal-interval", "600"});
  const json recovered = recovery_once_idle(second);
  ASSERT_TRUE(recovered.is_object()) << error;
  // At most what the board had acknowledged: the rest is found from the board's M114.
  EXPECT_LE(recovered["resumes_after_line"].get<std::uint64_t>(), killed_after);
  ASSERT_TRUE(resume_after_kill(second));
  second.process->stop();
  board->stop();
  expect_every_line_once({board_log});
}

// The job's first batch holds its homing and its first M109 (2.7 s from ambient to
// 26.2 °C): none of it acknowledged at the kill. The board finishes what it received; the
// restarted daemon finds it from its M114, or, when that position matches no line up to the
// journal's write-ahead bound, stops and says so (never skips to the end).
void ServeRecoveryMatrix::kill_in_first_heating() {
  use_dialect(std::get<1>(GetParam()), "26.2");
  const std::vector<std::string> commands = planned_commands();
  const auto m109 = std::find_if(commands.begin(), commands.end(),
                                 [](const std::string& c) { return starts_with(c, "M109"); });
  ASSERT_NE(m109, commands.end());
  const auto heat_line = static_cast<std::uint64_t>(m109 - commands.begin()) + 1;
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  {
    Daemon first;
    start_daemon(first, {"--journal-interval", "600"});
    start_job(first);
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_sent"].get<std::uint64_t>() >= heat_line &&
             s["job"]["lines_acknowledged"].get<std::uint64_t>() < heat_line;
    })) << error;
    first.process->kill_hard();
  }
  Daemon second;
  start_daemon(second, {"--journal-interval", "600"});
  const bool done = resume_after_kill(second, /*origin_is_reset=*/true);
  second.process->stop();
  board->stop();
  if (done) expect_every_line_once({board_log});
}

// The support hotend takes 2.7 s to its 26.2 °C: the board took T1 and waits in its M109
// when the daemon is killed, the job's later lines in its buffer. It finishes them; the
// restarted daemon continues after them, T1 still the tool.
void ServeRecoveryMatrix::kill_in_later_heating() {
  use_dialect(std::get<1>(GetParam()), "25.5", "26.2");
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  print_and_kill_when(
      board_log, [](const std::vector<std::string>& c) { return !c.empty() && c.back() == "T1"; });
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    EXPECT_TRUE(resume_after_kill(second));
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

// Paused and parked, then kill -9: the board ran exactly the acknowledged lines and stands
// parked, off the job's path. The restarted daemon continues after them, the approach
// (reheat, lift, over, descend, prime) bringing the head back.
void ServeRecoveryMatrix::kill_while_parked() {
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
  const JobJournal journal = journal_on_disk();
  {
    Daemon second;
    start_daemon(second);
    resume_paused_to_done(second, paused_after);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
  expect_reheated_to(journal);
}

// SIGTERM mid-print: the daemon pauses, parks, turns the heaters off
// (board.shutdown_heaters: off), syncs the journal and exits; a new daemon resumes it.
void ServeRecoveryMatrix::sigterm_while_printing() {
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  {
    Daemon first;
    start_daemon(first);
    print_until_40_lines(first);
    EXPECT_EQ(first.process->stop(), 0);
  }
  const JobJournal journal = journal_on_disk();
  EXPECT_EQ(journal.state, "paused");
  EXPECT_EQ(journal.lines_sent, journal.lines_acknowledged);
  // After the job's last line before the stop: the park (retract, lift), then heaters off.
  const std::vector<std::string> logged = board_log_commands(board_log);
  const auto off = std::find(logged.begin(), logged.end(), "M104 T0 S0");
  ASSERT_NE(off, logged.end());
  EXPECT_NE(std::find(off, logged.end(), "M140 S0"), logged.end());
  EXPECT_NE(std::find(logged.begin(), off, "G1 E-1 F2400"), off);
  {
    Daemon second;
    start_daemon(second);
    resume_paused_to_done(second, journal.lines_acknowledged);
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
  expect_reheated_to(journal);  // the targets kept through the shutdown's heaters off
}

// Killed just after the board took T1 (its heat-up is at once): the restarted daemon's
// approach reheats T1, not T0 (turned off at the change), and T0 is never selected again.
void ServeRecoveryMatrix::kill_after_tool_change() {
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  print_and_kill_when(board_log, [](const std::vector<std::string>& c) { return has(c, "T1"); });
  const std::size_t at_kill = board_log_commands(board_log).size();
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    EXPECT_TRUE(resume_after_kill(second));
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
  const std::vector<std::string> logged = board_log_commands(board_log);
  const std::vector<std::string> after(logged.begin() + static_cast<long>(at_kill), logged.end());
  EXPECT_FALSE(has(after, "T0"));
  EXPECT_FALSE(std::any_of(after.begin(), after.end(),
                           [](const std::string& c) { return starts_with(c, "M109 T0"); }));
}

// Killed as the board begins the travel to the second layer (its retraction): the travel's
// moves are each run once, the retraction included, and the prime after it.
void ServeRecoveryMatrix::kill_in_travel() {
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  print_and_kill_when(board_log, [](const std::vector<std::string>& c) {
    return !c.empty() && starts_with(c.back(), "G1 E-6");
  });
  {
    Daemon second;
    start_daemon(second, {"--journal-interval", "600"});
    EXPECT_TRUE(resume_after_kill(second));
    second.process->stop();
  }
  board->stop();
  expect_every_line_once({board_log});
}

// The board reboots under the running daemon (Marlin: its `start`; a Duet drops its USB link
// as it resets, so there a new board appears on the link). It lost its position, modes,
// tool and heaters and what it had not confirmed. The job stops saying so; once homed,
// resume continues after the lines the board confirmed, restoring modes, tool and heat.
void ServeRecoveryMatrix::board_resets_mid_job() {
  const bool marlin = dialect == "marlin";
  const auto second_log = scratch.path() / "board2.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log, marlin ? "reset-after=90" : "");
  Daemon d;
  start_daemon(d);
  start_job(d);
  if (marlin) {
    json last;
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      last = s;
      return s["state"] == "error" || s["state"] == "done";
    })) << error;
    ASSERT_EQ(last["state"], "error") << last.dump();
    EXPECT_NE(last["reason"].get<std::string>().find("the board reset"), std::string::npos)
        << last.dump();
    const std::optional<json> reset = d.client.call("reset", json::object(), error);
    ASSERT_TRUE(reset && reset->contains("result")) << error;
  } else {
    ASSERT_TRUE(wait_until(d, [&](const json& s) {
      return !s["job"].is_null() && s["job"]["lines_acknowledged"].get<std::uint64_t>() >= 40;
    })) << error;
    board->stop();
    ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "disconnected"; })) << error;
    board = start_board(second_log);
    ASSERT_TRUE(d.client.call("connect", json::object(), error)) << error;
  }
  const JobJournal journal = journal_on_disk();
  if (!marlin && journal.lines_sent > journal.lines_acknowledged) {
    // Lines were in flight when the link went: whether the board ran them before it reset
    // is unknown, so resume refuses, saying which, and nothing runs twice.
    ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "idle"; })) << error;
    ASSERT_TRUE(d.client.call("home", {{"axes", "XYZBC"}}, error)) << error;
    const std::optional<json> refused = d.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(refused && refused->contains("error")) << error;
    EXPECT_NE((*refused)["error"]["message"].get<std::string>().find("whether it ran them is "
                                                                     "unknown"),
              std::string::npos)
        << refused->dump();
    d.process->stop();
    board->stop();
    std::map<std::string, int> planned_count, executed_count;
    for (const std::string& c : planned_commands()) ++planned_count[c];
    for (const auto& log : {board_log, second_log}) {
      for (const std::string& c : board_log_commands(log)) ++executed_count[c];
    }
    for (const auto& [command, n] : executed_count) {
      if (!modal(command) && planned_count.count(command)) {
        EXPECT_LE(n, planned_count[command]) << command;
      }
    }
    return;
  }
  home_then_resume(d);
  d.process->stop();
  board->stop();
  expect_every_line_once(marlin ? std::vector{board_log} : std::vector{board_log, second_log});
  // Reheated after the reset: the tool the journal had, its target.
  const std::vector<std::string> logged = board_log_commands(marlin ? board_log : second_log);
  const auto homed = std::find(logged.begin(), logged.end(), "G28 X Y Z B C");
  ASSERT_NE(homed, logged.end());
  if (journal.tool == 1) {
    EXPECT_NE(std::find(homed, logged.end(), "T1"), logged.end());
  }
  EXPECT_TRUE(std::any_of(homed, logged.end(),
                          [](const std::string& c) { return starts_with(c, "M109 T"); }));
}

// kill -9 just after the tool change; the board drains what it received, then reboots (as a
// Marlin board does when the new daemon opens its port): position, modes, tool and heaters
// forgotten. The daemon sees it, makes the operator home, and resumes after the journal's
// write-ahead bound with the full approach: T1 selected again and reheated. Across both
// boards' logs every planned line ran once. Batches of the default 32 lines: the bound
// follows each line number as it is written, not the batch.
void ServeRecoveryMatrix::killed_then_board_reset() {
  const auto second_log = scratch.path() / "board2.log";
  std::unique_ptr<ChildProcess> board = start_board(board_log);
  print_and_kill_when(board_log, [](const std::vector<std::string>& c) { return has(c, "T1"); });
  wait_for_board_drained(board_log);
  board->stop();
  board = start_board(second_log);
  {
    Daemon second;
    start_daemon(second);
    home_then_resume(second);
    second.process->stop();
  }
  board->stop();
  const std::vector<std::string> logged = board_log_commands(second_log);
  const auto homed = std::find(logged.begin(), logged.end(), "G28 X Y Z B C");
  ASSERT_NE(homed, logged.end());
  const auto tool = std::find(homed, logged.end(), "T1");
  ASSERT_NE(tool, logged.end());
  EXPECT_NE(std::find(tool, logged.end(), "M109 T1 S25.8"), logged.end());
  expect_every_line_once({board_log, second_log});
}

// The link drops mid-job (the board's USB goes) and the same board comes back a second
// later, having run what it had: the job is a recovered one, `connect` finds the board where
// it stopped, and resume continues from there.
void ServeRecoveryMatrix::link_lost_mid_job() {
  std::unique_ptr<ChildProcess> board = start_board(board_log, "disconnect-after=90");
  Daemon d;
  start_daemon(d);
  start_job(d);
  ASSERT_TRUE(wait_until(d, [](const json& s) { return s["state"] == "disconnected"; })) << error;
  const json lost = d.client.call("status.query", json::object(), error).value_or(json());
  ASSERT_TRUE(lost["result"]["recovered"].is_object()) << lost.dump();
  ASSERT_TRUE(test::wait_for_link(link, *board));
  // The link is back once its pty exists again; the daemon opens it on `connect`.
  const std::optional<json> connected = d.client.call("connect", json::object(), error);
  ASSERT_TRUE(connected && connected->contains("result")) << error;
  EXPECT_TRUE(resume_after_kill(d));
  d.process->stop();
  board->stop();
  expect_every_line_once({board_log});
}

const MomentRow kMoments[] = {
    {"printing", &ServeRecoveryMatrix::kill_while_printing},
    {"heating", &ServeRecoveryMatrix::kill_in_first_heating},
    {"heating2", &ServeRecoveryMatrix::kill_in_later_heating},
    {"parked", &ServeRecoveryMatrix::kill_while_parked},
    {"sigterm", &ServeRecoveryMatrix::sigterm_while_printing},
    {"tool", &ServeRecoveryMatrix::kill_after_tool_change},
    {"travel", &ServeRecoveryMatrix::kill_in_travel},
    {"reset", &ServeRecoveryMatrix::board_resets_mid_job},
    {"killreset", &ServeRecoveryMatrix::killed_then_board_reset},
    {"linklost", &ServeRecoveryMatrix::link_lost_mid_job},
};

TEST_P(ServeRecoveryMatrix, Run) {
  (this->*std::get<0>(GetParam()).run)();
}

INSTANTIATE_TEST_SUITE_P(M, ServeRecoveryMatrix,
                         ::testing::Combine(::testing::ValuesIn(kMoments),
                                            ::testing::ValuesIn(kDialects)),
                         [](const ::testing::TestParamInfo<ServeRecoveryMatrix::ParamType>& info) {
                           return std::get<0>(info.param).name + ("_" + std::get<1>(info.param));
                         });

}  // namespace
}  // namespace trunnion::host

namespace trunnion::host {
namespace {

// The matrix's grblHAL row: trunnion-simboard --dialect grblhal, the daemon streaming with
// grbl's character counting. Its board has no heaters, so no heating state and no heater
// lines; the park retracts the extruder's axis (U). Every planned line ran once, in order.
class ServeRecoveryGrbl : public ServeRecovery {
 protected:
  void SetUp() override {
    ServeRecovery::SetUp();
    use_dialect("grblhal");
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
  const std::vector<std::string> logged = board_log_commands(board_log);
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
  // The park after the job's last line: the tool's extruder axis (U, or V after the job's
  // tool change) back by 1 mm, then Z lifted.
  const std::vector<std::string> logged = board_log_commands(board_log);
  const auto retract = std::find_if(logged.rbegin(), logged.rend(), [](const std::string& c) {
    return (c.rfind("G1 U", 0) == 0 || c.rfind("G1 V", 0) == 0) &&
           c.find("F2400") != std::string::npos;
  });
  std::string tail;
  for (std::size_t i = logged.size() > 12 ? logged.size() - 12 : 0; i < logged.size(); ++i) {
    tail += logged[i] + "\n";
  }
  ASSERT_NE(retract, logged.rend()) << tail;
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
  const std::vector<std::string> logged = board_log_commands(second_log);
  EXPECT_NE(std::find(logged.begin(), logged.end(), "$H"), logged.end());
  expect_every_line_once({first_log, second_log});
}

}  // namespace
}  // namespace trunnion::host
