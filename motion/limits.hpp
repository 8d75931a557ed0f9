// Per-joint motion limits, in the joint's internal unit (mm or rad).
#pragma once

#include <array>
#include <cstddef>
#include <limits>

namespace trunnion::motion {

enum class Joint : std::size_t { x = 0, y, z, tilt, c };
inline constexpr std::size_t kJointCount = 5;

struct JointLimits {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool continuous = false;        // a rotary joint without end stops: min and max do not apply
  double max_velocity = 0.0;      // unit/s
  double max_acceleration = 0.0;  // unit/s²
  // How much the joint's velocity may change at once at a junction between two moves
  // (classic jerk), unit/s; 0 for the default, 5% of max_velocity (motion::trajectory_limits).
  double max_jerk = 0.0;

  bool contains(double value) const { return continuous || (value >= min && value <= max); }
};

struct MachineLimits {
  std::array<JointLimits, kJointCount> joint;

  const JointLimits& operator[](Joint j) const { return joint[static_cast<std::size_t>(j)]; }
  JointLimits& operator[](Joint j) { return joint[static_cast<std::size_t>(j)]; }
};

}  // namespace trunnion::motion
