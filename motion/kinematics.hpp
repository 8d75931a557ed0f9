// Machine kinematics of a five-axis printer: pure functions of a geometry value.
//
// Frames. The machine frame is fixed to the printer; with every joint at zero the table
// frame coincides with it. The part frame is the table frame moved by `part_origin_mm`:
// job coordinates are part-frame coordinates. The nozzle axis is a unit vector pointing
// from the tip up into the nozzle (the "printing direction" of curved-layer jobs).
//
// Units: mm and radians. Degrees exist only at the I/O edges.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>

#include "motion/limits.hpp"

namespace trunnion::motion {

enum class KinematicsType {
  table_table,  // tilt (A about X or B about Y) carries a rotary C table
  head_table,   // the head tilts about its pivot, the table rotates about C
  cartesian,    // planar three-axis: the nozzle axis is always +Z
};

enum class TiltAxis { a_about_x, b_about_y };

// Direction of a rotary joint: +1 when a positive joint value turns its body (the table,
// or the head for head-table) right-handed about the positive machine axis, -1 otherwise.
enum class RotationSense { right_handed = 1, left_handed = -1 };

struct MachineGeometry {
  KinematicsType type = KinematicsType::cartesian;
  TiltAxis tilt_axis = TiltAxis::b_about_y;
  // Where the C axis crosses the table plane, machine frame, all joints zero.
  Eigen::Vector3d c_axis_point_mm = Eigen::Vector3d::Zero();
  // Any point on the table-table tilt axis, machine frame, all joints zero.
  Eigen::Vector3d tilt_axis_point_mm = Eigen::Vector3d::Zero();
  // Origin of the part frame in the table frame.
  Eigen::Vector3d part_origin_mm = Eigen::Vector3d::Zero();
  RotationSense tilt_sense = RotationSense::right_handed;
  RotationSense c_sense = RotationSense::right_handed;
  // head-table: distance from the tilt pivot down to the nozzle tip.
  double tool_length_mm = 0.0;
};

// The five joints. For table-table and cartesian machines x, y, z place the nozzle tip in
// the machine frame; for head-table they place the tip as it would be with tilt at zero,
// so that a head-table machine with tilt zero behaves like a three-axis one.
struct JointPosition {
  Eigen::Vector3d linear_mm = Eigen::Vector3d::Zero();
  double tilt_rad = 0.0;
  double c_rad = 0.0;
};

// Tool tip and nozzle axis in the part frame.
struct ToolPose {
  Eigen::Vector3d tip_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
};

struct InverseOptions {
  // A nozzle axis within this angle of the C axis is singular: C is not determined by it,
  // so `c_to_keep_rad` is held and the tilt realises the axis as closely as it can.
  double singular_cone_rad = 0.0;
  double c_to_keep_rad = 0.0;
  // Outside the cone, both solutions' C is unwrapped to lie within half a turn of this.
  double c_near_rad = 0.0;
};

// The two closed-form solutions: branch[1] is branch[0] with tilt negated and C turned by
// half a turn. Both realise the same nozzle axis and tip. For a cartesian machine both
// branches are the same and the realised axis is always +Z.
struct InverseSolution {
  std::array<JointPosition, 2> branch;
  bool singular = false;
};

// Rotary joints with their sines and cosines, for callers that evaluate the kinematics
// several times at the same joints (the planner: head check, linear joints, the next move's
// subdivision samples). A function given them computes what it computes from the bare angles,
// bit for bit, without the trigonometry.
struct RotaryAngles {
  double tilt_rad = 0.0;
  double c_rad = 0.0;
  double sin_tilt = 0.0;
  double cos_tilt = 1.0;
  double sin_c = 0.0;
  double cos_c = 1.0;

  // std::sin and std::cos of both joints.
  static RotaryAngles of(double tilt_rad, double c_rad);
  // The same C (its sines kept), another tilt.
  RotaryAngles with_tilt(double tilt_rad) const;
};

// a + b by angle addition (a complex product per joint), no trigonometry: within a few ulp of
// RotaryAngles::of(a.tilt_rad + b.tilt_rad, a.c_rad + b.c_rad), not bit for bit the same
// (tests/kinematics_test.cpp states the bound).
RotaryAngles add_angles(const RotaryAngles& a, const RotaryAngles& b);

ToolPose forward(const MachineGeometry& geometry, const JointPosition& joints);

// forward(...).tip_mm alone, computed the same way (bit for bit), without the axis: half the
// trigonometry, for callers that only check where the tip goes (the planner's subdivision).
Eigen::Vector3d forward_tip(const MachineGeometry& geometry, const JointPosition& joints);
Eigen::Vector3d forward_tip(const MachineGeometry& geometry, const Eigen::Vector3d& linear_mm,
                            const RotaryAngles& rotary);

// The rotary half of the inverse: each branch's tilt and C, the same bits as inverse(...)'s,
// without the linear joints (and their trigonometry).
struct RotaryJoints {
  double tilt_rad = 0.0;
  double c_rad = 0.0;
};
struct RotaryInverse {
  std::array<RotaryJoints, 2> branch;
  bool singular = false;
};
RotaryInverse inverse_rotaries(const MachineGeometry& geometry, const Eigen::Vector3d& axis,
                               const InverseOptions& options = {});

// Whether the tilts of inverse_rotaries' branches outside the singular cone, ±sense·θ with θ
// = atan2(hypot(n.x, n.y), n.z) of the unit axis n, lie within a joint's limits, decided from
// n.z against the cosines of the limits moved 1e-9 rad either way (computed once here), so
// that θ is needed only for an axis within about 1e-9 rad of a limit.
class TiltLimitTest {
 public:
  enum class Decision { inside, outside, undecided };
  TiltLimitTest(const MachineGeometry& geometry, const JointLimits& tilt);
  // For branch 0 (tilt sense·θ) or 1 (-sense·θ): the decision of limits().contains(tilt), or
  // undecided (the caller computes the tilt).
  Decision decide(const Eigen::Vector3d& unit_axis, std::size_t branch) const;
  const JointLimits& limits() const { return tilt_; }

 private:
  static constexpr double kMargin = 1e-9;         // rad, the limits moved either way
  static constexpr double kCosineMargin = 1e-12;  // on their cosines
  struct Branch {
    bool empty = false;  // no θ in [0, π] is admitted: left to the angle
    bool lo_holds_always = false;
    double lo_holds_below = 0.0;  // n.z below this: θ above the lower limit
    double lo_fails_above = 0.0;  // n.z above this: θ below it
    double hi_holds_above = 0.0;  // n.z above this: θ below the upper limit
    double hi_fails_below = 0.0;  // n.z below this: θ above it
  };
  bool continuous_ = false;
  JointLimits tilt_;
  std::array<Branch, 2> branch_{};
};

// inverse_rotaries(geometry, axis, options)'s branches' C, bit for bit, and for each branch
// whether its tilt lies within `tilt_limits`: the same decisions as limits().contains(tilt),
// with the tilt's atan2 and hypot computed only where TiltLimitTest leaves it undecided (the
// rotary path's first pass, which compares the tilt with its limits and nothing else).
struct BranchCs {
  std::array<double, 2> c_rad{};
  std::array<bool, 2> tilt_within{};
};
BranchCs inverse_c_within(const MachineGeometry& geometry, const Eigen::Vector3d& axis,
                          const InverseOptions& options, const TiltLimitTest& tilt_limits);

// The tilt that realises `axis` most closely with C held at `c_rad`, with both joints' sines:
// inverse_rotaries(geometry, axis, {π, c_rad, c_rad}).branch[0] (C held everywhere) passed to
// RotaryAngles::of, bit for bit, with one sine and cosine of C instead of two and no cone test.
// A cartesian machine has no tilt: 0.
RotaryAngles best_tilt_for_c(const MachineGeometry& geometry, const Eigen::Vector3d& axis,
                             double c_rad);

// best_tilt_for_c without the tilt's sines (the rotary path needs them only where a tilt gate
// decides its string), and an estimate of how closely that tilt realises the axis.
struct HeldCTilt {
  double tilt_rad = 0.0;  // best_tilt_for_c's, bit for bit
  double c_rad = 0.0;
  double sin_c = 0.0;  // C's sines, std::sin's and std::cos's
  double cos_c = 1.0;
  // realised_axis(g, angles()).dot(axis) is within kDotEstimateError of this for an axis whose
  // squared norm is within 1e-12 of 1: it is |axis| times the length of the (normalised) axis'
  // projection on the plane the tilt sweeps at this C, the cosine of the least deviation.
  double dot_estimate = 1.0;
  static constexpr double kDotEstimateError = 1e-13;
  // The joints with the tilt's sines: best_tilt_for_c's bits.
  RotaryAngles angles() const { return with_tilt(tilt_rad); }
  // C with its sines and another tilt with std::sin's and std::cos's.
  RotaryAngles with_tilt(double tilt) const;
};
HeldCTilt held_c_tilt(const MachineGeometry& geometry, const Eigen::Vector3d& axis, double c_rad);
// The same for another axis at `same_c`'s C, whose sines it reuses: held_c_tilt(geometry, axis,
// same_c.c_rad) bit for bit, without C's sine and cosine (the rotary path's C is often flat).
HeldCTilt held_c_tilt(const MachineGeometry& geometry, const Eigen::Vector3d& axis,
                      const HeldCTilt& same_c);

InverseSolution inverse(const MachineGeometry& geometry, const ToolPose& pose,
                        const InverseOptions& options = {});

// The linear joints that put the part-frame point `tip_mm` under the nozzle for the given
// rotary joints: the position half of the inverse, used wherever the rotaries are chosen.
Eigen::Vector3d linear_joints_for_tip(const MachineGeometry& geometry,
                                      const Eigen::Vector3d& tip_mm, double tilt_rad, double c_rad);
Eigen::Vector3d linear_joints_for_tip(const MachineGeometry& geometry,
                                      const Eigen::Vector3d& tip_mm, const RotaryAngles& rotary);

// For a table-table machine, an upper bound on how far the exact part-frame tip strays from
// the chord of its ends while the joints move linearly from (linear_a, tilt, C) to (linear_b,
// tilt + tilt_turn, C + c_turn), whatever tilt and C: the tip is R(s)·q(s) + Rz(s)·d (q the
// linear joints from the tilt axis point, d that point from the C axis point), whose second
// derivative is at most W²·max|q| + 2W·|Δq| + Δc²·|d|, W = |Δtilt| + |ΔC| (the rotations'
// rates add); a curve strays from its chord by at most an eighth of that. No rounding.
double table_table_chord_error_bound(const MachineGeometry& geometry,
                                     const Eigen::Vector3d& linear_a_mm,
                                     const Eigen::Vector3d& linear_b_mm, double tilt_turn_rad,
                                     double c_turn_rad);

// The nozzle axis in the part frame that the rotary joints realise.
Eigen::Vector3d realised_axis(const MachineGeometry& geometry, double tilt_rad, double c_rad);
Eigen::Vector3d realised_axis(const MachineGeometry& geometry, const RotaryAngles& rotary);

// True when the unit `axis` is within `cone_rad` of the C axis (+Z of the part frame).
bool within_singular_cone(const Eigen::Vector3d& axis, double cone_rad);
// The same test given the cone's cosine, for callers that test many axes against one cone.
bool within_cone_of_cosine(const Eigen::Vector3d& axis, double cos_cone);

// `angle_rad` moved by whole turns to lie within half a turn of `near_rad`.
double unwrap_near(double angle_rad, double near_rad);

}  // namespace trunnion::motion
