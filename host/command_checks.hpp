// The checks every command passes before the board hears it, whichever path it came by (jog,
// the `gcode` method, the console, the virtual port, `trunnion stream`, a printing job): the
// printer's state, homed axes, the soft limits of all five joints over the whole move, and
// the extrusion rate against the extruder's max_volumetric_flow. Pure: no I/O. G-code units
// (mm, degrees, mm/min) as on the wire; docs/operator.md lists what is refused.
#pragma once

#include <string>
#include <string_view>

#include "host/machine_position.hpp"
#include "host/printer_state.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::host {

// Who asks: the operator (jog, gcode, console, virtual port) or a job (print, stream).
enum class CommandSource { operator_command, job };

// Empty when the printer's state lets `source` send commands that move it; else why not.
std::string check_printer_state(PrinterState state, CommandSource source);

class CommandChecker {
 public:
  // `tolerance`: the fraction by which a job's rounded words may seem to exceed the flow
  // limit (a planned job was checked exactly by the planner).
  explicit CommandChecker(const profile::MachineProfile& profile, double flow_tolerance = 0.0);

  // Empty when `command` (no N, checksum or comment) may go to a board in the state `at`;
  // else what is wrong, naming the axis and the limit. `at` is the board-confirmed state,
  // or for a sequence (a script, a file, a job) the state after the commands before.
  std::string check(std::string_view command, const GcodePositionTracker& at) const;

  // check() and, when it passes, `at` fed the command: the state once the board took it.
  std::string check_and_follow(std::string_view command, GcodePositionTracker& at) const;

 private:
  std::string check_move(std::string_view command, const GcodePositionTracker& at) const;

  const profile::MachineProfile& profile_;
  double flow_tolerance_;
  char tilt_;
};

}  // namespace trunnion::host
