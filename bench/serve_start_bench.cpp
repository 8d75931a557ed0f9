// A 1,000,000-waypoint job on `trunnion serve --simulate`: how long from print.start until the
// simulated board takes the first line and the first motion, and how much memory the daemon
// holds while it prints (peak RSS against RSS before the job). A one-shot measurement (like
// estop_latency_bench), not a Google Benchmark loop: the job is written once as a waypoint
// directory (1,000 rings of 1,000 waypoints, plan_bench's synthetic dome) and printed for a
// few seconds of wall time at --sim-speed 200, then cancelled.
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
  host::DaemonOptions options;
  options.profile_path = profile_path;
  options.simulate = true;
  options.sim_speed = 200.0;
  options.socket_path = scratch / "trunnion.sock";
  options.state_dir = scratch / "state";
  options.jobs_dir = scratch / "jobs";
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
  const auto status = [&] {
    std::optional<json> s = client.call("status.query", json::object(), error);
    return s ? (*s)["result"] : json();
  };
  while (status().value("state", "") != "idle") {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const double rss_before = rss_mb();
  const json idle = status();
  const auto t0 = Clock::now();
  client.call("print.start", {{"job", "dome"}}, error);
  double first_line_s = -1.0, first_motion_s = -1.0;
  json last;
  while (std::chrono::duration<double>(Clock::now() - t0).count() < run_s + 60.0) {
    last = status();
    const double t = std::chrono::duration<double>(Clock::now() - t0).count();
    const json& j = last["job"];
    if (first_line_s < 0 && j.is_object() && j.value("lines_acknowledged", 0) > 0) {
      first_line_s = t;
    }
    if (first_motion_s < 0 && last["position"] != idle["position"]) first_motion_s = t;
    if (first_motion_s >= 0 && t >= first_motion_s + run_s) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  const double rss_during = rss_mb();
  const double peak = peak_rss_mb();
  const json& j = last["job"];
  std::cout << fmt::format(
      "{} waypoints: first line acknowledged {:.3f} s after print.start, first motion {:.3f} s "
      "(includes heating at --sim-speed {}); after {:.0f} s of printing {} lines acknowledged, "
      "layer {} of {}, planning {}; RSS {:.1f} MB before the job, {:.1f} MB while printing, "
      "peak {:.1f} MB\n",
      layers * 1000, first_line_s, first_motion_s, options.sim_speed, run_s,
      j.is_object() ? j.value("lines_acknowledged", 0) : 0, j.is_object() ? j.value("layer", 0) : 0,
      j.is_object() ? j.value("layers", 0) : 0,
      j.is_object() ? j.value("planning", std::string("?")) : std::string("?"), rss_before,
      rss_during, peak);
  client.call("print.cancel", json::object(), error);
  boost::asio::post(io, [&daemon] { daemon.stop(); });
  loop.join();
  std::filesystem::remove_all(scratch);
  return first_motion_s >= 0 ? 0 : 1;
}
