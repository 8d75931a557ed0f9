#include "host/print_command.hpp"

#include <fmt/format.h>
#include <poll.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <sstream>
#include <thread>

#include "host/client.hpp"
#include "host/daemon.hpp"
#include "host/plan_command.hpp"

namespace trunnion::host {

using nlohmann::json;

namespace {

bool terminal_state(const std::string& s) {
  return s == "done" || s == "cancelled" || s == "error" || s == "e-stopped";
}

std::string progress_text(const json& job) {
  const double percent =
      job.contains("percent") && job["percent"].is_number() ? job["percent"].get<double>() : 0.0;
  const int filled = static_cast<int>(std::clamp(percent, 0.0, 100.0) / 100.0 * 30.0 + 0.5);
  std::string text =
      fmt::format("layer {} of {} [{}{}] {:5.1f}%", job.value("layer", 0), job.value("layers", 0),
                  std::string(static_cast<std::size_t>(filled), '#'),
                  std::string(static_cast<std::size_t>(30 - filled), '.'), percent);
  if (job.contains("eta_s") && job["eta_s"].is_number()) {
    text += fmt::format("  ETA {:.0f} s", job["eta_s"].get<double>());
    if (job.value("heating_s", 0.0) > 0) {
      text += fmt::format(" (heating {:.0f} s)", job["heating_s"].get<double>());
    }
  }
  return text;
}

// A line typed on `fd` (Enter), without blocking.
bool line_typed(int fd) {
  if (fd < 0) return false;
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, 0) <= 0 || !(p.revents & POLLIN)) return false;
  char buffer[256];
  const ssize_t n = ::read(fd, buffer, sizeof buffer);
  return n > 0;
}

}  // namespace

int print_standalone(const profile::MachineProfile& profile, const PrintRequest& request,
                     std::ostream& out, std::ostream& err) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path job = fs::weakly_canonical(request.job, ec);
  if (ec || !fs::exists(job)) {
    err << request.job.string() << ": no such job\n";
    return 1;
  }
  const fs::path state_dir =
      request.state_dir.empty() ? default_state_dir() / "print" : request.state_dir;

  // 1. The whole plan, before the board hears anything: a job that does not plan within the
  // machine's limits never starts. (The daemon then plans it again while it streams, so only
  // a window of it is ever held; the planner is deterministic.)
  PlanOutcome outcome;
  if (!request.resume) {
    PlanRequest plan;
    plan.job = job;
    plan.gcode_out = state_dir / fmt::format("validate-{}.gcode", static_cast<long>(::getpid()));
    fs::create_directories(state_dir, ec);
    std::ostringstream plan_out;
    const int planned = plan_job(profile, plan, plan_out, err, &outcome);
    fs::remove(plan.gcode_out, ec);
    if (planned != 0) {
      err << job.string() << ": not printed: the plan failed (nothing was sent to the board)\n";
      return 1;
    }
    out << fmt::format("planned {} layers, {} lines, {:.0f} s of motion; printing\n",
                       outcome.stats.layers, outcome.gcode_lines, outcome.time_s);
  }

  // 2. The daemon, in-process, on a socket of its own.
  DaemonOptions options;
  options.profile_path = request.profile_path;
  options.port = request.port;
  options.baud = request.baud;
  options.state_dir = state_dir;
  options.socket_path = state_dir / "print.sock";
  options.jobs_dir = job.parent_path();
  boost::asio::io_context io;
  std::ostringstream daemon_log;
  Daemon daemon(io, profile, options, daemon_log);
  if (!daemon.start()) {
    err << daemon_log.str();
    return 1;
  }
  std::thread loop([&io] { io.run(); });
  // Stops the daemon; its log (written on the loop's thread) is printed only after that.
  const auto finish = [&](int status, bool with_log = false) {
    boost::asio::post(io, [&daemon] { daemon.stop(); });
    loop.join();
    if (with_log) err << daemon_log.str();
    return status;
  };

  ApiClient client;
  std::string error;
  if (!client.connect(options.socket_path, error)) {
    err << error << '\n';
    return finish(1);
  }
  const auto query = [&]() -> json {
    std::optional<json> answer = client.call("status.query", json::object(), error);
    return answer && answer->contains("result") ? (*answer)["result"] : json();
  };
  // Connected to the board (it answered M114) or given up.
  json status;
  const auto connect_deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (true) {
    status = query();
    const std::string state = status.value("state", "");
    if (state == "idle" || terminal_state(state)) break;
    if (status.is_null() || std::chrono::steady_clock::now() > connect_deadline) {
      err << "the board did not answer on " << options.port.value_or(profile.board.port) << '\n';
      return finish(1, true);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (status.value("state", "") != "idle") {
    err << "the board is in state " << status.value("state", "") << '\n';
    return finish(1, true);
  }
  const json recovered = status["recovered"];
  const std::string journal = (state_dir / "journal.json").string();
  if (request.resume) {
    if (!recovered.is_object()) {
      err << "--resume: no journal of an unfinished job in " << state_dir.string() << '\n';
      return finish(1, true);
    }
    if (fs::weakly_canonical(recovered.value("job", ""), ec) != job) {
      err << fmt::format("--resume: the journal is of {}, not {}\n", recovered.value("job", ""),
                         job.string());
      return finish(1);
    }
  } else if (recovered.is_object()) {
    err << fmt::format(
        "{}: the journal of an unfinished print of {} (after line {}) is there: --resume "
        "continues it, or remove the file to start afresh\n",
        journal, recovered.value("job", ""), recovered.value("resumes_after_line", 0));
    return finish(1);
  }
  std::optional<json> started = request.resume
                                    ? client.call("print.resume", json::object(), error)
                                    : client.call("print.start", {{"job", job.string()}}, error);
  if (!started || started->contains("error")) {
    err << (started ? (*started)["error"].value("message", "refused") : error) << '\n';
    return finish(1);
  }
  if (request.resume) {
    out << fmt::format("resuming {} after line {}\n", job.string(),
                       recovered.value("resumes_after_line", 0));
  }

  // 3. Progress until the job ends; Ctrl-C pauses, then cancels.
  const auto began = std::chrono::steady_clock::now();
  int seen_interrupts = 0;
  bool paused_told = false;
  std::string last_progress;
  std::uint64_t last_layer = 0;
  while (true) {
    status = query();
    if (status.is_null()) {
      err << "\nthe daemon went away: " << error << '\n';
      return finish(1);
    }
    const std::string state = status.value("state", "");
    const json job_status = status.contains("job") ? status["job"] : json();
    if (job_status.is_object()) {
      const std::string text = progress_text(job_status);
      if (request.progress_bar && text != last_progress) {
        out << '\r' << text << std::flush;
      } else if (!request.progress_bar && job_status.value("layer", 0ULL) != last_layer) {
        out << text << '\n' << std::flush;
        last_layer = job_status.value("layer", 0ULL);
      }
      last_progress = text;
    }
    if (terminal_state(state)) break;
    const int interrupts = request.interrupts ? request.interrupts->load() : 0;
    if (interrupts > seen_interrupts) {
      seen_interrupts = interrupts;
      if (state == "paused" || interrupts >= 2) {
        out << "\nCtrl-C: cancelling (park, hotends off)\n";
        client.call("print.cancel", json::object(), error);
      } else {
        out << "\nCtrl-C: pausing; the lines in flight finish, then the head parks (Ctrl-C "
               "again cancels)\n";
        client.call("print.pause", {{"reason", "Ctrl-C"}}, error);
      }
    }
    if (state == "paused" && job_status.is_object() && job_status.value("parked", false)) {
      if (!paused_told) {
        out << fmt::format(
                   "\npaused and parked after line {}: Enter resumes, Ctrl-C cancels; if this "
                   "program dies, `trunnion print --resume` continues from the journal\n",
                   job_status.value("lines_acknowledged", 0ULL))
            << std::flush;
        paused_told = true;
      }
      if (line_typed(request.stdin_fd)) {
        out << "resuming\n";
        client.call("print.resume", json::object(), error);
        paused_told = false;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(request.progress_bar ? 100 : 50));
  }
  if (request.progress_bar) out << '\n';
  const std::string state = status.value("state", "");
  // A cancel is answered before its park moves and hotends-off ran: an M400 queued behind
  // them is answered once the board has taken them, and only then does the daemon stop.
  if (state == "cancelled") {
    client.set_timeout(call_timeout_s("gcode.script"));  // M400 waits for the board's moves
    client.call("gcode.script", {{"script", "M400"}}, error);
  }
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - began).count();
  const json job_status = status.contains("job") ? status["job"] : json();
  const std::uint64_t lines =
      job_status.is_object() ? job_status.value("lines_acknowledged", 0ULL) : 0;
  const planner::PlanStatistics& s = outcome.stats;
  if (state == "done") {
    out << fmt::format(
        "printed {} on the {} board: {:.0f} s, {} lines acknowledged, {} board errors",
        job.filename().string(), profile::dialect_name(profile.board.dialect), wall, lines,
        status.value("board_errors", 0));
    if (!request.resume) {
      out << fmt::format(
          "; {} layers, {} breaks, {} tool changes, {} warnings (plan {:.0f} s of motion)",
          s.layers, s.breaks, s.tool_changes,
          s.head_collisions_unavoidable + s.repaired_normals + s.flipped_normals, outcome.time_s);
    }
    out << '\n';
    return finish(status.value("board_errors", 0) == 0 ? 0 : 1);
  }
  err << fmt::format("the print ended {} after {} lines ({})\n", state, lines,
                     status.value("reason", ""));
  return finish(state == "cancelled" && seen_interrupts > 0 ? 130 : 1, state != "cancelled");
}

}  // namespace trunnion::host
