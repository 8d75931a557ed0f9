// The joint-space program: what the planner hands to the G-code writer (and, later, the
// trajectory planner). One Move is one straight line in joint space.
#pragma once

#include <cstdint>

#include "jobs/job.hpp"
#include "motion/kinematics.hpp"

namespace trunnion::planner {

enum class MoveKind : std::uint8_t {
  print,        // extruding along the part-frame path
  travel,       // nozzle up and over, no extrusion
  retract,      // filament only, backwards
  prime,        // filament only, forwards
  tool_change,  // switch to `tool`: park, heat, select; `end` is unchanged
};

struct Move {
  MoveKind kind = MoveKind::print;
  Tool tool = Tool::model;
  motion::JointPosition end;
  double extrusion_mm = 0.0;   // filament fed during the move (negative: retract)
  double tip_length_mm = 0.0;  // part-frame tip path length (print moves)
  double duration_s =
      0.0;  // planned: within every joint's velocity (and, once timed, acceleration) limit
  std::uint32_t layer = 0;
  double feed_mm_s = 0.0;  // the feature's tip feed (print) or the travel feed; a ceiling
  // For reports (host/dry_run_report): where the move comes from and what it cost.
  int source_line = 0;         // the waypoint being planned when the move was emitted
  bool singular = false;       // print move to a waypoint inside the singular cone
  bool after_break = false;    // the first travel move after a section broke
  double tip_error_mm = 0.0;   // print: worst distance at the samples (or NaN: plan.hpp)
  double deviation_rad = 0.0;  // realised vs requested nozzle axis of that waypoint
  // The planned cruise speed over the mean (≥ 1): a firmware that plans its own acceleration
  // from F (Klipper) is given the cruise speed, the others the mean.
  double peak_over_mean_speed = 1.0;
};

}  // namespace trunnion::planner
