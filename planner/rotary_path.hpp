// Choosing the rotary joints along one toolpath section (no travel inside it).
//
// The nozzle may deviate from the requested axis by up to the profile's bound, so each
// waypoint admits an interval of C (the whole turn where the axis is within the bound of
// vertical). Within these intervals the path of C is chosen so that, where it can, C turns
// no faster than the tip feed lets it for free (rotation budget = C's max velocity times the
// move's time at feed), and otherwise as little as it must. The tilt then follows from C
// exactly (the best tilt for that C). After each pass near vertical the branch, (T, C) or
// (-T, C+180°), is chosen again by what it costs to get there.
#pragma once

#include <span>
#include <vector>

#include "jobs/job.hpp"
#include "motion/kinematics.hpp"
#include "motion/limits.hpp"

namespace trunnion::planner {

struct RotaryChoice {
  motion::RotaryAngles rotary;  // the joints with their sines, for the planner's kinematics
  Eigen::Vector3d realised_axis = Eigen::Vector3d::UnitZ();  // motion::realised_axis of rotary
  double deviation_rad = 0.0;  // realised axis vs requested (NaN unless deviation_angles)
  double cos_deviation = 1.0;  // its cosine: the realised and requested axes' dot, clamped
  bool singular = false;       // requested axis within the singular cone
};

struct RotaryPathOptions {
  double max_deviation_rad = 0.0;
  double singular_cone_rad = 0.0;
  double feed_mm_s = 25.0;
  motion::JointLimits tilt;
  motion::JointLimits c;
  // Whether each choice carries deviation_rad. Without, the cosine alone (a histogram bins it
  // from the cosine, DeviationHistogram::add_cosine) and one acos a waypoint fewer.
  bool deviation_angles = true;
  // Every tilt gate computed exactly before the tilt's string runs, and C's sines taken at
  // every waypoint: the plain computation, which the bounded gates and the sines reused along
  // a flat C must reproduce bit for bit (tests compare the two).
  bool exact_tilt_gates = false;
};

struct RotaryPath {
  std::vector<RotaryChoice> choices;  // one per waypoint of the section
  // Index of the first waypoint that could not continue the section (C would flip or leave
  // its limits, or the tilt its limits): the section must break there. size() when none.
  std::size_t break_at = 0;
};

// `c_start_rad` is where C is when the section starts (the previous section's end).
RotaryPath choose_rotaries(const motion::MachineGeometry& geometry,
                           std::span<const Waypoint> section, double c_start_rad,
                           const RotaryPathOptions& options);

}  // namespace trunnion::planner
