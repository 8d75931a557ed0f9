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
  // The caller writes the reports with write_reports(), e.g. after a simulated board ran the
  // G-code, so they carry the board's figures too.
  bool defer_reports = false;
};

// The job reader for `request.job`: a native job when it holds job.yaml, otherwise a
// waypoint directory. Returns nullptr, with errors, when it cannot be read.
std::unique_ptr<planner::JobSource> open_job(const profile::MachineProfile& profile,
                                             const PlanRequest& request,
                                             std::vector<Diagnostic>& errors);

class DryRunRecorder;

// What the simulated board made of the planned G-code (`trunnion sim`).
struct BoardRun {
  bool finished = false;  // every line executed without a board error
  double board_time_s = 0.0;
  double heater_wait_s = 0.0;  // of board_time_s, M109 waiting for a temperature
  std::uint64_t lines = 0, commands_executed = 0, underruns = 0, resends = 0, limit_errors = 0;
  unsigned baud = 0;
};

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
  std::optional<BoardRun> board;                  // filled by `trunnion sim`
  std::shared_ptr<const DryRunRecorder> dry_run;  // the recorded moves, with report_dir
};

// Plans the whole job. The G-code appears at `gcode_out` only when every layer planned;
// otherwise every error is printed to `err` and nothing is left behind. Returns 0 or 1.
// With `outcome`, what the plan came to is also handed back.
int plan_job(const profile::MachineProfile& profile, const PlanRequest& request, std::ostream& out,
             std::ostream& err, PlanOutcome* outcome = nullptr);

// Writes the JSON report and the dry-run report directory the request asks for (plan_job does
// unless request.defer_reports). Returns 0, or 1 with the problem printed to `err`.
int write_reports(const profile::MachineProfile& profile, const PlanRequest& request,
                  const PlanOutcome& outcome, std::ostream& err);

// The report as JSON text (docs/plan-report.md), with a "simulation" section when the outcome
// holds a board run.
std::string plan_report_json(const profile::MachineProfile& profile, const PlanRequest& request,
                             const PlanOutcome& outcome);

}  // namespace trunnion::host
