// `kill -9` of `trunnion serve` mid-print while it drives trunnion-simboard on a pty (a
// separate process that survives it); a new daemon finds the journal, `resume` continues,
// and the board's log shows every planned line exactly once, in order.
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "child_process.hpp"
#include "host/client.hpp"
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
         c.rfind("G92", 0) == 0 || c.rfind("M110", 0) == 0 || c == "M114" || c == "M105";
}

struct Daemon {
  std::unique_ptr<ChildProcess> process;
  ApiClient client;
};

TEST(ServeRecovery, KillNineMidPrintThenResumePrintsEveryLineOnce) {
  testing::ScratchDirectory scratch;
  // The reference machine with heaters that are at temperature at once (the board runs on
  // wall time here).
  std::string profile_text;
  ASSERT_TRUE(
      read_text_file(std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml",
                     profile_text));
  for (const std::string from : {"temperature: 205", "temperature: 215", "temperature: 150"}) {
    const auto at = profile_text.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    profile_text.replace(at, from.size(), from.substr(0, from.find(':') + 1) + " 25.5");
  }
  const auto profile_path = scratch.write("profile.yaml", profile_text);
  const auto jobs = scratch.path() / "jobs" / "small";
  std::filesystem::create_directories(jobs);
  for (int layer = 1; layer <= 2; ++layer) {
    std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                     std::to_string(layer) + ".txt");
    std::ofstream out(jobs / (std::to_string(layer) + ".txt"));
    std::string line;
    for (int i = 0; i < 60 && std::getline(in, line); ++i) out << line << '\n';
  }
  const auto link = scratch.path() / "board";
  const auto board_log = scratch.path() / "board.log";
  ChildProcess board({TRUNNION_SIMBOARD, "--pty", link.string(), "--dialect", "marlin", "--profile",
                      profile_path.string(), "--log", board_log.string()});
  ASSERT_TRUE(test::wait_for_link(link, board));
  const auto socket = scratch.path() / "trunnion.sock";
  std::string error;

  const auto start_daemon = [&](Daemon& d) {
    d.process = std::make_unique<ChildProcess>(std::vector<std::string>{
        TRUNNION_CLI, "serve", "--profile", profile_path.string(), "--port", link.string(),
        "--socket", socket.string(), "--state-dir", (scratch.path() / "state").string(),
        "--jobs-dir", (scratch.path() / "jobs").string(),
        // The journal is synced only when the job starts: the board has many more lines than
        // it records, and the restarted daemon must find them from the board's position.
        "--journal-interval", "600"});
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (!d.client.connect(socket, error) && std::chrono::steady_clock::now() < give_up) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  };
  const auto wait_until = [&](Daemon& d, const std::function<bool(const json&)>& pred) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < give_up) {
      std::optional<json> s = d.client.call("status.query", json::object(), error);
      if (!s) return false;
      if (pred((*s)["result"])) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  };

  std::uint64_t killed_after = 0;
  {
    Daemon first;
    start_daemon(first);
    ASSERT_TRUE(wait_until(first, [](const json& s) { return s["state"] == "idle"; })) << error;
    ASSERT_TRUE(first.client.call("print.start", {{"job", "small"}}, error)->contains("result"));
    ASSERT_TRUE(wait_until(first, [&](const json& s) {
      if (s["job"].is_null()) return false;
      killed_after = s["job"]["lines_acknowledged"].get<std::uint64_t>();
      return killed_after >= 40;
    })) << error;
    first.process->kill_hard();
  }
  ASSERT_TRUE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));

  {
    Daemon second;
    start_daemon(second);
    json recovered;
    ASSERT_TRUE(wait_until(second, [&](const json& s) {
      recovered = s["recovered"];
      return s["state"] == "idle";
    })) << error;
    ASSERT_TRUE(recovered.is_object());
    EXPECT_LT(recovered["resumes_after_line"].get<std::uint64_t>(), killed_after);
    const std::optional<json> resumed = second.client.call("print.resume", json::object(), error);
    ASSERT_TRUE(resumed && resumed->contains("result"))
        << error << (resumed ? resumed->dump() : "");
    ASSERT_TRUE(wait_until(second, [](const json& s) { return s["state"] == "done"; })) << error;
    EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.json"));
    second.process->stop();
  }
  board.stop();

  // What the plan says, and what the board executed.
  const profile::LoadResult loaded = profile::load_profile(profile_path);
  ASSERT_TRUE(loaded.profile);
  PlanRequest request;
  request.job = jobs;
  request.gcode_out = scratch.path() / "planned.gcode";
  std::ostringstream out, err;
  ASSERT_EQ(plan_job(*loaded.profile, request, out, err), 0) << err.str();
  std::string planned_text, log_text;
  ASSERT_TRUE(read_text_file(request.gcode_out, planned_text));
  ASSERT_TRUE(read_text_file(board_log, log_text));
  std::vector<std::string> planned;
  for (std::string line : lines_of(planned_text)) {
    if (const auto c = line.find(';'); c != std::string::npos) line.erase(c);
    while (!line.empty() && line.back() == ' ') line.pop_back();
    if (!line.empty() && !modal(line)) planned.push_back(line);
  }
  std::vector<std::string> executed;
  for (const std::string& entry : lines_of(log_text)) {
    std::istringstream fields(entry);
    std::string time, number, command;
    std::getline(fields, time, '\t');
    std::getline(fields, number, '\t');
    std::getline(fields, command, '\t');
    if (!modal(command)) executed.push_back(command);
  }
  ASSERT_GT(planned.size(), 100u);
  std::map<std::string, int> planned_count, executed_count;
  for (const std::string& c : planned) ++planned_count[c];
  for (const std::string& c : executed) ++executed_count[c];
  for (const auto& [command, n] : planned_count) {
    EXPECT_EQ(executed_count[command], n) << command;
  }
  // In order: the plan is a subsequence of the log.
  std::size_t next = 0;
  for (const std::string& c : executed) {
    if (next < planned.size() && c == planned[next]) ++next;
  }
  EXPECT_EQ(next, planned.size());
}

}  // namespace
}  // namespace trunnion::host
