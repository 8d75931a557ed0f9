// The simulated boards configured like a profile's machine: soft limits, acceleration,
// endstops, tilt letter and receive buffer (the boards themselves never see a profile).
#pragma once

#include "machine_profiles/profile.hpp"
#include "sim/grbl_board.hpp"
#include "sim/line_board.hpp"

namespace trunnion::sim {

// The line-protocol board (Marlin, or RepRapFirmware where the dialect says so).
BoardConfig board_config(const profile::MachineProfile& profile);
BoardConfig board_config(const profile::MachineProfile& profile, profile::Dialect dialect);
// The grblHAL board: the tilt letter and the linear acceleration (grbl has one per axis;
// ours one for all).
GrblBoardConfig grbl_board_config(const profile::MachineProfile& profile);

}  // namespace trunnion::sim
