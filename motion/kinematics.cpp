#include "motion/kinematics.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include "motion/rounding.hpp"

namespace trunnion::motion {
namespace {

using Eigen::Vector3d;

constexpr double kTurn = 2.0 * std::numbers::pi;

// A rotation matrix applied to vectors by the same sums, in the same order, as Eigen's 3×3
// product ((m00·x + m01·y) + m02·z per row, zeros included, so every result keeps its last
// bit), written out so that it inlines: the Eigen product and the matrix it built were 8 % of
// planning time.
struct Rotation {
  std::array<std::array<double, 3>, 3> m;
  Vector3d operator*(const Vector3d& v) const {
    return {m[0][0] * v.x() + m[0][1] * v.y() + m[0][2] * v.z(),
            m[1][0] * v.x() + m[1][1] * v.y() + m[1][2] * v.z(),
            m[2][0] * v.x() + m[2][1] * v.y() + m[2][2] * v.z()};
  }
};

// The sine and cosine of a physical angle. Negating an angle negates its sine and keeps its
// cosine bit for bit (std::sin is odd and std::cos even, exactly), so a joint's sines give
// those of every angle derived from it by a sign.
struct SinCos {
  double sin = 0.0;
  double cos = 1.0;
  SinCos operator-() const { return {-sin, cos}; }
};

SinCos sincos_of(double angle) {
  return {std::sin(angle), std::cos(angle)};
}

Rotation rotation_about_z(SinCos a) {
  return {{{{a.cos, -a.sin, 0}, {a.sin, a.cos, 0}, {0, 0, 1}}}};
}

Rotation rotation_about_tilt(TiltAxis axis, SinCos a) {
  if (axis == TiltAxis::a_about_x) return {{{{1, 0, 0}, {0, a.cos, -a.sin}, {0, a.sin, a.cos}}}};
  return {{{{a.cos, 0, a.sin}, {0, 1, 0}, {-a.sin, 0, a.cos}}}};
}

double sign_of(RotationSense sense) {
  return static_cast<double>(sense);
}

// Physical angles: right-handed rotations of the moving body about +X/+Y and +Z.
double c_angle(const MachineGeometry& g, double c_joint) {
  return sign_of(g.c_sense) * c_joint;
}
SinCos tilt_angle(const MachineGeometry& g, const RotaryAngles& r) {
  return {sign_of(g.tilt_sense) * r.sin_tilt, r.cos_tilt};
}
SinCos c_angle(const MachineGeometry& g, const RotaryAngles& r) {
  return {sign_of(g.c_sense) * r.sin_c, r.cos_c};
}

// The bare-angle forms' sines: none for a cartesian machine, whose kinematics ignore them.
RotaryAngles rotary_angles(const MachineGeometry& g, double tilt_rad, double c_rad) {
  if (g.type == KinematicsType::cartesian) return {tilt_rad, c_rad, 0.0, 1.0, 0.0, 1.0};
  return RotaryAngles::of(tilt_rad, c_rad);
}

// With C turned so that the nozzle axis lies in the plane the tilt sweeps, the axis is
// cos(tilt) * Z + sin(tilt) * w. The table tilting the part one way is the head tilting
// the other way, hence the opposite w.
[[gnu::always_inline]] inline Vector3d tilt_sweep_direction(const MachineGeometry& g) {
  const Vector3d u = g.tilt_axis == TiltAxis::a_about_x ? Vector3d::UnitX() : Vector3d::UnitY();
  const Vector3d head_direction = u.cross(Vector3d::UnitZ());
  return g.type == KinematicsType::head_table ? head_direction : Vector3d(-head_direction);
}

// std::atan2(w.y(), w.x()) for w = tilt_sweep_direction(g), without the call: w's components
// are ±1 and signed zeros, for which atan2's values are IEEE 754's special cases (±0, ±π,
// ±π/2, correctly rounded), so these are its bits (tests/kinematics_test.cpp checks them).
double tilt_sweep_azimuth(const MachineGeometry& g) {
  const Vector3d w = tilt_sweep_direction(g);
  constexpr double pi = std::numbers::pi;
  if (w.y() == 0.0) return w.x() > 0.0 ? w.y() : std::copysign(pi, w.y());
  return w.y() > 0.0 ? 0.5 * pi : -0.5 * pi;
}

// With C's physical angle `c` held, the unit axis `n` turned by C, in the plane the tilt sweeps:
// its component along the sweep direction and along Z (its projection on that plane).
struct InSweptPlane {
  double along = 0.0;
  double z = 1.0;
};
InSweptPlane in_swept_plane(const MachineGeometry& g, const Vector3d& n, SinCos c) {
  const Vector3d turned = rotation_about_z(c) * n;
  return {turned.dot(tilt_sweep_direction(g)), turned.z()};
}

// The tilt (joint sense) that realises the axis most closely: the projection's angle.
double tilt_of_projection(const MachineGeometry& g, InSweptPlane p) {
  return sign_of(g.tilt_sense) * std::atan2(p.along, p.z);
}

double tilt_for_held_c(const MachineGeometry& g, const Vector3d& n, SinCos c) {
  return tilt_of_projection(g, in_swept_plane(g, n, c));
}

}  // namespace

double unwrap_near(double angle_rad, double near_rad) {
  return angle_rad + kTurn * round_half_away((near_rad - angle_rad) / kTurn);
}

bool within_singular_cone(const Vector3d& axis, double cone_rad) {
  // std::cos(±0) is 1 exactly: the planner's cone-less inverses (one a waypoint) skip the call.
  return within_cone_of_cosine(axis, cone_rad == 0.0 ? 1.0 : std::cos(cone_rad));
}

bool within_cone_of_cosine(const Vector3d& axis, double cos_cone) {
  return axis.z() >= cos_cone;
}

RotaryAngles RotaryAngles::of(double tilt_rad, double c_rad) {
  return {tilt_rad,           c_rad,           std::sin(tilt_rad),
          std::cos(tilt_rad), std::sin(c_rad), std::cos(c_rad)};
}

RotaryAngles RotaryAngles::with_tilt(double tilt) const {
  RotaryAngles turned = *this;
  turned.tilt_rad = tilt;
  turned.sin_tilt = std::sin(tilt);
  turned.cos_tilt = std::cos(tilt);
  return turned;
}

RotaryAngles add_angles(const RotaryAngles& a, const RotaryAngles& b) {
  return {a.tilt_rad + b.tilt_rad,
          a.c_rad + b.c_rad,
          a.sin_tilt * b.cos_tilt + a.cos_tilt * b.sin_tilt,
          a.cos_tilt * b.cos_tilt - a.sin_tilt * b.sin_tilt,
          a.sin_c * b.cos_c + a.cos_c * b.sin_c,
          a.cos_c * b.cos_c - a.sin_c * b.sin_c};
}

Vector3d realised_axis(const MachineGeometry& g, double tilt_rad, double c_rad) {
  return realised_axis(g, rotary_angles(g, tilt_rad, c_rad));
}

Vector3d realised_axis(const MachineGeometry& g, const RotaryAngles& r) {
  const SinCos tilt = tilt_angle(g, r);
  const SinCos c = c_angle(g, r);
  switch (g.type) {
    case KinematicsType::table_table:
      return rotation_about_z(-c) * (rotation_about_tilt(g.tilt_axis, -tilt) * Vector3d::UnitZ());
    case KinematicsType::head_table:
      return rotation_about_z(-c) * (rotation_about_tilt(g.tilt_axis, tilt) * Vector3d::UnitZ());
    case KinematicsType::cartesian:
      break;
  }
  return Vector3d::UnitZ();
}

ToolPose forward(const MachineGeometry& g, const JointPosition& joints) {
  const RotaryAngles rotary = rotary_angles(g, joints.tilt_rad, joints.c_rad);
  return ToolPose{forward_tip(g, joints.linear_mm, rotary), realised_axis(g, rotary)};
}

Vector3d forward_tip(const MachineGeometry& g, const JointPosition& joints) {
  return forward_tip(g, joints.linear_mm, rotary_angles(g, joints.tilt_rad, joints.c_rad));
}

Vector3d forward_tip(const MachineGeometry& g, const Vector3d& linear_mm, const RotaryAngles& r) {
  const SinCos tilt = tilt_angle(g, r);
  const SinCos c = c_angle(g, r);
  Vector3d table_point = linear_mm;
  switch (g.type) {
    case KinematicsType::table_table: {
      // Undo the tilt about its axis, then the C rotation about its axis.
      const Vector3d untilted = g.tilt_axis_point_mm + rotation_about_tilt(g.tilt_axis, -tilt) *
                                                           (linear_mm - g.tilt_axis_point_mm);
      table_point = g.c_axis_point_mm + rotation_about_z(-c) * (untilted - g.c_axis_point_mm);
      break;
    }
    case KinematicsType::head_table: {
      const Vector3d pivot_to_tip = Vector3d(0, 0, -g.tool_length_mm);
      const Vector3d tip_machine =
          linear_mm - pivot_to_tip + rotation_about_tilt(g.tilt_axis, tilt) * pivot_to_tip;
      table_point = g.c_axis_point_mm + rotation_about_z(-c) * (tip_machine - g.c_axis_point_mm);
      break;
    }
    case KinematicsType::cartesian:
      break;
  }
  return table_point - g.part_origin_mm;
}

double table_table_chord_error_bound(const MachineGeometry& g, const Vector3d& linear_a_mm,
                                     const Vector3d& linear_b_mm, double tilt_turn_rad,
                                     double c_turn_rad) {
  const double rate = std::abs(tilt_turn_rad) + std::abs(c_turn_rad);
  // The larger norm, as the root of the larger square (the root never decreases): one root.
  const double lever = std::sqrt(std::max((linear_a_mm - g.tilt_axis_point_mm).squaredNorm(),
                                          (linear_b_mm - g.tilt_axis_point_mm).squaredNorm()));
  const double second_derivative =
      rate * rate * lever + 2.0 * rate * (linear_b_mm - linear_a_mm).norm() +
      c_turn_rad * c_turn_rad * (g.tilt_axis_point_mm - g.c_axis_point_mm).norm();
  return 0.125 * second_derivative;
}

Vector3d linear_joints_for_tip(const MachineGeometry& g, const Vector3d& tip_mm, double tilt_rad,
                               double c_rad) {
  return linear_joints_for_tip(g, tip_mm, rotary_angles(g, tilt_rad, c_rad));
}

Vector3d linear_joints_for_tip(const MachineGeometry& g, const Vector3d& tip_mm,
                               const RotaryAngles& r) {
  const Vector3d table_point = tip_mm + g.part_origin_mm;
  switch (g.type) {
    case KinematicsType::table_table: {
      const Vector3d turned =
          g.c_axis_point_mm + rotation_about_z(c_angle(g, r)) * (table_point - g.c_axis_point_mm);
      return g.tilt_axis_point_mm +
             rotation_about_tilt(g.tilt_axis, tilt_angle(g, r)) * (turned - g.tilt_axis_point_mm);
    }
    case KinematicsType::head_table: {
      const Vector3d tip_machine =
          g.c_axis_point_mm + rotation_about_z(c_angle(g, r)) * (table_point - g.c_axis_point_mm);
      const Vector3d pivot_to_tip = Vector3d(0, 0, -g.tool_length_mm);
      return tip_machine + pivot_to_tip -
             rotation_about_tilt(g.tilt_axis, tilt_angle(g, r)) * pivot_to_tip;
    }
    case KinematicsType::cartesian:
      break;
  }
  return table_point;
}

namespace {

// Outside the singular cone: both branches' C joints for the unit axis `n` (the azimuth turned
// onto the tilt's sweep direction), and the tilt that then takes the axis up to Z.
std::array<double, 2> branch_c_joints(const MachineGeometry& g, const Vector3d& n,
                                      double c_near_rad) {
  const double c = tilt_sweep_azimuth(g) - std::atan2(n.y(), n.x());
  const double c_joint = unwrap_near(sign_of(g.c_sense) * c, c_near_rad);
  return {c_joint, unwrap_near(c_joint + std::numbers::pi, c_near_rad)};
}

double tilt_up_to_z(const MachineGeometry& g, const Vector3d& n) {
  return sign_of(g.tilt_sense) * std::atan2(std::hypot(n.x(), n.y()), n.z());
}

}  // namespace

RotaryInverse inverse_rotaries(const MachineGeometry& g, const Vector3d& axis,
                               const InverseOptions& options) {
  RotaryInverse solution;
  const Vector3d n = axis.normalized();
  solution.singular = within_singular_cone(n, options.singular_cone_rad);
  if (g.type == KinematicsType::cartesian) return solution;

  if (solution.singular) {
    // C is held; the tilt realises the projection of the axis on the plane it sweeps,
    // which is never farther from the requested axis than the cone is wide.
    const double tilt_joint = tilt_for_held_c(g, n, sincos_of(c_angle(g, options.c_to_keep_rad)));
    solution.branch[0] = {tilt_joint, options.c_to_keep_rad};
    solution.branch[1] = {-tilt_joint, options.c_to_keep_rad + std::numbers::pi};
    return solution;
  }
  const std::array<double, 2> c = branch_c_joints(g, n, options.c_near_rad);
  const double tilt_joint = tilt_up_to_z(g, n);
  solution.branch[0] = {tilt_joint, c[0]};
  solution.branch[1] = {-tilt_joint, c[1]};
  return solution;
}

namespace {

// The polar angle's cosine at `angle` moved by `shift`, for the tests below: the angle taken
// into [0, π], where the cosine decreases.
double cos_of_polar(double angle, double shift) {
  return std::cos(std::clamp(angle + shift, 0.0, std::numbers::pi));
}

}  // namespace

TiltLimitTest::TiltLimitTest(const MachineGeometry& g, const JointLimits& tilt)
    : continuous_(tilt.continuous || g.type == KinematicsType::cartesian), tilt_(tilt) {
  if (continuous_) return;
  // Branch 0's tilt is sense·θ and branch 1's -sense·θ, θ the polar angle in [0, π]: each
  // branch admits θ in [lo, hi].
  const double sense = sign_of(g.tilt_sense);
  for (std::size_t k = 0; k < 2; ++k) {
    const double s = k == 0 ? sense : -sense;
    const double lo = s > 0 ? tilt.min : -tilt.max;
    const double hi = s > 0 ? tilt.max : -tilt.min;
    Branch& b = branch_[k];
    // θ computed as atan2(hypot(x, y), z) of a unit axis lies within 1e-15 of acos(z): n.z
    // past the cosine of a limit moved 1e-9 rad by more than 1e-12 (far more than the cosine's
    // and the axis' rounding) puts θ on that side of the limit whatever the rounding.
    // atan2 of a non-negative hypot is never below +0, so a lower limit at or below 0 holds.
    b.lo_holds_always = lo <= 0.0;
    b.lo_holds_below = cos_of_polar(lo, kMargin) - kCosineMargin;
    b.lo_fails_above = cos_of_polar(lo, -kMargin) + kCosineMargin;
    b.hi_holds_above = cos_of_polar(hi, -kMargin) + kCosineMargin;
    b.hi_fails_below = cos_of_polar(hi, kMargin) - kCosineMargin;
    b.empty = lo > hi || lo > std::numbers::pi || hi < 0.0;
  }
}

TiltLimitTest::Decision TiltLimitTest::decide(const Vector3d& n, std::size_t branch) const {
  if (continuous_) return Decision::inside;
  const Branch& b = branch_[branch];
  // Only for a unit axis (the zero axis, whose θ is 0 whatever n.z says, and NaN are left to
  // the angle).
  const double norm2 = n.squaredNorm();
  if (b.empty || !(std::abs(norm2 - 1.0) < 1e-12)) return Decision::undecided;
  const double z = n.z();
  const bool lo_holds = b.lo_holds_always || z < b.lo_holds_below;
  if (lo_holds && z > b.hi_holds_above) return Decision::inside;
  if ((!b.lo_holds_always && z > b.lo_fails_above) || z < b.hi_fails_below) {
    return Decision::outside;
  }
  return Decision::undecided;
}

BranchCs inverse_c_within(const MachineGeometry& g, const Vector3d& axis,
                          const InverseOptions& options, const TiltLimitTest& tilt_limits) {
  const Vector3d n = axis.normalized();
  BranchCs result;
  if (g.type == KinematicsType::cartesian || within_singular_cone(n, options.singular_cone_rad)) {
    const RotaryInverse full = inverse_rotaries(g, axis, options);
    for (std::size_t k = 0; k < 2; ++k) {
      result.c_rad[k] = full.branch[k].c_rad;
      result.tilt_within[k] = tilt_limits.limits().contains(full.branch[k].tilt_rad);
    }
    return result;
  }
  result.c_rad = branch_c_joints(g, n, options.c_near_rad);
  double tilt = 0.0;
  bool tilt_known = false;
  for (std::size_t k = 0; k < 2; ++k) {
    const TiltLimitTest::Decision decision = tilt_limits.decide(n, k);
    if (decision != TiltLimitTest::Decision::undecided) {
      result.tilt_within[k] = decision == TiltLimitTest::Decision::inside;
      continue;
    }
    if (!tilt_known) tilt = tilt_up_to_z(g, n);
    tilt_known = true;
    result.tilt_within[k] = tilt_limits.limits().contains(k == 0 ? tilt : -tilt);
  }
  return result;
}

RotaryAngles best_tilt_for_c(const MachineGeometry& g, const Vector3d& axis, double c_rad) {
  return held_c_tilt(g, axis, c_rad).angles();
}

RotaryAngles HeldCTilt::with_tilt(double tilt) const {
  return RotaryAngles{0.0, c_rad, 0.0, 1.0, sin_c, cos_c}.with_tilt(tilt);
}

HeldCTilt held_c_tilt(const MachineGeometry& g, const Vector3d& axis, double c_rad) {
  return held_c_tilt(g, axis, HeldCTilt{0.0, c_rad, std::sin(c_rad), std::cos(c_rad), 1.0});
}

HeldCTilt held_c_tilt(const MachineGeometry& g, const Vector3d& axis, const HeldCTilt& same_c) {
  // std::sin is odd and std::cos even (bit for bit), so C's sines give its physical angle's.
  const double c_rad = same_c.c_rad, sin_c = same_c.sin_c, cos_c = same_c.cos_c;
  // A cartesian machine's tilt is 0 and its realised axis +Z: the dot is axis.z exactly.
  if (g.type == KinematicsType::cartesian) return {0.0, c_rad, sin_c, cos_c, axis.z()};
  // Why the estimate holds: the realised axis is the unit vector at the tilt's angle in the
  // swept plane, which atan2 puts within an ulp or two of the projection's direction, so its
  // dot with the turned axis is |axis| times the projection's length, less its length times the
  // square of that angle's error (1e-31); C's rounded sines (the same both ways, within 5e-16
  // of orthogonal), the normalisation, the tilt's sines and the sums add a few 1e-16 each:
  // about 3e-15 in all against the 1e-13 claimed (kinematics_test measures it).
  const InSweptPlane p = in_swept_plane(g, axis.normalized(), {sign_of(g.c_sense) * sin_c, cos_c});
  const double reach2 = p.along * p.along + p.z * p.z;
  return {tilt_of_projection(g, p), c_rad, sin_c, cos_c, std::sqrt(reach2 * axis.squaredNorm())};
}

InverseSolution inverse(const MachineGeometry& g, const ToolPose& pose,
                        const InverseOptions& options) {
  const RotaryInverse rotaries = inverse_rotaries(g, pose.axis, options);
  InverseSolution solution;
  solution.singular = rotaries.singular;
  for (std::size_t k = 0; k < 2; ++k) {
    const RotaryJoints& r = rotaries.branch[k];
    solution.branch[k] = {linear_joints_for_tip(g, pose.tip_mm, r.tilt_rad, r.c_rad), r.tilt_rad,
                          r.c_rad};
  }
  return solution;
}

}  // namespace trunnion::motion
