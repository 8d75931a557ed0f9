// One waypoint layer file's text through the parser WaypointJob::next() uses: any bytes give
// either a layer whose normals are all unit vectors, or diagnostics, never a crash.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "jobs/waypoint_job.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::planner::WaypointJobOptions options;
  // The first byte picks the frame and tool, so both paths are explored.
  options.y_up = size > 0 && (data[0] & 1) != 0;
  trunnion::planner::Layer layer;
  layer.file = "fuzz/1.txt";
  layer.tool = size > 0 && (data[0] & 2) != 0 ? trunnion::planner::Tool::support
                                              : trunnion::planner::Tool::model;
  std::vector<trunnion::Diagnostic> errors;
  const bool ok = trunnion::planner::parse_waypoint_layer(text, options, layer, errors);
  if (ok != errors.empty()) __builtin_trap();
  if (ok) {
    if (layer.waypoints.empty() || !layer.waypoints.front().travel_before) __builtin_trap();
    for (const auto& w : layer.waypoints) {
      if (!w.position_mm.allFinite() || std::abs(w.normal.norm() - 1.0) > 1e-9) __builtin_trap();
    }
  }
  return 0;
}
