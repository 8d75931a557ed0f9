// Time-parameterisation of a joint path: straight joint-space segments, each joint within
// its velocity and acceleration limits, the tip within its feed, with lookahead over a
// bounded window so that arbitrarily long paths stream in constant memory.
//
// The path parameter is "normalised length" λ: a segment's λ-length is the least time its
// joints can take at their max velocities (max_j |Δq_j| / v_max_j), so the path speed
// w = dλ/dt ≤ 1 keeps every joint within its velocity limit by construction. The tip feed
// caps w further, accelerations become a per-segment cap on dw/dt, and at each junction the
// joint velocities may change at once by at most each joint's max_jerk ("classic jerk",
// as Marlin and Klipper's square corner velocity do), which caps w there.
#pragma once

#include <array>
#include <cstddef>
#include <functional>
#include <vector>

#include "motion/front_queue.hpp"
#include "motion/limits.hpp"

namespace trunnion::motion {

using JointVector = std::array<double, kJointCount>;

struct TrajectoryLimits {
  JointVector max_velocity{};      // mm/s, rad/s
  JointVector max_acceleration{};  // mm/s², rad/s²
  JointVector max_jerk{};          // allowed instant velocity change at a junction
};

// Each joint's max_jerk, or where that is 0 `jerk_fraction` of its max velocity.
TrajectoryLimits trajectory_limits(const MachineLimits& limits, double jerk_fraction = 0.05);

struct PathSegment {
  JointVector delta{};            // joint displacement
  double tip_length_mm = 0.0;     // part-frame tip path, for the feed ceiling
  double feed_mm_s = 0.0;         // tip feed ceiling; 0 for none
  double fixed_duration_s = 0.0;  // for moves without joint motion (retract, prime): as is
  bool stop_after = false;        // exact stop at the end (breaks, tool changes, travel ends)
  std::size_t id = 0;             // the caller's, handed back
};

struct TimedSegment {
  std::size_t id = 0;
  double duration_s = 0.0;
  double length = 0.0;        // λ
  double entry_speed = 0.0;   // w at the start
  double peak_speed = 0.0;    // w while cruising
  double exit_speed = 0.0;    // w at the end
  double acceleration = 0.0;  // |dw/dt| while speeding up or slowing down
  // Lower bounds on this segment's time in any plan within the same limits (docs/trajectory.md):
  double velocity_limited_s = 0.0;  // at its ceiling throughout, as if acceleration were free
  double least_at_stops_s = 0.0;    // from and to rest at the exact stops it touches
  double least_s = 0.0;             // and within the junction caps and neighbours' ceilings
};

// The least time over length λ with w within `ceiling`, |dw/dt| within `acceleration`,
// entering at no more than `entry` and leaving at no more than `exit`: the fastest trapezoid
// between the highest entry and exit speeds that can still be joined within the length.
// The per-segment lower bounds of TimedSegment are this with the caps there.
double least_time(double length, double entry, double exit, double ceiling, double acceleration);

// Where along a timed segment (fraction of λ) the path is `t` seconds after its start.
double fraction_at(const TimedSegment& segment, double t);
// The path speed w there.
double speed_at(const TimedSegment& segment, double t);

class TrajectoryPlanner {
 public:
  // `window`: how many segments are held for lookahead; 0 holds the whole path (offline).
  TrajectoryPlanner(const TrajectoryLimits& limits, std::size_t window,
                    std::function<void(const TimedSegment&)> on_ready);

  void push(const PathSegment& segment);
  // The path ends: everything left is timed, coming to rest at the end.
  void flush();

  std::size_t pending() const { return segments_.size(); }

 private:
  // What the planning needs of a pushed segment (its delta is spent once pushed).
  struct Pending {
    double fixed_duration_s = 0.0;
    std::size_t id = 0;
    bool stop_after = false;
    double length = 0.0;   // λ
    double ceiling = 1.0;  // max w
    double acceleration = 0.0;
    double junction = 0.0;   // max w entering from the previous segment
    double entry = 0.0;      // planned w at the start
    bool after_stop = true;  // an exact stop (or the path's start) before it
  };

  void plan();
  void release_front(double exit_speed);
  // The k-th pending segment from the front.
  Pending& at(std::size_t k) { return segments_[k]; }

  TrajectoryLimits limits_;
  std::size_t window_;
  std::function<void(const TimedSegment&)> on_ready_;
  // The window, contiguous for the backward pass.
  FrontQueue<Pending> segments_;
  double entry_of_front_ = 0.0;   // fixed: the exit speed of the last released segment
  double ceiling_of_last_ = 0.0;  // the last released segment's ceiling (0 when it stopped)
  JointVector last_direction_{};
  bool have_last_direction_ = false;
  // Whether X, Y and Z share one limit and the two rotaries another (positive ones), for each
  // of velocity, acceleration and jerk: push() then divides once a group (trajectory.cpp).
  bool velocity_paired_ = false;
  bool acceleration_paired_ = false;
  bool jerk_paired_ = false;
};

}  // namespace trunnion::motion
