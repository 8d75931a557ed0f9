// The line streamers configured for the profile's board: receive buffer, dialect, and the
// grblHAL settings its jobs need.
#pragma once

#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::drivers {

// The line streamer for the profile's board: bytes in flight within its receive buffer.
StreamerConfig streamer_config(const profile::MachineProfile& profile);
StreamerConfig streamer_config(const profile::MachineProfile& profile, profile::Dialect dialect);
GrblStreamerConfig grbl_streamer_config(const profile::MachineProfile& profile);
// The `$$` settings a grblHAL board needs for the profile's jobs, in its axis order (X Y Z,
// the tilt, C, the extruder axes): $110.. max rate at least each joint's max_velocity,
// $120.. acceleration at least its max_acceleration, $130.. travel at least its range
// (not for a continuous C); an extruder axis's rate at least its retract speed.
std::vector<GrblSettingNeed> grbl_settings_needed(const profile::MachineProfile& profile);

}  // namespace trunnion::drivers
