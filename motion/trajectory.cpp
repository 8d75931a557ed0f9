#include "motion/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "motion/square_root.hpp"

namespace trunnion::motion {
namespace {

constexpr double kTiny = 1e-12;

// Duration of a trapezoid in w over length λ: from `entry` up to at most `ceiling` and down
// to `exit` at `acceleration`.
TimedSegment time_segment(double length, double entry, double exit, double ceiling,
                          double acceleration) {
  TimedSegment t;
  t.length = length;
  t.entry_speed = entry;
  t.exit_speed = exit;
  t.acceleration = acceleration;
  // min(ceiling, sqrt(reachable²)): the ceiling nearly always (square_root.hpp).
  const double reachable2 =
      std::max(0.0, (2.0 * acceleration * length + entry * entry + exit * exit) / 2.0);
  const double peak = std::max({min_with_square_root(ceiling, reachable2), entry, exit});
  t.peak_speed = peak;
  const double up = (peak * peak - entry * entry) / (2.0 * acceleration);
  const double down = (peak * peak - exit * exit) / (2.0 * acceleration);
  const double cruise = std::max(0.0, length - up - down);
  t.duration_s = (peak - entry) / acceleration + (peak - exit) / acceleration +
                 (peak > kTiny ? cruise / peak : 0.0);
  return t;
}

}  // namespace

double least_time(double length, double entry, double exit, double ceiling, double acceleration) {
  // Both ends allowed at least the ceiling (a segment inside a smooth path at one feed): the
  // trapezoid below is all cruise at the ceiling, and computes exactly length / ceiling.
  // sqrt(x * x + y) >= x for y >= 0 (sqrt(fl(x * x)) is x in round-to-nearest), so both
  // ends become the ceiling; up, down and both ramps' times are 0 / (a > 0), which is 0, and
  // the duration is 0 + 0 + length / ceiling.
  if (entry >= ceiling && exit >= ceiling && ceiling > kTiny && acceleration > 0.0 &&
      length >= 0.0) {
    return length / ceiling;
  }
  // min({v, ceiling, sqrt(w)}) is min(min(v, ceiling), sqrt(w)) (the first least either way).
  entry = min_with_square_root(std::min(entry, ceiling), exit * exit + 2.0 * acceleration * length);
  exit = min_with_square_root(std::min(exit, ceiling), entry * entry + 2.0 * acceleration * length);
  return time_segment(length, entry, exit, ceiling, acceleration).duration_s;
}

TrajectoryLimits trajectory_limits(const MachineLimits& limits, double jerk_fraction) {
  TrajectoryLimits t;
  for (std::size_t j = 0; j < kJointCount; ++j) {
    t.max_velocity[j] = limits.joint[j].max_velocity;
    t.max_acceleration[j] = limits.joint[j].max_acceleration;
    t.max_jerk[j] = limits.joint[j].max_jerk > 0.0 ? limits.joint[j].max_jerk
                                                   : jerk_fraction * limits.joint[j].max_velocity;
  }
  return t;
}

double fraction_at(const TimedSegment& s, double t) {
  if (s.length <= 0.0 || s.duration_s <= 0.0)
    return std::clamp(t / std::max(s.duration_s, kTiny), 0.0, 1.0);
  const double a = s.acceleration;
  const double t_up = (s.peak_speed - s.entry_speed) / a;
  const double t_down = (s.peak_speed - s.exit_speed) / a;
  const double d_up = (s.peak_speed * s.peak_speed - s.entry_speed * s.entry_speed) / (2.0 * a);
  const double d_down = (s.peak_speed * s.peak_speed - s.exit_speed * s.exit_speed) / (2.0 * a);
  const double t_cruise = std::max(0.0, s.duration_s - t_up - t_down);
  double d = 0.0;
  if (t <= t_up) {
    d = s.entry_speed * t + 0.5 * a * t * t;
  } else if (t <= t_up + t_cruise) {
    d = d_up + s.peak_speed * (t - t_up);
  } else {
    const double u = std::min(t - t_up - t_cruise, t_down);
    d = s.length - d_down + s.peak_speed * u - 0.5 * a * u * u;
  }
  return std::clamp(d / s.length, 0.0, 1.0);
}

double speed_at(const TimedSegment& s, double t) {
  if (s.length <= 0.0 || s.acceleration <= 0.0) return 0.0;
  const double t_up = (s.peak_speed - s.entry_speed) / s.acceleration;
  const double t_down = (s.peak_speed - s.exit_speed) / s.acceleration;
  const double t_cruise = std::max(0.0, s.duration_s - t_up - t_down);
  if (t <= t_up) return s.entry_speed + s.acceleration * t;
  if (t <= t_up + t_cruise) return s.peak_speed;
  return std::max(s.exit_speed, s.peak_speed - s.acceleration * (t - t_up - t_cruise));
}

TrajectoryPlanner::TrajectoryPlanner(const TrajectoryLimits& limits, std::size_t window,
                                     std::function<void(const TimedSegment&)> on_ready)
    : limits_(limits), window_(window), on_ready_(std::move(on_ready)) {
  static_assert(kJointCount == 5);
  const auto paired = [](const JointVector& v) {
    return v[0] > 0.0 && v[0] == v[1] && v[0] == v[2] && v[3] > 0.0 && v[3] == v[4];
  };
  velocity_paired_ = paired(limits_.max_velocity);
  acceleration_paired_ = paired(limits_.max_acceleration);
  jerk_paired_ = paired(limits_.max_jerk);
}

namespace {

// The larger magnitude of X Y Z's and of the rotaries' components.
struct GroupMax {
  double linear;
  double rotary;
};

GroupMax group_max(const JointVector& v) {
  return {std::max({std::abs(v[0]), std::abs(v[1]), std::abs(v[2])}),
          std::max(std::abs(v[3]), std::abs(v[4]))};
}

}  // namespace

void TrajectoryPlanner::push(const PathSegment& path) {
  Pending p;
  p.fixed_duration_s = path.fixed_duration_s;
  p.id = path.id;
  p.stop_after = path.stop_after;
  JointVector direction{};
  // Where joints share a limit, one division serves the group: correctly rounded division
  // is monotone in each operand, so fl(x / v) over the group is largest at the largest x,
  // and fl(a / x) least there (for the acceleration and junction caps, among the x above
  // kTiny: the largest is one of them if any is). The same doubles as one division a joint,
  // whose max and min (no NaN: the deltas are finite) do not depend on the order.
  const JointVector& delta = path.delta;
  const bool finite = std::isfinite(delta[0] + delta[1] + delta[2] + delta[3] + delta[4]);
  const GroupMax steps = group_max(delta);
  if (velocity_paired_ && finite) {
    p.length = std::max(
        {0.0, steps.linear / limits_.max_velocity[0], steps.rotary / limits_.max_velocity[3]});
  } else {
    for (std::size_t j = 0; j < kJointCount; ++j) {
      p.length = std::max(p.length, std::abs(delta[j]) / limits_.max_velocity[j]);
    }
  }
  const bool moves = p.length > kTiny && path.fixed_duration_s <= 0.0;
  if (moves) {
    p.ceiling = 1.0;
    if (path.feed_mm_s > 0.0 && path.tip_length_mm > kTiny) {
      p.ceiling = std::min(1.0, path.feed_mm_s * p.length / path.tip_length_mm);
    }
    p.acceleration = std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < kJointCount; ++j) {
      direction[j] = delta[j] / p.length;  // joint velocity at w = 1
    }
    if (acceleration_paired_ && finite) {
      if (steps.linear > kTiny) {
        p.acceleration = limits_.max_acceleration[0] * p.length / steps.linear;
      }
      if (steps.rotary > kTiny) {
        p.acceleration =
            std::min(p.acceleration, limits_.max_acceleration[3] * p.length / steps.rotary);
      }
    } else {
      for (std::size_t j = 0; j < kJointCount; ++j) {
        if (std::abs(delta[j]) > kTiny) {
          p.acceleration =
              std::min(p.acceleration, limits_.max_acceleration[j] * p.length / std::abs(delta[j]));
        }
      }
    }
    // The junction: joint velocities jump from last_direction*w to direction*w.
    p.junction = 0.0;
    if (have_last_direction_) {
      p.junction = std::numeric_limits<double>::infinity();
      JointVector jumps{};
      for (std::size_t j = 0; j < kJointCount; ++j) jumps[j] = direction[j] - last_direction_[j];
      // (The previous direction too is finite unless a non-finite delta came before.)
      if (jerk_paired_ && std::isfinite(jumps[0] + jumps[1] + jumps[2] + jumps[3] + jumps[4])) {
        const GroupMax largest = group_max(jumps);
        if (largest.linear > kTiny) p.junction = limits_.max_jerk[0] / largest.linear;
        if (largest.rotary > kTiny) {
          p.junction = std::min(p.junction, limits_.max_jerk[3] / largest.rotary);
        }
      } else {
        for (std::size_t j = 0; j < kJointCount; ++j) {
          const double jump = std::abs(jumps[j]);
          if (jump > kTiny) p.junction = std::min(p.junction, limits_.max_jerk[j] / jump);
        }
      }
    }
    p.after_stop = !have_last_direction_;
    last_direction_ = direction;
    have_last_direction_ = !path.stop_after;
  } else {
    p.length = 0.0;
    p.ceiling = 0.0;
    p.acceleration = 1.0;
    p.junction = 0.0;
    have_last_direction_ = false;
  }
  segments_.push_back(p);
  plan();
  if (window_ > 0 && pending() > window_) {
    release_front(std::min(at(1).entry, at(0).ceiling));
  }
}

// Backward from an assumed stop at the end of the window: each entry is the most its
// junction, its own and its predecessor's ceilings and the braking distance to everything
// after it allow. A new segment only ever raises the entries before it, and once one stays
// the same so do all before it, so the pass stops there: constant work per segment on
// smooth paths. The forward limit (what the front can reach from its fixed entry) is applied
// as segments are released.
void TrajectoryPlanner::plan() {
  Pending* const first = segments_.data();
  const std::size_t n = pending();
  double next_entry = 0.0;  // the window ends at rest
  for (std::size_t k = n; k-- > 0;) {
    Pending& s = first[k];
    // Known to stay, without the braking's square root (on the pass's chain of dependent
    // steps): entries only ever rise, so an entry its fixed caps already bound (a segment
    // before the front: its predecessor stays the same), or one braking to an exact stop
    // (from the same exit, 0), is what the computation below would give again.
    if (k > 0 && k + 1 < n &&
        (s.stop_after || s.entry == std::min({s.junction, s.ceiling, first[k - 1].ceiling}))) {
      break;
    }
    const double exit_limit = s.stop_after ? 0.0 : next_entry;
    // min({junction, ceiling, braking}), the braking's square root only where it may be less.
    double entry = min_with_square_root(std::min(s.junction, s.ceiling),
                                        exit_limit * exit_limit + 2.0 * s.acceleration * s.length);
    if (k > 0) entry = std::min(entry, first[k - 1].ceiling);
    if (k + 1 < n && entry == s.entry) break;
    s.entry = entry;
    next_entry = entry;
  }
}

void TrajectoryPlanner::release_front(double exit_speed) {
  const Pending& s = at(0);
  TimedSegment timed;
  if (s.length <= 0.0) {
    timed.duration_s = s.fixed_duration_s;
    exit_speed = 0.0;
  } else {
    // min(exit, what the front can reach from its entry), the root only where it may be less.
    exit_speed = s.stop_after
                     ? 0.0
                     : min_with_square_root(exit_speed, entry_of_front_ * entry_of_front_ +
                                                            2.0 * s.acceleration * s.length);
    timed = time_segment(s.length, entry_of_front_, exit_speed, s.ceiling, s.acceleration);
  }
  // The lower bounds, from this segment's own limits and what it touches: rest at an exact
  // stop (a stop after it, a stop or filament-only move before or after it, the path's ends),
  // and with junctions, the caps at both ends and the neighbours' ceilings (w is continuous).
  if (s.length <= 0.0) {
    timed.velocity_limited_s = timed.least_at_stops_s = timed.least_s = s.fixed_duration_s;
    ceiling_of_last_ = 0.0;
  } else {
    const Pending* next = pending() > 1 ? &at(1) : nullptr;
    const bool stop_at_end = s.stop_after || next == nullptr || next->after_stop;
    const double entry_at_stops = s.after_stop ? 0.0 : s.ceiling;
    const double exit_at_stops = stop_at_end ? 0.0 : s.ceiling;
    const double entry_cap = s.after_stop ? 0.0 : std::min(s.junction, ceiling_of_last_);
    const double exit_cap = stop_at_end ? 0.0 : std::min(next->junction, next->ceiling);
    timed.velocity_limited_s = s.length / s.ceiling;
    // Within a smooth path both ends are allowed the ceiling: least_time's first case, whose
    // answer, length / ceiling, is the one just divided.
    timed.least_at_stops_s =
        entry_at_stops >= s.ceiling && exit_at_stops >= s.ceiling && s.ceiling > kTiny &&
                s.acceleration > 0.0 && s.length >= 0.0
            ? timed.velocity_limited_s
            : least_time(s.length, entry_at_stops, exit_at_stops, s.ceiling, s.acceleration);
    // Often the caps are the ceilings (a smooth path at one feed): the same bound again.
    timed.least_s = entry_cap == entry_at_stops && exit_cap == exit_at_stops
                        ? timed.least_at_stops_s
                        : least_time(s.length, entry_cap, exit_cap, s.ceiling, s.acceleration);
    ceiling_of_last_ = stop_at_end ? 0.0 : s.ceiling;
  }
  timed.id = s.id;
  entry_of_front_ = exit_speed;
  segments_.pop_front();
  on_ready_(timed);
}

void TrajectoryPlanner::flush() {
  while (pending() > 0) {
    const double exit = pending() > 1 ? at(1).entry : 0.0;
    release_front(exit);
  }
  have_last_direction_ = false;
}

}  // namespace trunnion::motion
