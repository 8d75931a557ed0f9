#include "host/plan_command.hpp"

#include <fmt/format.h>

#include <chrono>
#include <fstream>
#include <memory>
#include <numbers>

#include "planner/gcode_job.hpp"
#include "planner/gcode_writer.hpp"
#include "planner/native_job.hpp"
#include "planner/waypoint_job.hpp"

namespace trunnion::host {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;

std::unique_ptr<planner::JobSource> open_job(const PlanRequest& request,
                                             std::vector<Diagnostic>& errors) {
  if (planner::is_gcode_file(request.job)) {
    planner::GcodeJobOptions options;
    options.translation_mm = request.translation_mm;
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

std::string json_string(const std::string& text) {
  std::string quoted = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') quoted += '\\';
    if (static_cast<unsigned char>(c) < 0x20) {
      quoted += fmt::format("\\u{:04x}", c);
      continue;
    }
    quoted += c;
  }
  return quoted + "\"";
}

}  // namespace

std::string plan_report_json(const profile::MachineProfile& profile, const PlanRequest& request,
                             const planner::PlanStatistics& s, double planning_time_s,
                             std::uint64_t gcode_lines) {
  return fmt::format(
      "{{\n"
      "  \"job\": {},\n  \"profile\": {},\n  \"gcode\": {},\n"
      "  \"waypoints\": {},\n  \"layers\": {},\n  \"moves\": {},\n  \"print_moves\": {},\n"
      "  \"gcode_lines\": {},\n  \"travels\": {},\n  \"breaks\": {},\n  \"tool_changes\": {},\n"
      "  \"singular_waypoints\": {},\n  \"repaired_normals\": {},\n  \"flipped_normals\": {},\n"
      "  \"normal_deviation_deg\": {{ \"max\": {:.4f}, \"p99\": {:.4f}, \"p50\": {:.4f}, "
      "\"bound\": {:.4f} }},\n"
      "  \"max_tip_error_mm\": {:.6f},\n  \"tip_tolerance_mm\": {},\n"
      "  \"rotary_travel_deg\": {:.1f},\n  \"estimated_time_s\": {:.2f},\n"
      "  \"filament_mm\": {{ \"model\": {:.2f}, \"support\": {:.2f} }},\n"
      "  \"planning_time_s\": {:.3f}\n"
      "}}\n",
      json_string(request.job.string()), json_string(profile.name),
      json_string(request.gcode_out.string()), s.waypoints, s.layers, s.moves, s.print_moves,
      gcode_lines, s.travels, s.breaks, s.tool_changes, s.singular_waypoints, s.repaired_normals,
      s.flipped_normals, s.deviation.max() / kDegree, s.deviation.percentile(0.99) / kDegree,
      s.deviation.percentile(0.5) / kDegree, profile.planning.max_normal_deviation_rad / kDegree,
      s.max_tip_error_mm, profile.planning.tip_tolerance_mm, s.rotary_travel_rad / kDegree,
      s.estimated_time_s, s.filament_mm[0], s.filament_mm[1], planning_time_s);
}

int plan_job(const profile::MachineProfile& profile, const PlanRequest& request, std::ostream& out,
             std::ostream& err) {
  const auto started = std::chrono::steady_clock::now();
  std::vector<Diagnostic> errors;
  std::unique_ptr<planner::JobSource> job = open_job(request, errors);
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
  planner::Planner planner(profile, writer);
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
  if (request.report_out) {
    std::ofstream report(*request.report_out, std::ios::trunc);
    report << plan_report_json(profile, request, s, seconds, writer.lines());
    if (!report) {
      err << fmt::format("{}: cannot write the report\n", request.report_out->string());
      return 1;
    }
  }
  out << fmt::format(
      "planned {} waypoints in {} layers: {} moves, {} breaks, {} tool changes, max normal "
      "deviation "
      "{:.2f} deg (p99 {:.2f}), max tip error {:.4f} mm, estimated {:.0f} s, in {:.2f} s\n",
      s.waypoints, s.layers, s.moves, s.breaks, s.tool_changes, s.deviation.max() / kDegree,
      s.deviation.percentile(0.99) / kDegree, s.max_tip_error_mm, s.estimated_time_s, seconds);
  return 0;
}

}  // namespace trunnion::host
