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
  if (n.z() >= cos_bound) return kInf;  // first: it needs no root
  const double sin_polar = std::hypot(n.x(), n.y());
  if (sin_polar <= sin_bound) return kInf;
  return std::asin(sin_bound / sin_polar);
}

Interval c_range(const motion::JointLimits& c) {
  return c.continuous ? Interval{} : Interval{c.min, c.max};
}

// A value known to lie within [min, max] (a point when they are equal).
struct Bounds {
  double min, max;
};

// A gate known to lie within bounds: its lower end within [lo_min, lo_max], its upper within
// [hi_min, hi_max] (each a point once the gate is exact).
struct GateEnclosure {
  double lo_min = -kInf, lo_max = -kInf, hi_min = kInf, hi_max = kInf;
  static GateEnclosure exactly(const Interval& gate) {
    return {gate.lo, gate.lo, gate.hi, gate.hi};
  }
};

// Gates given exactly (the C string's).
class ExactGates {
 public:
  static constexpr bool kExact = true;
  explicit ExactGates(const std::vector<Interval>& gates) : gates_(gates) {}
  std::size_t size() const { return gates_.size(); }
  bool is_exact(std::size_t) const { return true; }
  void make_exact(std::size_t) {}
  const Interval& exact(std::size_t i) const { return gates_[i]; }

 private:
  const std::vector<Interval>& gates_;
};

// The taut string through the gates (one per waypoint, at `x`: the time each waypoint is
// reached at feed): the shortest path a string pulled tight through them would take, from
// `start` (clamped into the first gate). It moves the joint least (the least total variation)
// and, of all such paths, spreads the motion most evenly: its slope changes only where it
// touches a gate, so the joint's speed is as even as the bound allows and the trajectory need
// not stop and start it. Gates are visited funnel-fashion from the last bend.
//
// `gates` may hold gates only known within bounds (TiltGates): the string's values are the
// bends' gate ends and slopes to them, and its course is decided by comparing slopes. A slope
// to a bound is computed from both ends of its enclosure, and rounding is monotone (a - b and
// a / b for b > 0 never decrease as a grows), so the exact gate's computed slope lies between
// the two: a comparison whose enclosures do not overlap is the exact one's; where they do, or
// a value is needed, both gates are made exact first. So every decision and every value is
// the one the exact gates give, bit for bit.
template <class Gates>
std::vector<double> taut_string(const std::vector<double>& x, Gates& gates, double start) {
  const std::size_t n = gates.size();
  std::vector<double> y(n);
  std::size_t apex = 0;
  gates.make_exact(0);
  double apex_y = gates.exact(0).clamp(start);
  y[0] = apex_y;
  const auto run_to = [&](std::size_t last, double slope) {
    for (std::size_t k = apex + 1; k <= last; ++k) y[k] = apex_y + slope * (x[k] - x[apex]);
  };
  // A slope from the apex to a gate's end, within bounds (a point for exact gates).
  using Slope = Bounds;
  // The slope to a gate's lower (Lower) or upper end.
  const auto to_end = [&]<bool Lower>(std::size_t gate) {
    const double dx = x[gate] - x[apex];
    if constexpr (Gates::kExact) {
      const Interval& g = gates.exact(gate);
      const double s = ((Lower ? g.lo : g.hi) - apex_y) / dx;
      return Slope{s, s};
    } else {
      const GateEnclosure& e = gates.enclosure(gate);
      const double end_min = Lower ? e.lo_min : e.hi_min, end_max = Lower ? e.lo_max : e.hi_max;
      const double s = (end_min - apex_y) / dx;
      if (end_max == end_min) return Slope{s, s};  // exact, or bounded to a point
      return Slope{s, (end_max - apex_y) / dx};
    }
  };
  const auto to_lower = [&](std::size_t gate) { return to_end.template operator()<true>(gate); };
  const auto to_upper = [&](std::size_t gate) { return to_end.template operator()<false>(gate); };
  // The slope to gate `gate`'s lower or upper end, made exact (`gate` is n for the funnel's
  // opening, ±infinity, and for 0, which are exact).
  const auto sharpen = [&](Slope& s, std::size_t gate, bool lower) {
    if (gate == n || gates.is_exact(gate)) return;
    gates.make_exact(gate);
    s = lower ? to_lower(gate) : to_upper(gate);
  };
  // a > b as the exact gates' slopes compare: decided by the enclosures where they do not
  // overlap; otherwise (and for NaN) both exact.
  const auto greater = [&](Slope& a, std::size_t gate_a, bool lower_a, Slope& b, std::size_t gate_b,
                           bool lower_b) {
    if (a.max <= b.min) return false;
    if (a.min > b.max) return true;
    sharpen(a, gate_a, lower_a);
    sharpen(b, gate_b, lower_b);
    return a.min > b.min;
  };
  while (apex + 1 < n) {
    Slope slope_min{-kInf, -kInf}, slope_max{kInf, kInf};
    std::size_t at_min = n, at_max = n;
    bool bent = false;
    for (std::size_t i = apex + 1; i < n && !bent; ++i) {
      Slope lo = to_lower(i);
      Slope hi = to_upper(i);
      if (greater(lo, i, true, slope_max, at_max, false)) {
        // The string bends down over the gate that set slope_max.
        sharpen(slope_max, at_max, false);
        run_to(at_max, slope_max.min);
        apex = at_max;
        apex_y = gates.exact(apex).hi;
        bent = true;
      } else if (greater(slope_min, at_min, true, hi, i, false)) {
        // Or up under the one that set slope_min.
        sharpen(slope_min, at_min, true);
        run_to(at_min, slope_min.min);
        apex = at_min;
        apex_y = gates.exact(apex).lo;
        bent = true;
      } else {
        if (greater(lo, i, true, slope_min, at_min, true)) {
          slope_min = lo;
          at_min = i;
        }
        if (greater(slope_max, at_max, false, hi, i, false)) {
          slope_max = hi;
          at_max = i;
        }
      }
    }
    if (!bent) {
      // Free to the end: as flat as the gates allow (std::clamp(0, slope_min, slope_max)).
      Slope zero{0.0, 0.0};
      double slope = 0.0;
      if (greater(slope_min, at_min, true, zero, n, true)) {
        sharpen(slope_min, at_min, true);
        slope = slope_min.min;
      } else if (greater(zero, n, true, slope_max, at_max, false)) {
        sharpen(slope_max, at_max, false);
        slope = slope_max.min;
      }
      run_to(n - 1, slope);
      break;
    }
  }
  return y;
}

// acos(x) for x in [0.5, 1] within [min, max]: sqrt(2u)·Σ c_k u^k, u = 1 - x (exact there),
// c_k = C(2k, k) / (8^k (2k + 1)), each positive and under half the one before, so the sum to
// u^5 is below the series and 2·c_6·u^6 bounds the rest; the evaluation's rounding is under
// 2e-15 relative (a value at most 1.05), and kRounding covers it and acos' own ulp.
Bounds acos_near_one(double x) {
  constexpr double kRounding = 1e-14;
  const double u = 1.0 - x;
  const double root = std::sqrt(2.0 * u);
  const double sum =
      1.0 +
      u * (1.0 / 12.0 +
           u * (3.0 / 160.0 + u * (5.0 / 896.0 + u * (35.0 / 18432.0 + u * (63.0 / 90112.0)))));
  const double u3 = u * u * u;
  const double tail = 2.0 * (231.0 / 851968.0) * u3 * u3;
  const double angle = root * sum;
  return {angle - kRounding, angle + root * tail + kRounding};
}

// The tilt's gates: [best - slack, best + slack] with slack = acos(cos(bound) / cos(d)), d the
// best tilt's deviation (no slack past the bound), within the tilt's limits ({best, best}
// where they leave nothing). Exact, a gate takes the best tilt's sines, its realised axis, two
// acos and a cos; bounded, the deviation's cosine estimate (motion::HeldCTilt) and a series.
class TiltGates {
 public:
  static constexpr bool kExact = false;
  TiltGates(const motion::MachineGeometry& geometry, std::span<const Waypoint> section,
            const std::vector<motion::HeldCTilt>& best, const RotaryPathOptions& options)
      : geometry_(geometry),
        section_(section),
        best_(best),
        limits_(options.tilt),
        bound_(options.max_deviation_rad * (1.0 - 1e-6)),
        cos_inner_bound_(std::cos(bound_)),
        cos_surely_past_bound_(cos_inner_bound_ - 1e-9),
        enclosures_(best.size()),
        exact_(best.size(), 0) {
    // The series needs cos(d) / cos(bound) within [0.5, 1]: bounds under 53 degrees.
    const bool bounded = !options.exact_tilt_gates && cos_inner_bound_ > 0.6;
    for (std::size_t i = 0; i < best.size(); ++i) {
      if (!bounded || !bound_gate(i)) make_exact(i);
    }
  }
  std::size_t size() const { return best_.size(); }
  bool is_exact(std::size_t i) const { return exact_[i] != 0; }
  const GateEnclosure& enclosure(std::size_t i) const { return enclosures_[i]; }
  Interval exact(std::size_t i) const { return {enclosures_[i].lo_min, enclosures_[i].hi_min}; }

  // The plain computation (out of line: the string's loop, which calls it seldom, keeps its
  // registers).
  [[gnu::noinline]] void make_exact(std::size_t i) {
    if (exact_[i]) return;
    const motion::HeldCTilt& best = best_[i];
    const Eigen::Vector3d realised = motion::realised_axis(geometry_, best.angles());
    const double cos_closest = std::clamp(realised.dot(section_[i].normal), -1.0, 1.0);
    double slack = 0.0;
    // Below this cosine the angle is past the bound by far more than acos' error (its slope is
    // at least 1 in magnitude, its error under an ulp): acos(cos) >= bound whatever the
    // rounding, and the slack 0 without computing the angle, the angle's own decision.
    if (cos_closest >= cos_surely_past_bound_) {
      const double closest = std::acos(cos_closest);
      if (closest < bound_) slack = std::acos(cos_inner_bound_ / std::cos(closest));
    }
    set_exact(i, within_limits(best.tilt_rad, {best.tilt_rad - slack, best.tilt_rad + slack}));
  }

 private:
  void set_exact(std::size_t i, const Interval& gate) {
    enclosures_[i] = GateEnclosure::exactly(gate);
    exact_[i] = 1;
  }

  Interval within_limits(double tilt, const Interval& gate) const {
    if (limits_.continuous) return gate;
    const Interval within = intersect(gate, {limits_.min, limits_.max});
    return within.empty() ? Interval{tilt, tilt} : within;
  }

  // Bounds on gate i, or exactly it where that needs no sines; false where they cannot be had.
  // Why they hold: the exact gate's cosine lies within kDotEstimateError of the estimate (then
  // clamped, which is monotone); past the bound by 1e-9 (make_exact's test) the slack is 0,
  // inside it by 1e-9 it is acos(q), q = cos(bound) / cos(acos(cos_closest)), within 7e-16
  // relative of cos(bound) / cos_closest (acos' and cos' ulps, the division's), so within the
  // acos of q's bounds moved 2e-15 relative, and the gate's ends, rounded sums of the tilt and
  // the slack (monotone in the slack), between those of the slack's bounds.
  bool bound_gate(std::size_t i) {
    const motion::HeldCTilt& best = best_[i];
    const double tilt = best.tilt_rad;
    if (!std::isfinite(tilt) || !std::isfinite(best.dot_estimate) ||
        !(std::abs(section_[i].normal.squaredNorm() - 1.0) < 1e-12)) {
      return false;
    }
    constexpr double kDotError = motion::HeldCTilt::kDotEstimateError;
    const double cos_max = std::clamp(best.dot_estimate + kDotError, -1.0, 1.0);
    const double cos_min = std::clamp(best.dot_estimate - kDotError, -1.0, 1.0);
    if (cos_max < cos_surely_past_bound_) {
      set_exact(i, within_limits(tilt, {tilt - 0.0, tilt + 0.0}));
      return true;
    }
    constexpr double kInsideBound = 1e-9;
    if (!(cos_min > cos_inner_bound_ + kInsideBound)) return false;
    constexpr double kQuotientError = 2e-15;
    const Bounds at_least = acos_near_one((cos_inner_bound_ / cos_min) * (1.0 + kQuotientError));
    const Bounds at_most = acos_near_one((cos_inner_bound_ / cos_max) * (1.0 - kQuotientError));
    const double slack_min = std::max(at_least.min, 0.0), slack_max = at_most.max;
    GateEnclosure e{tilt - slack_max, tilt - slack_min, tilt + slack_min, tilt + slack_max};
    if (!limits_.continuous) {
      e = {std::max(e.lo_min, limits_.min), std::max(e.lo_max, limits_.min),
           std::min(e.hi_min, limits_.max), std::min(e.hi_max, limits_.max)};
      if (e.lo_min > e.hi_max) {  // surely empty: the point
        set_exact(i, {tilt, tilt});
        return true;
      }
      if (!(e.lo_max <= e.hi_min)) return false;
    }
    enclosures_[i] = e;
    return true;
  }

  const motion::MachineGeometry& geometry_;
  std::span<const Waypoint> section_;
  const std::vector<motion::HeldCTilt>& best_;
  motion::JointLimits limits_;
  double bound_;
  double cos_inner_bound_;
  double cos_surely_past_bound_;
  std::vector<GateEnclosure> enclosures_;
  std::vector<unsigned char> exact_;
};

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
  ExactGates c_gates(admissible);
  const std::vector<double> c_path = taut_string(at_feed, c_gates, c_start_rad);

  // 3. The tilt follows: for each C the best tilt realises the axis at some deviation d; any
  //    tilt within acos(cos(bound) / cos(d)) of it stays within the bound, so the tilt too
  //    takes the least motion through those intervals. Each gate is first only bounded
  //    (TiltGates); the string computes exactly the few it touches or cannot pass by bounds.
  std::vector<motion::HeldCTilt> best(m);  // C's sines are kept for step 4
  for (std::size_t i = 0; i < m; ++i) {
    // Holding C, the inverse gives the tilt that realises the axis best. Where the C string
    // runs flat (over half of the waypoints) C has the previous waypoint's bits, and so its
    // sines: they are reused (the plain computation, exact_tilt_gates, takes them afresh).
    const bool same_c =
        i > 0 && !options.exact_tilt_gates &&
        std::bit_cast<std::uint64_t>(c_path[i]) == std::bit_cast<std::uint64_t>(c_path[i - 1]);
    best[i] = same_c ? motion::held_c_tilt(geometry, section[i].normal, best[i - 1])
                     : motion::held_c_tilt(geometry, section[i].normal, c_path[i]);
  }
  TiltGates tilt_gates(geometry, section.first(m), best, options);
  const std::vector<double> tilt_path = taut_string(at_feed, tilt_gates, best[0].tilt_rad);

  // 4. The choices, with the chosen tilt's sines and the realised axis.
  path.choices.resize(m);
  const double cos_singular_cone = std::cos(options.singular_cone_rad);
  for (std::size_t i = 0; i < m; ++i) {
    const Waypoint& w = section[i];
    RotaryChoice& choice = path.choices[i];
    // C's sines from the tilt step, the tilt's (std::sin's, as best_tilt_for_c's wherever the
    // string keeps the best tilt).
    choice.rotary = best[i].with_tilt(tilt_path[i]);
    choice.realised_axis = motion::realised_axis(geometry, choice.rotary);
    choice.cos_deviation = std::clamp(choice.realised_axis.dot(w.normal), -1.0, 1.0);
    choice.deviation_rad = options.deviation_angles ? std::acos(choice.cos_deviation)
                                                    : std::numeric_limits<double>::quiet_NaN();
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
