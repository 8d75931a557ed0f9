#include "planner/rotary_path.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>

namespace trunnion::planner {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInf = std::numeric_limits<double>::infinity();

struct Interval {
  double lo = -kInf;
  double hi = kInf;
  bool empty() const { return lo > hi; }
  double clamp(double v) const { return std::clamp(v, lo, hi); }
};

Interval intersect(const Interval& a, const Interval& b) {
  return {std::max(a.lo, b.lo), std::min(a.hi, b.hi)};
}

// Where the axis is within `bound` of vertical every C works; otherwise C may miss the
// azimuth by asin(sin(bound) / sin(polar)) and keep the deviation within the bound.
double c_half_width(const Eigen::Vector3d& n, double sin_bound, double cos_bound) {
  const double sin_polar = std::hypot(n.x(), n.y());
  if (sin_polar <= sin_bound || n.z() >= cos_bound) return kInf;
  return std::asin(sin_bound / sin_polar);
}

Interval c_range(const motion::JointLimits& c) {
  return c.continuous ? Interval{} : Interval{c.min, c.max};
}

// The taut string through `admissible` (one interval per waypoint, at `x`: the time each
// waypoint is reached at feed): the shortest path a string pulled tight through the gates
// would take, from `start` (clamped into the first gate). It moves the joint least (the
// least total variation) and, of all such paths, spreads the motion most evenly: its slope
// changes only where it touches a gate, so the joint's speed is as even as the bound allows
// and the trajectory need not stop and start it. Gates are visited funnel-fashion from the
// last bend.
std::vector<double> taut_string(const std::vector<double>& x,
                                const std::vector<Interval>& admissible, double start) {
  const std::size_t n = admissible.size();
  std::vector<double> y(n);
  std::size_t apex = 0;
  double apex_y = admissible[0].clamp(start);
  y[0] = apex_y;
  const auto run_to = [&](std::size_t last, double slope) {
    for (std::size_t k = apex + 1; k <= last; ++k) y[k] = apex_y + slope * (x[k] - x[apex]);
  };
  while (apex + 1 < n) {
    double slope_min = -kInf, slope_max = kInf;
    std::size_t at_min = apex, at_max = apex;
    bool bent = false;
    for (std::size_t i = apex + 1; i < n && !bent; ++i) {
      const double dx = x[i] - x[apex];
      const double lo = (admissible[i].lo - apex_y) / dx;
      const double hi = (admissible[i].hi - apex_y) / dx;
      if (lo > slope_max) {  // the string bends down over the gate that set slope_max
        run_to(at_max, slope_max);
        apex_y = admissible[at_max].hi;
        apex = at_max;
        bent = true;
      } else if (hi < slope_min) {  // or up under the one that set slope_min
        run_to(at_min, slope_min);
        apex_y = admissible[at_min].lo;
        apex = at_min;
        bent = true;
      } else {
        if (lo > slope_min) {
          slope_min = lo;
          at_min = i;
        }
        if (hi < slope_max) {
          slope_max = hi;
          at_max = i;
        }
      }
    }
    if (!bent) {
      // Free to the end: as flat as the gates allow.
      run_to(n - 1, std::clamp(0.0, slope_min, slope_max));
      break;
    }
  }
  return y;
}

}  // namespace

RotaryPath choose_rotaries(const motion::MachineGeometry& geometry,
                           std::span<const Waypoint> section, double c_start_rad,
                           const RotaryPathOptions& options) {
  const std::size_t n = section.size();
  RotaryPath path;
  path.break_at = n;
  if (n == 0) return path;

  const Interval limits = c_range(options.c);
  const double c_speed = options.c.max_velocity;
  const double sin_bound = std::sin(options.max_deviation_rad);
  const double cos_bound = std::cos(options.max_deviation_rad);
  const motion::TiltLimitTest tilt_limits(geometry, options.tilt);

  // 1. Each waypoint's admissible C interval, unwrapped along the section: after a free
  //    stretch (near vertical) the copy of either branch that is cheapest to reach wins;
  //    between constrained neighbours the branch is kept, and a flip means a break.
  std::vector<Interval> admissible(n);
  double reference = c_start_rad;
  bool constrained_before = false;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d& normal = section[i].normal;
    const double half = c_half_width(normal, sin_bound, cos_bound);
    if (std::isinf(half)) {
      admissible[i] = limits;
      constrained_before = false;
      continue;
    }
    // Each branch's tilt is only tested against its limits here: decided without the angle.
    const motion::BranchCs exact =
        motion::inverse_c_within(geometry, normal, {0.0, 0.0, reference}, tilt_limits);
    // Candidates: the nearest copy of each branch, and for bounded C the copies in range.
    double best_centre = 0.0;
    double best_cost = kInf;
    for (std::size_t branch = 0; branch < 2; ++branch) {
      const double centre = exact.c_rad[branch];
      for (double shift : {0.0, -2.0 * kPi, 2.0 * kPi}) {
        const double c = centre + shift;
        if (!options.c.continuous && (c + half < limits.lo || c - half > limits.hi)) continue;
        if (!exact.tilt_within[branch]) continue;
        const double turn = std::max(0.0, std::abs(c - reference) - half);
        const double cost = turn / c_speed;
        if (cost < best_cost) {
          best_cost = cost;
          best_centre = c;
        }
      }
    }
    const bool flip = constrained_before && std::abs(best_centre - reference) > 0.5 * kPi;
    if (!std::isfinite(best_cost) || flip) {
      // i == 0 with nothing reachable: the limits exclude this axis altogether, and the
      // caller reports it; otherwise the section breaks here and starts afresh.
      path.break_at = i;
      if (i == 0) return path;
      admissible.resize(i);
      break;
    }
    admissible[i] = intersect(Interval{best_centre - half, best_centre + half}, limits);
    reference = best_centre;
    constrained_before = true;
  }
  const std::size_t m = admissible.size();

  // 2. Each waypoint's time at feed along the section (a hair apart where waypoints repeat).
  std::vector<double> at_feed(m, 0.0);
  for (std::size_t i = 1; i < m; ++i) {
    const double step =
        (section[i].position_mm - section[i - 1].position_mm).norm() / options.feed_mm_s;
    at_feed[i] = at_feed[i - 1] + std::max(step, 1e-9);
  }
  const std::vector<double> c_path = taut_string(at_feed, admissible, c_start_rad);

  // 3. The tilt follows: for each C the best tilt realises the axis at some deviation d; any
  //    tilt within acos(cos(bound) / cos(d)) of it stays within the bound, so the tilt too
  //    takes the least motion through those intervals.
  path.choices.resize(m);
  std::vector<Interval> tilt_admissible(m);
  std::vector<double> best_tilt(m);
  std::vector<motion::RotaryAngles> best(m);  // C's sines are kept for step 4
  // The best tilt's deviation where it was computed (step 4 reuses it where the string keeps
  // the best tilt: the same joints give the same bits), NaN where it was not.
  std::vector<double> closest(m);
  std::vector<double> cos_closest(m);
  // A hair inside the bound, so that rounding never takes the deviation past it.
  const double bound = options.max_deviation_rad * (1.0 - 1e-6);
  const double cos_inner_bound = std::cos(bound);
  // A cosine below this is an angle past the bound by far more than acos' error (its slope is
  // at least 1 in magnitude, its error under an ulp), so acos(cos) >= bound whatever the
  // rounding, and the slack is 0 without computing the angle: the same decision as the angle's.
  const double cos_surely_past_bound = cos_inner_bound - 1e-9;
  constexpr double kNotComputed = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < m; ++i) {
    const Waypoint& w = section[i];
    // Holding C, the inverse gives the tilt that realises the axis best.
    best[i] = motion::best_tilt_for_c(geometry, w.normal, c_path[i]);
    best_tilt[i] = best[i].tilt_rad;
    const Eigen::Vector3d realised = motion::realised_axis(geometry, best[i]);
    cos_closest[i] = std::clamp(realised.dot(w.normal), -1.0, 1.0);
    double slack = 0.0;
    closest[i] = kNotComputed;
    if (cos_closest[i] >= cos_surely_past_bound) {
      closest[i] = std::acos(cos_closest[i]);
      if (closest[i] < bound) slack = std::acos(cos_inner_bound / std::cos(closest[i]));
    }
    tilt_admissible[i] = {best_tilt[i] - slack, best_tilt[i] + slack};
    if (!options.tilt.continuous) {
      const Interval within = intersect(tilt_admissible[i], {options.tilt.min, options.tilt.max});
      tilt_admissible[i] = within.empty() ? Interval{best_tilt[i], best_tilt[i]} : within;
    }
  }
  const std::vector<double> tilt_path = taut_string(at_feed, tilt_admissible, best_tilt[0]);

  const double cos_singular_cone = std::cos(options.singular_cone_rad);
  for (std::size_t i = 0; i < m; ++i) {
    const Waypoint& w = section[i];
    RotaryChoice& choice = path.choices[i];
    // Where the string runs through the best tilt, its sines are known (the bits compared, so
    // that -0 keeps its sign), and so is its deviation if step 3 computed it.
    const bool best_tilt_kept = std::bit_cast<std::uint64_t>(tilt_path[i]) ==
                                std::bit_cast<std::uint64_t>(best[i].tilt_rad);
    if (best_tilt_kept) {
      choice.rotary = best[i];
      choice.cos_deviation = cos_closest[i];
      choice.deviation_rad = closest[i];
    } else {
      choice.rotary = best[i].with_tilt(tilt_path[i]);
      const Eigen::Vector3d realised = motion::realised_axis(geometry, choice.rotary);
      choice.cos_deviation = std::clamp(realised.dot(w.normal), -1.0, 1.0);
      choice.deviation_rad = kNotComputed;
    }
    // The angle of the same cosine: the same bits wherever it is computed.
    if (options.deviation_angles && std::isnan(choice.deviation_rad)) {
      choice.deviation_rad = std::acos(choice.cos_deviation);
    }
    choice.singular = motion::within_cone_of_cosine(w.normal, cos_singular_cone);
    if (!options.tilt.contains(choice.rotary.tilt_rad)) {
      path.break_at = i;
      path.choices.resize(i);
      break;
    }
  }
  return path;
}

}  // namespace trunnion::planner
