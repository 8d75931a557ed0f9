// Head-collision queries per second against model_1's printed waypoints (planner/collision.hpp).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdlib>
#include <string>
#include <vector>

#include "jobs/waypoint_job.hpp"
#include "machine_profiles/profile.hpp"
#include "planner/collision.hpp"

namespace {

using namespace trunnion;
using Eigen::Vector3d;

struct Query {
  Vector3d tip;
  Vector3d axis;
  double ignore_below_mm;
};

// model_1's layers 1..16 (31,704 waypoints, printed) and layer 17's waypoints as queries, with
// the ignore band at 1.5 × the distance to layer 16 (clamped to 0.3–1.2 mm, as the planner).
struct Model1 {
  std::vector<Vector3d> printed;
  std::vector<Query> queries;
};

const Model1& model_1() {
  static const Model1 data = [] {
    Model1 m;
    std::vector<Diagnostic> errors;
    auto job = planner::WaypointJob::open(
        std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint", {}, errors);
    if (!job) std::abort();
    planner::Layer layer;
    std::vector<Vector3d> below;
    for (std::size_t k = 0; k < job->layer_count(); ++k) {
      if (!job->next(layer, errors)) std::abort();
      if (k + 1 < job->layer_count()) {
        below.clear();
        for (const auto& w : layer.waypoints) {
          m.printed.push_back(w.position_mm);
          below.push_back(w.position_mm);
        }
        continue;
      }
      for (const auto& w : layer.waypoints) {
        double nearest = 1.2;
        for (const Vector3d& p : below) nearest = std::min(nearest, (p - w.position_mm).norm());
        m.queries.push_back({w.position_mm, w.normal, 1.5 * std::clamp(nearest, 0.3, 1.2)});
      }
    }
    return m;
  }();
  return data;
}

profile::HeadModel head_of(int which) {
  profile::HeadModel h;  // 1: the default cone, 40 mm high, 3 mm at 2 mm, 40°
  if (which == 0) {      // the reference machine's: 45°, 2 mm at 2 mm, 30 mm high
    h.radius_mm = 2.0;
    h.half_angle_rad = 45.0 * M_PI / 180.0;
    h.height_mm = 30.0;
  } else if (which == 2) {  // a 20 mm cylinder: touches at about half the queries
    h.shape = profile::HeadShape::cylinder;
    h.radius_mm = 20.0;
    h.half_angle_rad = 0.0;
    h.height_mm = 30.0;
  }
  return h;
}

// Layer 17's queries in the layer's order against layers 1..16 in a volume of
// state.range(1) / 10 mm cells, each asked by ask(volume, query).
template <class Ask>
void run_queries(benchmark::State& state, Ask&& ask) {
  const Model1& m = model_1();
  planner::PrintedVolume volume(static_cast<double>(state.range(1)) / 10.0);
  for (const Vector3d& p : m.printed) volume.add(p);
  std::size_t i = 0, touching = 0;
  for (auto _ : state) {
    const Query& q = m.queries[i++ % m.queries.size()];
    const bool touches = ask(volume, q);
    touching += touches ? 1 : 0;
    benchmark::DoNotOptimize(touches);
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  state.counters["points"] = static_cast<double>(volume.size());
  state.counters["touching"] =
      static_cast<double>(touching) / static_cast<double>(std::max<std::size_t>(i, 1));
}

// Args: head (0 reference cone, 1 default cone, 2 wide cylinder), cell size in 0.1 mm.
void BM_HeadTouches(benchmark::State& state) {
  const profile::HeadModel head = head_of(static_cast<int>(state.range(0)));
  run_queries(state, [&](const planner::PrintedVolume& volume, const Query& q) {
    return volume.head_touches(head, q.tip, q.axis, q.ignore_below_mm);
  });
}

// The same queries through a HeadSweep, as the planner asks them.
void BM_HeadSweep(benchmark::State& state) {
  planner::HeadSweep sweep{planner::HeadSolid(head_of(static_cast<int>(state.range(0))))};
  run_queries(state, [&](const planner::PrintedVolume& volume, const Query& q) {
    return sweep.touches(volume, q.tip, q.axis, q.ignore_below_mm);
  });
}

// Adding model_1's 31,704 printed points to an empty volume (2 mm cells).
void BM_Add(benchmark::State& state) {
  const Model1& m = model_1();
  for (auto _ : state) {
    planner::PrintedVolume volume(2.0);
    for (const Vector3d& p : m.printed) volume.add(p);
    benchmark::DoNotOptimize(volume.size());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * m.printed.size()));
}

BENCHMARK(BM_HeadTouches)
    ->Args({0, 20})
    ->Args({1, 20})
    ->Args({2, 20})
    ->Args({0, 10})
    ->Args({0, 40})
    ->Args({1, 10})
    ->Args({1, 40});
BENCHMARK(BM_HeadSweep)->Args({0, 20})->Args({1, 20})->Args({2, 20});
BENCHMARK(BM_Add);

}  // namespace
