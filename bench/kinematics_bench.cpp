// Inverse and forward kinematics solutions per second, per kinematics type.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "motion/kinematics.hpp"

namespace {

using namespace trunnion::motion;

MachineGeometry geometry_of(int type) {
  MachineGeometry g;
  g.type = static_cast<KinematicsType>(type);
  g.tilt_axis = TiltAxis::a_about_x;
  g.c_axis_point_mm = {152.4, 101.6, 38.1};
  g.tilt_axis_point_mm = {0.0, 88.9, 12.7};
  g.part_origin_mm = {152.4, 101.6, 41.1};
  g.tool_length_mm = 77.36;
  return g;
}

std::vector<ToolPose> random_poses() {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> coordinate(-100.0, 100.0);
  std::uniform_real_distribution<double> component(-1.0, 1.0);
  std::vector<ToolPose> poses(4096);
  for (ToolPose& p : poses) {
    p.tip_mm = {coordinate(rng), coordinate(rng), coordinate(rng)};
    p.axis = Eigen::Vector3d(component(rng), component(rng), 1.0).normalized();
  }
  return poses;
}

// The planner's singular cone (bc-table-reference: 6 deg), for both inverses.
InverseOptions bench_options() {
  InverseOptions options;
  options.singular_cone_rad = 6.0 * M_PI / 180.0;
  return options;
}

void BM_Inverse(benchmark::State& state) {
  const MachineGeometry g = geometry_of(static_cast<int>(state.range(0)));
  const auto poses = random_poses();
  const InverseOptions options = bench_options();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(inverse(g, poses[i++ & 4095], options));
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

void BM_Forward(benchmark::State& state) {
  const MachineGeometry g = geometry_of(static_cast<int>(state.range(0)));
  std::vector<JointPosition> joints;
  for (const ToolPose& p : random_poses()) joints.push_back(inverse(g, p).branch[0]);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(forward(g, joints[i++ & 4095]));
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// The rotary half alone, as the planner's rotary path uses it.
void BM_InverseRotaries(benchmark::State& state) {
  const MachineGeometry g = geometry_of(static_cast<int>(state.range(0)));
  const auto poses = random_poses();
  const InverseOptions options = bench_options();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(inverse_rotaries(g, poses[i++ & 4095].axis, options));
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// The tip at joints whose sines are known (the planner's subdivision samples).
void BM_ForwardTipSharedSines(benchmark::State& state) {
  const MachineGeometry g = geometry_of(static_cast<int>(state.range(0)));
  std::vector<std::pair<Eigen::Vector3d, RotaryAngles>> joints;
  for (const ToolPose& p : random_poses()) {
    const JointPosition j = inverse(g, p).branch[0];
    joints.emplace_back(j.linear_mm, RotaryAngles::of(j.tilt_rad, j.c_rad));
  }
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& [linear, rotary] = joints[i++ & 4095];
    benchmark::DoNotOptimize(forward_tip(g, linear, rotary));
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// A move's three subdivision samples' sines: a quarter step's sincos and three additions,
// against std::sin and std::cos at each sample.
void BM_SubdivisionSampleSines(benchmark::State& state) {
  const bool by_addition = state.range(0) == 1;
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> angle(-3.0, 3.0);
  std::vector<std::pair<RotaryAngles, RotaryAngles>> moves(4096);
  for (auto& [from, to] : moves) {
    from = RotaryAngles::of(angle(rng), angle(rng));
    to = RotaryAngles::of(from.tilt_rad + 0.01 * angle(rng), from.c_rad + 0.01 * angle(rng));
  }
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& [from, to] = moves[i++ & 4095];
    const double tilt_step = 0.25 * (to.tilt_rad - from.tilt_rad);
    const double c_step = 0.25 * (to.c_rad - from.c_rad);
    if (by_addition) {
      const RotaryAngles quarter = RotaryAngles::of(tilt_step, c_step);
      RotaryAngles sample = from;
      for (int k = 0; k < 3; ++k) {
        sample = add_angles(sample, quarter);
        benchmark::DoNotOptimize(sample);
      }
    } else {
      for (int k = 1; k <= 3; ++k) {
        benchmark::DoNotOptimize(
            RotaryAngles::of(from.tilt_rad + k * tilt_step, from.c_rad + k * c_step));
      }
    }
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}

// 0 = table-table, 1 = head-table, 2 = cartesian
BENCHMARK(BM_Inverse)->Arg(0)->Arg(1)->Arg(2);
BENCHMARK(BM_InverseRotaries)->Arg(0)->Arg(1)->Arg(2);
BENCHMARK(BM_Forward)->Arg(0)->Arg(1)->Arg(2);
BENCHMARK(BM_ForwardTipSharedSines)->Arg(0)->Arg(1)->Arg(2);
// 0 = std::sin and std::cos at every sample, 1 = angle addition
BENCHMARK(BM_SubdivisionSampleSines)->Arg(0)->Arg(1);

}  // namespace
