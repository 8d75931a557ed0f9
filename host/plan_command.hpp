// `trunnion plan --profile P JOB -o OUT.gcode [--report R.json]`
#pragma once

#include <Eigen/Core>
#include <array>
#include <filesystem>
#include <memory>
#include <optional>
#include <ostream>
#include <utility>

#include "machine_profiles/profile.hpp"
#include "planner/plan.hpp"
#include "planner/timing.hpp"

namespace trunnion::host {

struct PlanRequest {
  std::filesystem::path job;  // native job (job.yaml), waypoint directory or .gcode file
  std::filesystem::path gcode_out;
  std::optional<std::filesystem::path> report_out;
  std::optional<std::filesystem::path> trajectory_out;  // CSV sampled every trajectory_step_s
  double trajectory_step_s = 0.01;
  bool y_up = false;  // waypoint directories only
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
  // The dry-run report (docs/dry-run-report.md): DIR/index.html and its SVG figures.
  std::optional<std::filesystem::path> report_dir;
  double view_azimuth_deg = 30.0;
  double view_elevation_deg = 25.0;
  std::optional<std::pair<std::size_t, std::size_t>> preview_layers;  // inclusive
};

// The job reader for `request.job`: a native job when it holds job.yaml, otherwise a
// waypoint directory. Returns nullptr, with errors, when it cannot be read.
std::unique_ptr<planner::JobSource> open_job(const profile::MachineProfile& profile,
                                             const PlanRequest& request,
                                             std::vector<Diagnostic>& errors);

// What a plan came to, for the report.
struct PlanOutcome {
  planner::PlanStatistics stats;
  double time_s = 0.0;                   // with acceleration (the trajectory)
  std::array<double, 5> time_by_kind{};  // per planner::MoveKind
  double planning_time_s = 0.0;
  std::uint64_t gcode_lines = 0;
  // The least time any plan of these moves could take within the limits (docs/trajectory.md).
  planner::TrajectoryTiming::Bounds bounds;
  planner::TrajectoryTiming::Bounds print_bounds;  // print moves only
};

// Plans the whole job. The G-code appears at `gcode_out` only when every layer planned;
// otherwise every error is printed to `err` and nothing is left behind. Returns 0 or 1.
// With `outcome`, what the plan came to is also handed back.
int plan_job(const profile::MachineProfile& profile, const PlanRequest& request, std::ostream& out,
             std::ostream& err, PlanOutcome* outcome = nullptr);

// The report as JSON text (docs/plan-report.md).
std::string plan_report_json(const profile::MachineProfile& profile, const PlanRequest& request,
                             const PlanOutcome& outcome);

}  // namespace trunnion::host
