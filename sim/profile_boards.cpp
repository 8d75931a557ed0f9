#include "sim/profile_boards.hpp"

#include <cmath>
#include <numbers>

#include "motion/units.hpp"

namespace trunnion::sim {
using motion::kDegreesPerRadian;

BoardConfig board_config(const profile::MachineProfile& profile) {
  return board_config(profile, profile.board.dialect);
}

BoardConfig board_config(const profile::MachineProfile& profile, profile::Dialect dialect) {
  BoardConfig config;
  config.tilt_letter = profile::tilt_letter(profile);
  const bool rotary = profile.geometry.type != motion::KinematicsType::cartesian;
  for (std::size_t k = 0; k < 5; ++k) {
    const motion::JointLimits& joint = profile.limits.joint[k];
    // Profiles keep rotary joints in radians; the board speaks degrees, as G-code does.
    const double scale = k < 3 ? 1.0 : kDegreesPerRadian;
    AxisRange& range = config.soft_limits[k];
    range.limited = (k < 3 || rotary) && !joint.continuous && std::isfinite(joint.min) &&
                    std::isfinite(joint.max);
    if (range.limited) {
      range.min = joint.min * scale;
      range.max = joint.max * scale;
    }
  }
  // Endstops: X and Y at their minimum, Z at its top, the rotaries at zero.
  const auto at = [&](std::size_t k, bool top) {
    const motion::JointLimits& joint = profile.limits.joint[k];
    const double value = top ? joint.max : joint.min;
    return std::isfinite(value) ? value : 0.0;
  };
  config.home_position = {at(0, false), at(1, false), at(2, true), 0.0, 0.0, 0.0};
  const double linear = profile.limits.joint[0].max_acceleration;
  if (linear > 0.0) config.linear_acceleration_mm_s2 = linear;
  const double rotary_accel = profile.limits.joint[3].max_acceleration * kDegreesPerRadian;
  if (rotary && rotary_accel > 0.0) config.rotary_acceleration_deg_s2 = rotary_accel;
  config.extruders = profile.support_extruder ? 2 : 1;
  config.rx_buffer_bytes = profile.board.rx_buffer_bytes;
  if (dialect == profile::Dialect::reprapfirmware) return reprapfirmware_board(config);
  return config;
}

GrblBoardConfig grbl_board_config(const profile::MachineProfile& profile) {
  GrblBoardConfig config;
  config.tilt_letter = profile::tilt_letter(profile);
  const double linear = profile.limits.joint[0].max_acceleration;
  if (linear > 0.0) config.acceleration = linear;
  config.rx_buffer_bytes = profile.board.rx_buffer_bytes;
  config.extruder_letters = profile.board.extruder_axes;
  config.home_position = board_config(profile).home_position;
  return config;
}

}  // namespace trunnion::sim
