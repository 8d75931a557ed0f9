// A 1,000,000-waypoint job on `trunnion serve --simulate`: how long from print.start until the
// simulated board takes the first line and the first motion, and how much memory the daemon
// holds while it prints (peak RSS against RSS before the job). A one-shot measurement (like
// estop_latency_bench), not a Google Benchmark loop: the job is written once as a waypoint
// directory (1,000 rings of 1,000 waypoints, plan_bench's synthetic dome) and printed for a
// few seconds of wall time at --sim-speed 200, then cancelled. Twice: without a validation
// record (print.start validates the whole job first), then after job.validate (it streams at
// once). Before that, the validation pass itself against planning into G-code thrown away,
// and the job's content hash.
#include <fmt/format.h>
#include <sys/resource.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "host/client.hpp"
#include "host/daemon.hpp"
#include "host/job_validation.hpp"
#include "host/plan_command.hpp"
#include "planner/gcode_writer.hpp"
#include "planner/timing.hpp"
#include "synthetic_dome.hpp"

namespace {

using nlohmann::json;
using namespace trunnion;
using Clock = std::chrono::steady_clock;

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;
}

double rss_mb() {
  std::ifstream statm("/proc/self/statm");
  long pages = 0, resident = 0;
  statm >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(::sysconf(_SC_PAGESIZE)) / 1048576.0;
}

void write_dome(const std::filesystem::path& dir, int layers) {
  std::filesystem::create_directories(dir);
  for (int index = 0; index < layers; ++index) {
    std::ofstream out(dir / fmt::format("{}.txt", index + 1));
    for (std::size_t i = 0; i < bench::kDomeRing; ++i) {
      const bench::DomePoint p = bench::dome_point(static_cast<std::size_t>(index), i);
      out << fmt::format("{:.4f} {:.4f} {:.4f} {:.6f} {:.6f} {:.6f}\n", p.position_mm[0],
                         p.position_mm[1], p.position_mm[2], p.normal[0], p.normal[1], p.normal[2]);
    }
  }
}

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// What the daemon's validation did before: the whole job planned into G-code that nobody reads.
double plan_into_nothing(const profile::MachineProfile& profile, const std::filesystem::path& job) {
  const auto t0 = Clock::now();
  std::vector<Diagnostic> errors;
  host::PlanRequest request;
  request.job = job;
  std::unique_ptr<planner::JobSource> source = host::open_job(profile, request, errors);
  std::ostream nowhere(nullptr);
  planner::GcodeWriter writer(profile, nowhere);
  planner::TrajectoryTiming timing(profile, writer);
  planner::Planner planner(profile, timing);
  writer.begin("dome");
  planner::Layer layer;
  for (std::size_t i = 0; source && i < source->layer_count(); ++i) {
    if (!source->next(layer, errors) || !planner.plan_layer(layer, errors)) return -1.0;
  }
  planner.finish();
  timing.finish();
  writer.end();
  return since(t0);
}

struct StartRun {
  double first_line_s = -1.0, first_motion_s = -1.0;
  json last;
  double rss_before = 0.0, rss_during = 0.0;
  std::string validation;
};

// print.start of `dome` on a daemon whose client is `client`, until `run_s` after the first
// motion; then cancelled and back to idle.
StartRun measure_start(host::ApiClient& client, double run_s) {
  std::string error;
  const auto status = [&] {
    std::optional<json> s = client.call("status.query", json::object(), error);
    return s ? (*s)["result"] : json();
  };
  StartRun run;
  run.rss_before = rss_mb();
  const json idle = status();
  const auto t0 = Clock::now();
  const std::optional<json> started = client.call("print.start", {{"job", "dome"}}, error);
  if (started && (*started).contains("result")) {
    run.validation = (*started)["result"].value("validation", std::string("?"));
  }
  while (since(t0) < run_s + 60.0) {
    run.last = status();
    const double t = since(t0);
    const json& j = run.last["job"];
    if (run.first_line_s < 0 && j.is_object() && j.value("lines_acknowledged", 0) > 0) {
      run.first_line_s = t;
    }
    if (run.first_motion_s < 0 && run.last["position"] != idle["position"]) run.first_motion_s = t;
    if (run.first_motion_s >= 0 && t >= run.first_motion_s + run_s) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  run.rss_during = rss_mb();
  client.call("print.cancel", json::object(), error);
  while (status().value("state", "") == "printing") {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return run;
}

void print_run(const char* what, const StartRun& run, int waypoints, double speed, double run_s) {
  const json& j = run.last["job"];
  std::cout << fmt::format(
      "{} ({}), {} waypoints: first line acknowledged {:.3f} s after print.start, first motion "
      "{:.3f} s (includes heating at --sim-speed {}); after {:.0f} s of printing {} lines "
      "acknowledged, layer {} of {}, planning {}; RSS {:.1f} MB before the job, {:.1f} MB while "
      "printing\n",
      what, run.validation, waypoints, run.first_line_s, run.first_motion_s, speed, run_s,
      j.is_object() ? j.value("lines_acknowledged", 0) : 0, j.is_object() ? j.value("layer", 0) : 0,
      j.is_object() ? j.value("layers", 0) : 0,
      j.is_object() ? j.value("planning", std::string("?")) : std::string("?"), run.rss_before,
      run.rss_during);
}

}  // namespace

int main(int argc, char** argv) {
  const int layers = argc > 1 ? std::atoi(argv[1]) : 1000;
  const double run_s = argc > 2 ? std::atof(argv[2]) : 5.0;
  const auto scratch = std::filesystem::temp_directory_path() /
                       fmt::format("trunnion-serve-start-{}", static_cast<long>(::getpid()));
  const auto job = scratch / "jobs" / "dome";
  write_dome(job, layers);

  const std::string profile_path =
      std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml";
  profile::LoadResult loaded = profile::load_profile(profile_path);
  if (!loaded.profile) return 1;

  // The validation pass on its own: only planned time summed, against G-code thrown away.
  {
    auto t0 = Clock::now();
    std::string error;
    const std::optional<std::uint64_t> hash = host::job_content_hash(job, error);
    const double hash_s = since(t0);
    std::uintmax_t bytes = 0;
    for (const auto& f : std::filesystem::directory_iterator(job)) bytes += f.file_size();
    t0 = Clock::now();
    const std::optional<host::ValidationRecord> record =
        host::validate_job(*loaded.profile, job, [] { return false; });
    const double validate_s = since(t0);
    const double gcode_s = plan_into_nothing(*loaded.profile, job);
    std::cout << fmt::format(
        "content hash of {:.1f} MB: {:.3f} s ({:016x}); validation pass (time sink): {:.3f} s, "
        "{}, {:.0f} s planned; planning into G-code thrown away: {:.3f} s\n",
        static_cast<double>(bytes) / 1e6, hash_s, hash.value_or(0), validate_s,
        record && record->valid ? "valid" : "INVALID", record ? record->planned_total_s : 0.0,
        gcode_s);
  }

  host::DaemonOptions options;
  options.profile_path = profile_path;
  options.simulate = true;
  options.sim_speed = 200.0;
  options.socket_path = scratch / "trunnion.sock";
  options.state_dir = scratch / "state";
  options.jobs_dir = scratch / "jobs";
  options.job_scan_s = 0;  // the first run must find no record
  boost::asio::io_context io;
  std::ostringstream log;
  host::Daemon daemon(io, *loaded.profile, options, log);
  if (!daemon.start()) {
    std::cerr << log.str();
    return 1;
  }
  std::thread loop([&io] { io.run(); });
  host::ApiClient client;
  std::string error;
  if (!client.connect(options.socket_path, error)) return 1;
  const auto state = [&] {
    std::optional<json> s = client.call("status.query", json::object(), error);
    return s ? (*s)["result"].value("state", "") : std::string();
  };
  while (state() != "idle") std::this_thread::sleep_for(std::chrono::milliseconds(5));

  const StartRun cold = measure_start(client, run_s);
  // The record print.start kept is of the same bytes: drop it to time job.validate too.
  std::filesystem::remove(options.state_dir / "validated.json");
  boost::asio::post(io, [&daemon] { daemon.stop(); });
  loop.join();
  io.restart();
  host::Daemon again(io, *loaded.profile, options, log);
  if (!again.start()) {
    std::cerr << log.str();
    return 1;
  }
  loop = std::thread([&io] { io.run(); });
  if (!client.connect(options.socket_path, error)) return 1;
  while (state() != "idle") std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const auto v0 = Clock::now();
  const std::optional<json> validated = client.call("job.validate", {{"job", "dome"}}, error);
  const double validate_call_s = since(v0);
  const StartRun warm = measure_start(client, run_s);
  const double peak = peak_rss_mb();

  print_run("without a record", cold, layers * 1000, options.sim_speed, run_s);
  std::cout << fmt::format("job.validate answered in {:.3f} s: {}\n", validate_call_s,
                           validated ? (*validated)["result"].value("validation", "?") : error);
  print_run("after job.validate", warm, layers * 1000, options.sim_speed, run_s);
  std::cout << fmt::format("peak RSS {:.1f} MB\n", peak);
  boost::asio::post(io, [&again] { again.stop(); });
  loop.join();
  std::filesystem::remove_all(scratch);
  return cold.first_motion_s >= 0 && warm.first_motion_s >= 0 ? 0 : 1;
}
