#include "host/plan_command.hpp"

#include <fmt/format.h>

#include <chrono>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>

#include "host/dry_run_report.hpp"
#include "host/text_escape.hpp"
#include "jobs/gcode_job.hpp"
#include "jobs/native_job.hpp"
#include "jobs/waypoint_job.hpp"
#include "motion/units.hpp"
#include "planner/gcode_writer.hpp"
#include "planner/timing.hpp"

namespace trunnion::host {
using motion::kRadiansPerDegree;
namespace {


}  // namespace

std::unique_ptr<planner::JobSource> open_job(const profile::MachineProfile& profile,
                                             const PlanRequest& request,
                                             std::vector<Diagnostic>& errors) {
  if (planner::is_gcode_file(request.job)) {
    planner::GcodeJobOptions options;
    options.translation_mm = request.translation_mm;
    // E in a slicer's G-code is length of the filament it sliced for: the profile's.
    options.filament_diameter_mm = profile.model_extruder.filament_diameter_mm;
    return planner::GcodeJob::open(request.job, options, errors);
  }
  if (std::filesystem::exists(request.job / "job.yaml")) {
    return planner::NativeJob::open(request.job, errors);
  }
  planner::WaypointJobOptions options;
  options.y_up = request.y_up;
  options.translation_mm = request.translation_mm;
  return planner::WaypointJob::open(request.job, options, errors);
}

std::string plan_report_json(const profile::MachineProfile& profile, const PlanRequest& request,
                             const PlanOutcome& outcome) {
  const planner::PlanStatistics& s = outcome.stats;
  const double planning_time_s = outcome.planning_time_s;
  const std::uint64_t gcode_lines = outcome.gcode_lines;
  const auto degrees = [](double radians) { return radians / kRadiansPerDegree; };
  const auto time_of = [&outcome](planner::MoveKind kind) {
    return outcome.time_by_kind[static_cast<std::size_t>(kind)];
  };
  nlohmann::ordered_json report;
  report["job"] = request.job.string();
  report["profile"] = profile.name;
  report["gcode"] = request.gcode_out.string();
  report["waypoints"] = s.waypoints;
  report["layers"] = s.layers;
  report["moves"] = s.moves;
  report["print_moves"] = s.print_moves;
  report["gcode_lines"] = gcode_lines;
  report["travels"] = s.travels;
  report["breaks"] = s.breaks;
  report["tool_changes"] = s.tool_changes;
  report["singular_waypoints"] = s.singular_waypoints;
  report["repaired_normals"] = s.repaired_normals;
  report["flipped_normals"] = s.flipped_normals;
  report["normal_deviation_deg"] = {{"max", degrees(s.deviation.max())},
                                    {"p99", degrees(s.deviation.percentile(0.99))},
                                    {"p50", degrees(s.deviation.percentile(0.5))},
                                    {"bound", degrees(profile.planning.max_normal_deviation_rad)}};
  // Every waypoint's deviation, counted in half-degree bins: what the rotary savings cost.
  nlohmann::ordered_json histogram = nlohmann::ordered_json::array();
  for (double lo = 0.0; lo < std::max(degrees(s.deviation.max()), 0.5); lo += 0.5) {
    histogram.push_back({{"from_deg", lo},
                         {"to_deg", lo + 0.5},
                         {"waypoints", s.deviation.count_between(lo, lo + 0.5)}});
  }
  report["normal_deviation_histogram"] = histogram;
  report["head_collisions"] = {{"touching", s.head_collisions},
                               {"avoided", s.head_collisions_avoided},
                               {"unavoidable", s.head_collisions_unavoidable}};
  nlohmann::ordered_json touches = nlohmann::ordered_json::array();
  for (const planner::HeadCollision& touch : s.first_head_collisions) {
    touches.push_back({{"layer", touch.layer_index}, {"line", touch.source_line}});
  }
  report["first_head_collisions"] = touches;
  report["max_tip_error_mm"] = s.max_tip_error_mm;
  report["tip_tolerance_mm"] = profile.planning.tip_tolerance_mm;
  report["rotary_travel_deg"] = {{"tilt", degrees(s.tilt_travel_rad)},
                                 {"c", degrees(s.c_travel_rad)},
                                 {"total", degrees(s.tilt_travel_rad + s.c_travel_rad)}};
  report["estimated_time_s"] = outcome.time_s;
  // Each move at the most its joints' velocities and the feed allow, as if acceleration
  // were free: what the trajectory's acceleration adds is the difference.
  report["velocity_limited_time_s"] = s.estimated_time_s;
  // Lower bounds on the time of these moves within the same limits: the velocity-limited
  // time plus the acceleration the exact stops force, plus what the junction caps force; the
  // plan's own time divided by the last is how far from the least it is.
  const auto least = [](const planner::TrajectoryTiming::Bounds& b, double planned) {
    return nlohmann::ordered_json{{"velocity_limited_s", b.velocity_limited_s},
                                  {"forced_at_stops_s", b.least_at_stops_s - b.velocity_limited_s},
                                  {"forced_by_junctions_s", b.least_s - b.least_at_stops_s},
                                  {"lower_bound_s", b.least_s},
                                  {"planned_s", planned},
                                  {"ratio", b.least_s > 0.0 ? planned / b.least_s : 1.0}};
  };
  report["least_time"] = {
      {"all", least(outcome.bounds, outcome.time_s)},
      {"print", least(outcome.print_bounds, time_of(planner::MoveKind::print))}};
  report["time_s"] = {
      {"print", time_of(planner::MoveKind::print)},
      {"travel", time_of(planner::MoveKind::travel)},
      {"retract_prime", time_of(planner::MoveKind::retract) + time_of(planner::MoveKind::prime)}};
  report["filament_mm"] = {{"model", s.filament_mm[0]}, {"support", s.filament_mm[1]}};
  report["planning_time_s"] = planning_time_s;
  if (outcome.board) {
    const BoardRun& b = *outcome.board;
    report["simulation"] = {{"finished", b.finished},
                            {"board_time_s", b.board_time_s},
                            {"heater_wait_s", b.heater_wait_s},
                            {"lines", b.lines},
                            {"commands_executed", b.commands_executed},
                            {"underruns", b.underruns},
                            {"resends", b.resends},
                            {"limit_errors", b.limit_errors},
                            {"baud", b.baud}};
  }
  report["warnings"] = {{"head_collisions_unavoidable", s.head_collisions_unavoidable},
                        {"repaired_normals", s.repaired_normals},
                        {"flipped_normals", s.flipped_normals}};
  return dump_json(report, 2) + "\n";
}

int write_reports(const profile::MachineProfile& profile, const PlanRequest& request,
                  const PlanOutcome& outcome, std::ostream& err) {
  // The directory first: `--report DIR` puts the JSON report inside it.
  if (request.report_dir && outcome.dry_run) {
    std::string error;
    if (!outcome.dry_run->write(*request.report_dir, request, outcome, error)) {
      err << error << "\n";
      return 1;
    }
  }
  if (request.report_out) {
    std::ofstream report(*request.report_out, std::ios::trunc);
    report << plan_report_json(profile, request, outcome);
    if (!report) {
      err << fmt::format("{}: cannot write the report\n", request.report_out->string());
      return 1;
    }
  }
  return 0;
}

int plan_job(const profile::MachineProfile& profile, const PlanRequest& request, std::ostream& out,
             std::ostream& err, PlanOutcome* outcome_out) {
  const auto started = std::chrono::steady_clock::now();
  std::vector<Diagnostic> errors;
  std::unique_ptr<planner::JobSource> job = open_job(profile, request, errors);
  if (!job) {
    err << format_diagnostics(errors);
    return 1;
  }
  // Written beside the target and renamed at the end, so a failed plan leaves no G-code.
  const std::filesystem::path partial = request.gcode_out.string() + ".partial";
  std::ofstream gcode(partial, std::ios::binary | std::ios::trunc);
  if (!gcode) {
    err << fmt::format("{}: cannot write the G-code\n", partial.string());
    return 1;
  }
  planner::GcodeWriter writer(profile, gcode);
  DryRunOptions dry_run_options;
  dry_run_options.view_azimuth_deg = request.view_azimuth_deg;
  dry_run_options.view_elevation_deg = request.view_elevation_deg;
  dry_run_options.layers = request.preview_layers;
  auto recorder = std::make_shared<DryRunRecorder>(profile, dry_run_options);
  FanOutSink fan_out(writer, *recorder);
  planner::MoveSink& timed_sink =
      request.report_dir ? static_cast<planner::MoveSink&>(fan_out) : writer;
  planner::TrajectoryTiming timing(profile, timed_sink);
  std::ofstream trajectory_csv;
  if (request.trajectory_out) {
    trajectory_csv.open(*request.trajectory_out, std::ios::trunc);
    if (!trajectory_csv) {
      err << fmt::format("{}: cannot write the trajectory\n", request.trajectory_out->string());
      return 1;
    }
    timing.sample_to(trajectory_csv, request.trajectory_step_s);
  }
  planner::Planner planner(profile, timing);
  // Only the dry-run report (--report DIR) reads each move's tip error and deviation.
  planner.set_move_tip_errors(request.report_dir.has_value());
  planner.set_move_deviations(request.report_dir.has_value());
  writer.begin(request.job.filename().string());
  planner::Layer layer;
  bool ok = true;
  for (std::size_t i = 0; i < job->layer_count(); ++i) {
    if (!job->next(layer, errors)) {
      ok = false;
      continue;  // read on: report every bad layer in one pass
    }
    if (ok && !planner.plan_layer(layer, errors)) ok = false;
  }
  if (ok) {
    planner.finish();
    timing.finish();
    writer.end();
  }
  gcode.close();
  if (!ok || !gcode) {
    std::filesystem::remove(partial);
    err << format_diagnostics(errors);
    if (errors.empty()) err << fmt::format("{}: writing the G-code failed\n", partial.string());
    return 1;
  }
  std::filesystem::rename(partial, request.gcode_out);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  const planner::PlanStatistics& s = planner.statistics();
  PlanOutcome outcome;
  outcome.stats = s;
  outcome.time_s = timing.total_time_s();
  outcome.planning_time_s = seconds;
  outcome.gcode_lines = writer.lines();
  outcome.bounds = timing.bounds();
  outcome.print_bounds = timing.bounds(planner::MoveKind::print);
  for (std::size_t k = 0; k < outcome.time_by_kind.size(); ++k) {
    outcome.time_by_kind[k] = timing.time_s(static_cast<planner::MoveKind>(k));
  }
  if (request.report_dir) outcome.dry_run = std::move(recorder);
  if (!request.defer_reports && write_reports(profile, request, outcome, err) != 0) return 1;
  if (outcome_out) *outcome_out = outcome;
  out << fmt::format(
      "planned {} waypoints in {} layers: {} moves, {} breaks, {} tool changes, max normal "
      "deviation "
      "{:.2f} deg (p99 {:.2f}), max tip error {:.4f} mm, estimated {:.0f} s (least possible "
      "{:.0f} s: {:.0f} s velocity-limited + {:.0f} s forced acceleration), in {:.2f} s\n",
      s.waypoints, s.layers, s.moves, s.breaks, s.tool_changes,
      s.deviation.max() / kRadiansPerDegree, s.deviation.percentile(0.99) / kRadiansPerDegree,
      s.max_tip_error_mm, outcome.time_s, outcome.bounds.least_s, outcome.bounds.velocity_limited_s,
      outcome.bounds.least_s - outcome.bounds.velocity_limited_s, seconds);
  return 0;
}

}  // namespace trunnion::host
