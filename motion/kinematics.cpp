#include "motion/kinematics.hpp"

#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <numbers>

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

Rotation rotation_about_z(double angle) {
  const double c = std::cos(angle);
  const double s = std::sin(angle);
  return {{{{c, -s, 0}, {s, c, 0}, {0, 0, 1}}}};
}

Rotation rotation_about_tilt(TiltAxis axis, double angle) {
  const double c = std::cos(angle);
  const double s = std::sin(angle);
  if (axis == TiltAxis::a_about_x) return {{{{1, 0, 0}, {0, c, -s}, {0, s, c}}}};
  return {{{{c, 0, s}, {0, 1, 0}, {-s, 0, c}}}};
}

double sign_of(RotationSense sense) {
  return static_cast<double>(sense);
}

// Physical angles: right-handed rotations of the moving body about +X/+Y and +Z.
double tilt_angle(const MachineGeometry& g, double tilt_joint) {
  return sign_of(g.tilt_sense) * tilt_joint;
}
double c_angle(const MachineGeometry& g, double c_joint) {
  return sign_of(g.c_sense) * c_joint;
}

// With C turned so that the nozzle axis lies in the plane the tilt sweeps, the axis is
// cos(tilt) * Z + sin(tilt) * w. The table tilting the part one way is the head tilting
// the other way, hence the opposite w.
Vector3d tilt_sweep_direction(const MachineGeometry& g) {
  const Vector3d u = g.tilt_axis == TiltAxis::a_about_x ? Vector3d::UnitX() : Vector3d::UnitY();
  const Vector3d head_direction = u.cross(Vector3d::UnitZ());
  return g.type == KinematicsType::head_table ? head_direction : Vector3d(-head_direction);
}

}  // namespace

double unwrap_near(double angle_rad, double near_rad) {
  return angle_rad + kTurn * std::round((near_rad - angle_rad) / kTurn);
}

bool within_singular_cone(const Vector3d& axis, double cone_rad) {
  return axis.z() >= std::cos(cone_rad);
}

Vector3d realised_axis(const MachineGeometry& g, double tilt_rad, double c_rad) {
  const double tilt = tilt_angle(g, tilt_rad);
  const double c = c_angle(g, c_rad);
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
  return ToolPose{forward_tip(g, joints), realised_axis(g, joints.tilt_rad, joints.c_rad)};
}

Vector3d forward_tip(const MachineGeometry& g, const JointPosition& joints) {
  const double tilt = tilt_angle(g, joints.tilt_rad);
  const double c = c_angle(g, joints.c_rad);
  Vector3d table_point = joints.linear_mm;
  switch (g.type) {
    case KinematicsType::table_table: {
      // Undo the tilt about its axis, then the C rotation about its axis.
      const Vector3d untilted =
          g.tilt_axis_point_mm +
          rotation_about_tilt(g.tilt_axis, -tilt) * (joints.linear_mm - g.tilt_axis_point_mm);
      table_point = g.c_axis_point_mm + rotation_about_z(-c) * (untilted - g.c_axis_point_mm);
      break;
    }
    case KinematicsType::head_table: {
      const Vector3d pivot_to_tip = Vector3d(0, 0, -g.tool_length_mm);
      const Vector3d tip_machine =
          joints.linear_mm - pivot_to_tip + rotation_about_tilt(g.tilt_axis, tilt) * pivot_to_tip;
      table_point = g.c_axis_point_mm + rotation_about_z(-c) * (tip_machine - g.c_axis_point_mm);
      break;
    }
    case KinematicsType::cartesian:
      break;
  }
  return table_point - g.part_origin_mm;
}

Vector3d linear_joints_for_tip(const MachineGeometry& g, const Vector3d& tip_mm, double tilt_rad,
                               double c_rad) {
  const Vector3d table_point = tip_mm + g.part_origin_mm;
  const double tilt = tilt_angle(g, tilt_rad);
  const double c = c_angle(g, c_rad);
  switch (g.type) {
    case KinematicsType::table_table: {
      const Vector3d turned =
          g.c_axis_point_mm + rotation_about_z(c) * (table_point - g.c_axis_point_mm);
      return g.tilt_axis_point_mm +
             rotation_about_tilt(g.tilt_axis, tilt) * (turned - g.tilt_axis_point_mm);
    }
    case KinematicsType::head_table: {
      const Vector3d tip_machine =
          g.c_axis_point_mm + rotation_about_z(c) * (table_point - g.c_axis_point_mm);
      const Vector3d pivot_to_tip = Vector3d(0, 0, -g.tool_length_mm);
      return tip_machine + pivot_to_tip - rotation_about_tilt(g.tilt_axis, tilt) * pivot_to_tip;
    }
    case KinematicsType::cartesian:
      break;
  }
  return table_point;
}

InverseSolution inverse(const MachineGeometry& g, const ToolPose& pose,
                        const InverseOptions& options) {
  InverseSolution solution;
  if (g.type == KinematicsType::cartesian) {
    const JointPosition only{linear_joints_for_tip(g, pose.tip_mm, 0.0, 0.0), 0.0, 0.0};
    solution.branch = {only, only};
    solution.singular = within_singular_cone(pose.axis.normalized(), options.singular_cone_rad);
    return solution;
  }

  const Vector3d n = pose.axis.normalized();
  const Vector3d w = tilt_sweep_direction(g);
  double tilt = 0.0;
  double c = 0.0;
  solution.singular = within_singular_cone(n, options.singular_cone_rad);
  if (solution.singular) {
    // C is held; the tilt realises the projection of the axis on the plane it sweeps,
    // which is never farther from the requested axis than the cone is wide.
    c = c_angle(g, options.c_to_keep_rad);
    const Vector3d turned = rotation_about_z(c) * n;
    tilt = std::atan2(turned.dot(w), turned.z());
  } else {
    // Turn the axis' azimuth onto w, then tilt it up to Z.
    c = std::atan2(w.y(), w.x()) - std::atan2(n.y(), n.x());
    tilt = std::atan2(std::hypot(n.x(), n.y()), n.z());
  }

  const double tilt_joint = sign_of(g.tilt_sense) * tilt;
  const double c_joint = solution.singular
                             ? options.c_to_keep_rad
                             : unwrap_near(sign_of(g.c_sense) * c, options.c_near_rad);
  const double twin_c_joint = solution.singular
                                  ? c_joint + std::numbers::pi
                                  : unwrap_near(c_joint + std::numbers::pi, options.c_near_rad);
  solution.branch[0] = {linear_joints_for_tip(g, pose.tip_mm, tilt_joint, c_joint), tilt_joint,
                        c_joint};
  solution.branch[1] = {linear_joints_for_tip(g, pose.tip_mm, -tilt_joint, twin_c_joint),
                        -tilt_joint, twin_c_joint};
  return solution;
}

}  // namespace trunnion::motion
