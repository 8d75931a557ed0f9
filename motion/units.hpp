// Angle units. Inside, angles are radians; degrees exist only at the edges (profiles, G-code,
// CLI text, reports), converted with these.
#pragma once

#include <numbers>

namespace trunnion::motion {

inline constexpr double kRadiansPerDegree = std::numbers::pi / 180.0;
inline constexpr double kDegreesPerRadian = 180.0 / std::numbers::pi;

}  // namespace trunnion::motion
