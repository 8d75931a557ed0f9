// The simulated board configured like the profile's machine: soft limits, acceleration,
// endstops and tilt letter (hal/sim cannot see profiles; drivers sits above both).
#pragma once

#include "hal/sim/marlin_board.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::drivers {

hal::sim::BoardConfig simulated_board_config(const profile::MachineProfile& profile);

}  // namespace trunnion::drivers
