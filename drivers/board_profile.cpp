#include "drivers/board_profile.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

namespace trunnion::drivers {

hal::sim::BoardConfig simulated_board_config(const profile::MachineProfile& profile) {
  return simulated_board_config(profile, profile.board.dialect);
}

hal::sim::BoardConfig simulated_board_config(const profile::MachineProfile& profile,
                                             profile::Dialect dialect) {
  constexpr double kDegree = 180.0 / std::numbers::pi;
  hal::sim::BoardConfig config;
  config.tilt_letter = profile::tilt_letter(profile);
  const bool rotary = profile.geometry.type != motion::KinematicsType::cartesian;
  for (std::size_t k = 0; k < 5; ++k) {
    const motion::JointLimits& joint = profile.limits.joint[k];
    // Profiles keep rotary joints in radians; the board speaks degrees, as G-code does.
    const double scale = k < 3 ? 1.0 : kDegree;
    hal::sim::AxisRange& range = config.soft_limits[k];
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
  const double rotary_accel = profile.limits.joint[3].max_acceleration * kDegree;
  if (rotary && rotary_accel > 0.0) config.rotary_acceleration_deg_s2 = rotary_accel;
  config.extruders = profile.support_extruder ? 2 : 1;
  config.rx_buffer_bytes = profile.board.rx_buffer_bytes;
  if (dialect == profile::Dialect::reprapfirmware) return hal::sim::reprapfirmware_board(config);
  return config;
}

StreamerConfig streamer_config(const profile::MachineProfile& profile) {
  return streamer_config(profile, profile.board.dialect);
}

StreamerConfig streamer_config(const profile::MachineProfile& profile, profile::Dialect dialect) {
  StreamerConfig config;
  // A ring buffer keeps one byte free; what overflows it is lost and costs a resend.
  config.receive_buffer_bytes = profile.board.rx_buffer_bytes - 1;
  if (dialect == profile::Dialect::reprapfirmware) return reprapfirmware_streamer(config);
  return config;
}

hal::sim::GrblBoardConfig simulated_grbl_config(const profile::MachineProfile& profile) {
  hal::sim::GrblBoardConfig config;
  config.tilt_letter = profile::tilt_letter(profile);
  const double linear = profile.limits.joint[0].max_acceleration;
  if (linear > 0.0) config.acceleration = linear;
  config.rx_buffer_bytes = profile.board.rx_buffer_bytes;
  config.extruder_letters = profile.board.extruder_axes;
  config.home_position = simulated_board_config(profile).home_position;
  return config;
}

GrblStreamerConfig grbl_streamer_config(const profile::MachineProfile& profile) {
  GrblStreamerConfig config;
  config.receive_buffer_bytes = profile.board.rx_buffer_bytes - 1;  // as grbl's ring keeps one
  config.mpos_axes =
      std::string("XYZ") + profile::tilt_letter(profile) + "C" + profile.board.extruder_axes;
  return config;
}

std::vector<GrblSettingNeed> grbl_settings_needed(const profile::MachineProfile& profile) {
  std::vector<GrblSettingNeed> needs;
  constexpr double kDegree = std::numbers::pi / 180.0;
  const std::string letters = std::string("XYZ") + profile::tilt_letter(profile) + "C";
  const char* names[] = {"x", "y", "z", profile::tilt_letter(profile) == 'A' ? "a" : "b", "c"};
  for (std::size_t k = 0; k < letters.size(); ++k) {
    const motion::JointLimits& joint = profile.limits.joint[k];
    const bool rotary = k >= 3;
    const double scale = rotary ? 1.0 / kDegree : 1.0;  // grblHAL's rotary units are degrees
    const char* unit = rotary ? "°" : "mm";
    const int axis = static_cast<int>(k);
    if (joint.max_velocity > 0.0) {
      needs.push_back({110 + axis, joint.max_velocity * scale * 60.0,
                       fmt::format("{} max rate ({}/min) for joints.{}.max_velocity {:g} {}/s",
                                   letters[k], unit, names[k], joint.max_velocity * scale, unit)});
    }
    if (joint.max_acceleration > 0.0) {
      needs.push_back(
          {120 + axis, joint.max_acceleration * scale,
           fmt::format("{} acceleration ({}/s²) for joints.{}.max_acceleration {:g} {}/s²",
                       letters[k], unit, names[k], joint.max_acceleration * scale, unit)});
    }
    if (!joint.continuous && std::isfinite(joint.min) && std::isfinite(joint.max)) {
      needs.push_back({130 + axis, (joint.max - joint.min) * scale,
                       fmt::format("{} max travel ({}) for joints.{} from {:g} to {:g}", letters[k],
                                   unit, names[k], joint.min * scale, joint.max * scale)});
    }
  }
  const std::string& extruders = profile.board.extruder_axes;
  for (std::size_t i = 0; i < extruders.size() && i < 2; ++i) {
    const profile::Extruder& extruder =
        i == 1 && profile.support_extruder ? *profile.support_extruder : profile.model_extruder;
    if (i == 1 && !profile.support_extruder) break;
    const int axis = static_cast<int>(letters.size() + i);
    needs.push_back(
        {110 + axis, extruder.retract_speed_mm_s * 60.0,
         fmt::format("{} max rate (mm/min) for the {} extruder's retract speed {:g} "
                     "mm/s",
                     extruders[i], i == 0 ? "model" : "support", extruder.retract_speed_mm_s)});
  }
  return needs;
}

}  // namespace trunnion::drivers
