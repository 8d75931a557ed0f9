#include "drivers/board_profile.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

#include "motion/units.hpp"

namespace trunnion::drivers {
using motion::kRadiansPerDegree;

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

GrblStreamerConfig grbl_streamer_config(const profile::MachineProfile& profile) {
  GrblStreamerConfig config;
  config.receive_buffer_bytes = profile.board.rx_buffer_bytes - 1;  // as grbl's ring keeps one
  config.mpos_axes =
      std::string("XYZ") + profile::tilt_letter(profile) + "C" + profile.board.extruder_axes;
  return config;
}

std::vector<GrblSettingNeed> grbl_settings_needed(const profile::MachineProfile& profile) {
  std::vector<GrblSettingNeed> needs;
  const std::string letters = std::string("XYZ") + profile::tilt_letter(profile) + "C";
  const char* names[] = {"x", "y", "z", profile::tilt_letter(profile) == 'A' ? "a" : "b", "c"};
  for (std::size_t k = 0; k < letters.size(); ++k) {
    const motion::JointLimits& joint = profile.limits.joint[k];
    const bool rotary = k >= 3;
    const double scale =
        rotary ? 1.0 / kRadiansPerDegree : 1.0;  // grblHAL's rotary units are degrees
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
