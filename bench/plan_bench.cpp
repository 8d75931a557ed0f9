// Planning throughput end to end: job read -> rotary path -> subdivision -> trajectory ->
// G-code written (to a counting sink), waypoints per second on one core, and peak memory.
// Jobs: a synthetic one of 1,000,000 waypoints (1,000 curved layers generated on the fly, so
// reading costs nothing and memory shows the planner's own), and the full bunnyHead job when
// the shared reference data is beside the project.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <ostream>
#include <streambuf>

#include "jobs/waypoint_job.hpp"
#include "machine_profiles/profile.hpp"
#include "planner/gcode_writer.hpp"
#include "planner/plan.hpp"
#include "planner/timing.hpp"
#include "synthetic_dome.hpp"

namespace {

using namespace trunnion;

// Counts the bytes written and keeps none. Buffered like std::filebuf (BUFSIZ bytes), so the
// writer pays what it pays writing to a G-code file, less the write(2) calls: an unbuffered
// streambuf would make every one of its writes a virtual call.
class CountingBuffer final : public std::streambuf {
 public:
  CountingBuffer() { setp(buffer_.data(), buffer_.data() + buffer_.size()); }
  std::size_t bytes() const { return flushed_ + static_cast<std::size_t>(pptr() - pbase()); }

 protected:
  int overflow(int c) override {
    flushed_ += static_cast<std::size_t>(pptr() - pbase());
    setp(buffer_.data(), buffer_.data() + buffer_.size());
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }

 private:
  std::array<char, BUFSIZ> buffer_{};
  std::size_t flushed_ = 0;
};

// The synthetic dome (synthetic_dome.hpp), one ring a layer.
class SyntheticDome final : public planner::JobSource {
 public:
  explicit SyntheticDome(std::size_t layers) : layers_(layers) {}
  std::size_t layer_count() const override { return layers_; }
  bool next(planner::Layer& layer, std::vector<Diagnostic>&) override {
    if (index_ == layers_) return false;
    layer.index = index_;
    layer.name = std::to_string(index_);
    layer.file = "synthetic";
    layer.tool = planner::Tool::model;
    layer.waypoints.resize(bench::kDomeRing);
    for (std::size_t i = 0; i < bench::kDomeRing; ++i) {
      const bench::DomePoint p = bench::dome_point(index_, i);
      planner::Waypoint& w = layer.waypoints[i];
      w.position_mm = {p.position_mm[0], p.position_mm[1], p.position_mm[2]};
      w.normal = {p.normal[0], p.normal[1], p.normal[2]};
      w.travel_before = i == 0;
      w.source_line = static_cast<int>(i) + 1;
    }
    ++index_;
    return true;
  }

 private:
  std::size_t layers_;
  std::size_t index_ = 0;
};

profile::MachineProfile reference_profile() {
  auto loaded = profile::load_profile(std::string(TRUNNION_SOURCE_DIR) +
                                      "/machine_profiles/bc-table-reference.yaml");
  if (!loaded.profile) throw std::runtime_error(format_diagnostics(loaded.errors));
  return *loaded.profile;
}

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;
}

void plan_all(benchmark::State& state, planner::JobSource& job,
              const profile::MachineProfile& profile) {
  CountingBuffer buffer;
  std::ostream out(&buffer);
  planner::GcodeWriter writer(profile, out);
  planner::TrajectoryTiming timing(profile, writer);
  planner::Planner planner(profile, timing);
  planner.set_move_tip_errors(false);  // as `trunnion plan` without a report directory
  planner.set_move_deviations(false);
  writer.begin("bench");
  planner::Layer layer;
  std::vector<Diagnostic> errors;
  while (job.next(layer, errors)) {
    if (!planner.plan_layer(layer, errors)) state.SkipWithError(format_diagnostics(errors).c_str());
  }
  planner.finish();
  timing.finish();
  writer.end();
  state.counters["waypoints"] = static_cast<double>(planner.statistics().waypoints);
  state.counters["gcode_MB"] = static_cast<double>(buffer.bytes()) / 1e6;
  state.SetItemsProcessed(state.items_processed() +
                          static_cast<int64_t>(planner.statistics().waypoints));
}

void BM_PlanSyntheticMillion(benchmark::State& state) {
  const profile::MachineProfile profile = reference_profile();
  for (auto _ : state) {
    SyntheticDome job(1000);
    plan_all(state, job, profile);
  }
  state.counters["peak_rss_MB"] = peak_rss_mb();
}

void BM_PlanBunnyHead(benchmark::State& state) {
  const std::filesystem::path dir =
      std::string(TRUNNION_SOURCE_DIR) +
      "/../shared/data/reference/MultiAxis_3DP_MotionPlanning/DataSet/Sorce/bunnyHead/waypoint";
  if (!std::filesystem::is_directory(dir)) {
    state.SkipWithError("bunnyHead data not beside the project (../shared)");
    return;
  }
  const profile::MachineProfile profile = reference_profile();
  for (auto _ : state) {
    std::vector<Diagnostic> errors;
    planner::WaypointJobOptions options;
    options.y_up = true;
    auto job = planner::WaypointJob::open(dir, options, errors);
    plan_all(state, *job, profile);
  }
  state.counters["peak_rss_MB"] = peak_rss_mb();
}

BENCHMARK(BM_PlanBunnyHead)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_PlanSyntheticMillion)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace
