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

void BM_Inverse(benchmark::State& state) {
  const MachineGeometry g = geometry_of(static_cast<int>(state.range(0)));
  const auto poses = random_poses();
  InverseOptions options;
  options.singular_cone_rad = 6.0 * M_PI / 180.0;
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

// 0 = table-table, 1 = head-table, 2 = cartesian
BENCHMARK(BM_Inverse)->Arg(0)->Arg(1)->Arg(2);
BENCHMARK(BM_Forward)->Arg(0)->Arg(1)->Arg(2);

}  // namespace
