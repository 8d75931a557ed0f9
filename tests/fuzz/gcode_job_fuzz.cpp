// Planar G-code text through the reader GcodeJob uses: any bytes give either layers of
// well-formed waypoints (finite, +Z normals, positive finite bead sizes) or diagnostics, never
// a crash.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "jobs/gcode_job.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const trunnion::planner::GcodeParse result =
      trunnion::planner::parse_gcode(text, {}, "fuzz.gcode");
  if (!result.errors.empty() && !result.layers.empty()) __builtin_trap();
  for (std::size_t i = 0; i < result.layers.size(); ++i) {
    const auto& layer = result.layers[i];
    if (layer.index != i || layer.waypoints.size() < 2) __builtin_trap();
    if (!layer.waypoints.front().travel_before) __builtin_trap();
    for (const auto& w : layer.waypoints) {
      if (!w.position_mm.allFinite() || w.normal != Eigen::Vector3d::UnitZ()) __builtin_trap();
      if (!std::isfinite(w.height_mm) || w.height_mm <= 0.0) __builtin_trap();
      if (!w.travel_before && (!std::isfinite(w.width_mm) || w.width_mm <= 0.0)) __builtin_trap();
    }
  }
  return 0;
}
