#include "motion/kinematics.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "motion/rounding.hpp"

namespace trunnion::motion {
namespace {

using Eigen::Vector3d;
constexpr double kDeg = std::numbers::pi / 180.0;

struct NamedGeometry {
  const char* name;
  MachineGeometry geometry;
};

std::vector<NamedGeometry> geometries() {
  std::vector<NamedGeometry> all;
  for (TiltAxis axis : {TiltAxis::a_about_x, TiltAxis::b_about_y}) {
    for (RotationSense tilt_sense : {RotationSense::right_handed, RotationSense::left_handed}) {
      for (RotationSense c_sense : {RotationSense::right_handed, RotationSense::left_handed}) {
        MachineGeometry table;
        table.type = KinematicsType::table_table;
        table.tilt_axis = axis;
        table.tilt_sense = tilt_sense;
        table.c_sense = c_sense;
        table.c_axis_point_mm = {152.4, 101.6, 38.1};
        table.tilt_axis_point_mm = {-7.0, 88.9, 12.7};
        table.part_origin_mm = {150.0, 99.0, 41.1};
        all.push_back({"table-table offset", table});

        MachineGeometry head;
        head.type = KinematicsType::head_table;
        head.tilt_axis = axis;
        head.tilt_sense = tilt_sense;
        head.c_sense = c_sense;
        head.tool_length_mm = 77.36;
        head.c_axis_point_mm = {150.0, 140.0, -3.0};
        head.part_origin_mm = {148.0, 151.0, 2.0};
        all.push_back({"head-table", head});
      }
    }
  }
  MachineGeometry centred;
  centred.type = KinematicsType::table_table;
  all.push_back({"table-table centred", centred});
  return all;
}

Vector3d random_axis_outside_cone(std::mt19937_64& rng, double cone) {
  std::uniform_real_distribution<double> polar(cone + 1e-3, 100.0 * kDeg);
  std::uniform_real_distribution<double> azimuth(-std::numbers::pi, std::numbers::pi);
  const double t = polar(rng);
  const double a = azimuth(rng);
  return {std::sin(t) * std::cos(a), std::sin(t) * std::sin(a), std::cos(t)};
}

TEST(Kinematics, ForwardOfInverseReturnsThePoseForEveryGeometry) {
  std::mt19937_64 rng(20261213);
  std::uniform_real_distribution<double> coordinate(-120.0, 120.0);
  for (const auto& [name, g] : geometries()) {
    double worst_tip = 0.0;
    double worst_axis = 0.0;
    for (int i = 0; i < 2000; ++i) {
      const ToolPose pose{{coordinate(rng), coordinate(rng), coordinate(rng)},
                          random_axis_outside_cone(rng, 0.5 * kDeg)};
      const InverseSolution solution = inverse(g, pose, {});
      ASSERT_FALSE(solution.singular);
      for (const JointPosition& branch : solution.branch) {
        const ToolPose back = forward(g, branch);
        worst_tip = std::max(worst_tip, (back.tip_mm - pose.tip_mm).norm());
        worst_axis = std::max(worst_axis, (back.axis - pose.axis).norm());
      }
    }
    EXPECT_LT(worst_tip, 1e-9) << name;
    EXPECT_LT(worst_axis, 1e-12) << name;
  }
}

TEST(Kinematics, InverseOfForwardFindsTheJointsOnOneBranch) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> coordinate(-150.0, 150.0);
  std::uniform_real_distribution<double> tilt(2.0 * kDeg, 95.0 * kDeg);
  std::uniform_real_distribution<double> c(-720.0 * kDeg, 720.0 * kDeg);
  std::bernoulli_distribution negative(0.5);
  for (const auto& [name, g] : geometries()) {
    for (int i = 0; i < 2000; ++i) {
      const double t = negative(rng) ? -tilt(rng) : tilt(rng);
      const JointPosition joints{{coordinate(rng), coordinate(rng), coordinate(rng)}, t, c(rng)};
      const InverseSolution solution = inverse(g, forward(g, joints), {0.0, 0.0, joints.c_rad});
      const bool first = std::abs(solution.branch[0].tilt_rad - joints.tilt_rad) < 1e-9;
      const JointPosition& match = solution.branch[first ? 0 : 1];
      ASSERT_NEAR(match.tilt_rad, joints.tilt_rad, 1e-9) << name;
      ASSERT_NEAR(match.c_rad, joints.c_rad, 1e-9) << name << ": C unwrapped near the hint";
      ASSERT_LT((match.linear_mm - joints.linear_mm).norm(), 1e-9) << name;
    }
  }
}

TEST(Kinematics, CartesianKeepsTheNozzleVerticalAndMapsThePartOrigin) {
  MachineGeometry g;
  g.type = KinematicsType::cartesian;
  g.part_origin_mm = {100.0, 50.0, 0.3};
  const InverseSolution solution = inverse(g, ToolPose{{1.0, 2.0, 3.0}, {0.3, 0.0, 0.95}});
  EXPECT_TRUE((solution.branch[0].linear_mm - Vector3d(101.0, 52.0, 3.3)).norm() < 1e-12);
  EXPECT_EQ(solution.branch[0].tilt_rad, 0.0);
  const ToolPose back = forward(g, solution.branch[0]);
  EXPECT_TRUE((back.tip_mm - Vector3d(1.0, 2.0, 3.0)).norm() < 1e-12);
  EXPECT_TRUE((back.axis - Vector3d::UnitZ()).norm() < 1e-15);
}

// The reference BC machine, written out as its tool does: X = Ry(B) Rz(C) (p + (0,0,40.5)).
TEST(Kinematics, TableTableMatchesTheReferenceToolsClosedForm) {
  MachineGeometry g;
  g.type = KinematicsType::table_table;
  g.part_origin_mm = {0.0, 0.0, 40.5};
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> coordinate(-50.0, 50.0);
  std::uniform_real_distribution<double> angle(-3.0, 3.0);
  for (int i = 0; i < 500; ++i) {
    const Vector3d p(coordinate(rng), coordinate(rng), coordinate(rng));
    const double b = angle(rng);
    const double c = angle(rng);
    const Vector3d q = p + Vector3d(0, 0, 40.5);
    const Vector3d expected(
        std::cos(b) * std::cos(c) * q.x() - std::cos(b) * std::sin(c) * q.y() + std::sin(b) * q.z(),
        std::sin(c) * q.x() + std::cos(c) * q.y(),
        -std::sin(b) * std::cos(c) * q.x() + std::sin(b) * std::sin(c) * q.y() +
            std::cos(b) * q.z());
    EXPECT_LT((linear_joints_for_tip(g, p, b, c) - expected).norm(), 1e-12);
    // The nozzle (machine +Z) seen from the part.
    const Vector3d axis(-std::sin(b) * std::cos(c), std::sin(b) * std::sin(c), std::cos(b));
    EXPECT_LT((realised_axis(g, b, c) - axis).norm(), 1e-12);
  }
}

// LinuxCNC's xyzac-trt-kins and xyzbc-trt-kins forward transforms with their default
// (table right-handed) directions, written out from their documented form: rot-point is the
// C-axis point, the offsets are the tilt-axis point minus it, world = our table frame.
Vector3d linuxcnc_xyzac_forward(const Vector3d& rot, double dy, double dz, const Vector3d& j,
                                double a, double c) {
  const double x = j.x() - rot.x(), y = j.y() - dy - rot.y(), z = j.z() - dz - rot.z();
  return {std::cos(c) * x + std::sin(c) * std::cos(a) * y + std::sin(c) * std::sin(a) * z +
              std::sin(c) * dy + rot.x(),
          -std::sin(c) * x + std::cos(c) * std::cos(a) * y + std::cos(c) * std::sin(a) * z +
              std::cos(c) * dy + rot.y(),
          -std::sin(a) * y + std::cos(a) * z + dz + rot.z()};
}

Vector3d linuxcnc_xyzbc_forward(const Vector3d& rot, double dx, double dz, const Vector3d& j,
                                double b, double c) {
  const double x = j.x() - dx - rot.x(), y = j.y() - rot.y(), z = j.z() - dz - rot.z();
  return {std::cos(c) * std::cos(b) * x + std::sin(c) * y - std::cos(c) * std::sin(b) * z +
              std::cos(c) * dx + rot.x(),
          -std::sin(c) * std::cos(b) * x + std::cos(c) * y + std::sin(c) * std::sin(b) * z -
              std::sin(c) * dx + rot.y(),
          std::sin(b) * x + std::cos(b) * z + dz + rot.z()};
}

TEST(Kinematics, TableTableAgreesWithLinuxCncTrtKins) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> coordinate(-200.0, 200.0);
  std::uniform_real_distribution<double> angle(-4.0, 4.0);
  const Vector3d rot(152.4, 101.6, 38.1);
  const double d1 = -12.7, dz = -25.4;
  for (TiltAxis axis : {TiltAxis::a_about_x, TiltAxis::b_about_y}) {
    MachineGeometry g;
    g.type = KinematicsType::table_table;
    g.tilt_axis = axis;
    g.c_axis_point_mm = rot;
    g.tilt_axis_point_mm =
        axis == TiltAxis::a_about_x ? rot + Vector3d(33.0, d1, dz) : rot + Vector3d(d1, -41.0, dz);
    for (int i = 0; i < 500; ++i) {
      const JointPosition j{
          {coordinate(rng), coordinate(rng), coordinate(rng)}, angle(rng), angle(rng)};
      const Vector3d expected =
          axis == TiltAxis::a_about_x
              ? linuxcnc_xyzac_forward(rot, d1, dz, j.linear_mm, j.tilt_rad, j.c_rad)
              : linuxcnc_xyzbc_forward(rot, d1, dz, j.linear_mm, j.tilt_rad, j.c_rad);
      EXPECT_LT((forward(g, j).tip_mm - expected).norm(), 1e-9);
    }
  }
}

TEST(Kinematics, HeadTableTiltsAboutThePivotAboveTheTip) {
  MachineGeometry g;
  g.type = KinematicsType::head_table;
  g.tool_length_mm = 77.36;
  // B = +90 deg right-handed about Y swings the tip from below the pivot to -X of it.
  const JointPosition j{{10.0, 20.0, 30.0}, 90.0 * kDeg, 0.0};
  const ToolPose pose = forward(g, j);
  EXPECT_LT((pose.tip_mm - Vector3d(10.0 - 77.36, 20.0, 30.0 + 77.36)).norm(), 1e-9);
  EXPECT_LT((pose.axis - Vector3d::UnitX()).norm(), 1e-12);
}

TEST(Kinematics, SingularConeHoldsTheGivenCAndStaysWithinTheCone) {
  const double cone = 6.0 * kDeg;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> polar(0.0, cone * 0.999);
  std::uniform_real_distribution<double> azimuth(-std::numbers::pi, std::numbers::pi);
  for (const auto& [name, g] : geometries()) {
    for (int i = 0; i < 500; ++i) {
      const double t = polar(rng), a = azimuth(rng);
      const ToolPose pose{{5.0, -3.0, 2.0},
                          {std::sin(t) * std::cos(a), std::sin(t) * std::sin(a), std::cos(t)}};
      const double keep = azimuth(rng) * 3.0;
      const InverseSolution solution = inverse(g, pose, {cone, keep, 0.0});
      ASSERT_TRUE(solution.singular);
      EXPECT_DOUBLE_EQ(solution.branch[0].c_rad, keep) << name;
      for (const JointPosition& branch : solution.branch) {
        const ToolPose back = forward(g, branch);
        EXPECT_LT((back.tip_mm - pose.tip_mm).norm(), 1e-9) << name;
        EXPECT_LE(std::acos(std::clamp(back.axis.dot(pose.axis), -1.0, 1.0)), cone + 1e-12) << name;
      }
    }
  }
}

// The planner computes a waypoint's sines once and hands them to every function; those give
// the bits the bare angles give. A left-handed joint's physical angle is the negated joint:
// its sines are the joint's with the sine's sign flipped, which is exact only because std::sin
// is odd and std::cos even bit for bit. Compared with a right-handed machine at the negated
// joints (std::sin of the negated angle), both must agree to the last bit.
TEST(Kinematics, SharedSinesGiveTheBitsOfTheBareAngles) {
  const auto bits_equal = [](const Vector3d& a, const Vector3d& b) {
    return std::memcmp(a.data(), b.data(), sizeof(double) * 3) == 0;
  };
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> coordinate(-150.0, 150.0);
  std::uniform_real_distribution<double> angle(-7.0, 7.0);
  for (const auto& [name, g] : geometries()) {
    MachineGeometry right = g;
    right.tilt_sense = RotationSense::right_handed;
    right.c_sense = RotationSense::right_handed;
    const double tilt_sign = g.tilt_sense == RotationSense::left_handed ? -1.0 : 1.0;
    const double c_sign = g.c_sense == RotationSense::left_handed ? -1.0 : 1.0;
    for (int i = 0; i < 5000; ++i) {
      const Vector3d p(coordinate(rng), coordinate(rng), coordinate(rng));
      const double t = i % 100 == 0 ? 0.0 : angle(rng);
      const double c = i % 100 == 1 ? 0.0 : angle(rng);
      const RotaryAngles r = RotaryAngles::of(t, c);
      ASSERT_TRUE(bits_equal(realised_axis(g, r), realised_axis(g, t, c))) << name;
      ASSERT_TRUE(bits_equal(linear_joints_for_tip(g, p, r), linear_joints_for_tip(g, p, t, c)));
      ASSERT_TRUE(bits_equal(forward_tip(g, p, r), forward_tip(g, JointPosition{p, t, c})));
      const ToolPose pose = forward(g, JointPosition{p, t, c});
      ASSERT_TRUE(bits_equal(pose.tip_mm, forward_tip(g, p, r))) << name;
      ASSERT_TRUE(bits_equal(pose.axis, realised_axis(g, r))) << name;
      ASSERT_TRUE(bits_equal(realised_axis(g, r), realised_axis(right, tilt_sign * t, c_sign * c)))
          << name << " at " << t << ", " << c;
      ASSERT_TRUE(bits_equal(linear_joints_for_tip(g, p, r),
                             linear_joints_for_tip(right, p, tilt_sign * t, c_sign * c)))
          << name;
      ASSERT_TRUE(
          bits_equal(forward_tip(g, p, r), forward_tip(right, {p, tilt_sign * t, c_sign * c})))
          << name;
      const double other_tilt = angle(rng);
      const RotaryAngles turned = r.with_tilt(other_tilt);
      const RotaryAngles direct = RotaryAngles::of(other_tilt, c);
      ASSERT_EQ(std::memcmp(&turned, &direct, sizeof turned), 0);
    }
  }
}

TEST(Kinematics, InverseRotariesAreTheInversesJoints) {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> coordinate(-120.0, 120.0);
  std::uniform_real_distribution<double> hint(-10.0, 10.0);
  std::uniform_real_distribution<double> cone(0.0, 0.2);
  for (const auto& [name, g] : geometries()) {
    for (int i = 0; i < 2000; ++i) {
      const ToolPose pose{{coordinate(rng), coordinate(rng), coordinate(rng)},
                          random_axis_outside_cone(rng, i % 2 ? 0.0 : 0.3)};
      const InverseOptions options{i % 3 == 0 ? 0.0 : cone(rng), hint(rng), hint(rng)};
      const InverseSolution full = inverse(g, pose, options);
      const RotaryInverse rotaries = inverse_rotaries(g, pose.axis, options);
      ASSERT_EQ(full.singular, rotaries.singular) << name;
      for (std::size_t k = 0; k < 2; ++k) {
        ASSERT_EQ(std::bit_cast<std::uint64_t>(full.branch[k].tilt_rad),
                  std::bit_cast<std::uint64_t>(rotaries.branch[k].tilt_rad))
            << name;
        ASSERT_EQ(std::bit_cast<std::uint64_t>(full.branch[k].c_rad),
                  std::bit_cast<std::uint64_t>(rotaries.branch[k].c_rad))
            << name;
      }
    }
  }
}

// The held-C tilt with its sines, against the inverse it shortens, over axes all round (past
// the horizontal too) and C over several turns, C = 0 and -0 included.
TEST(Kinematics, BestTiltForCIsTheHeldInverseBitForBit) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> c_angle(-15.0, 15.0);
  for (const auto& [name, g] : geometries()) {
    for (int i = 0; i < 20000; ++i) {
      const Vector3d axis =
          i % 7 == 0 ? Vector3d::UnitZ() : Vector3d(unit(rng), unit(rng), unit(rng));
      const double c = i % 11 == 0 ? (i % 22 == 0 ? 0.0 : -0.0) : c_angle(rng);
      const RotaryInverse held = inverse_rotaries(g, axis, {std::numbers::pi, c, c});
      ASSERT_TRUE(held.singular);
      const RotaryAngles expected = RotaryAngles::of(held.branch[0].tilt_rad, held.branch[0].c_rad);
      const RotaryAngles got = best_tilt_for_c(g, axis, c);
      ASSERT_EQ(std::memcmp(&got, &expected, sizeof got), 0) << name << " at C " << c;
    }
  }
}

// The held-C tilt without its sines is best_tilt_for_c's, and its estimate of the realised
// axis' dot with the axis lies within the claimed error (measured: about 1e-15), for unit axes
// all round, axes a few 1e-13 off unit, axes on the tilt axis and along Z, C over turns and ±0.
TEST(Kinematics, HeldCTiltEstimatesTheRealisedDotWithinItsBound) {
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> c_angle(-15.0, 15.0);
  std::uniform_real_distribution<double> off_unit(-4e-13, 4e-13);
  double worst = 0.0;
  for (const auto& [name, g] : geometries()) {
    const Vector3d tilt_axis =
        g.tilt_axis == TiltAxis::a_about_x ? Vector3d::UnitX() : Vector3d::UnitY();
    for (int i = 0; i < 40000; ++i) {
      Vector3d axis = Vector3d(unit(rng), unit(rng), unit(rng)).normalized();
      if (i % 13 == 0) axis = i % 26 == 0 ? Vector3d::UnitZ() : tilt_axis;
      if (i % 5 == 0) axis *= 1.0 + off_unit(rng);
      const double c = i % 11 == 0 ? (i % 22 == 0 ? 0.0 : -0.0) : c_angle(rng);
      const HeldCTilt held = held_c_tilt(g, axis, c);
      const RotaryAngles expected = best_tilt_for_c(g, axis, c);
      const RotaryAngles got = held.angles();
      ASSERT_EQ(std::memcmp(&got, &expected, sizeof got), 0) << name << " at C " << c;
      // At the same C another axis' result lends its sines: the same bits, every field.
      const Vector3d other_axis(unit(rng), unit(rng), unit(rng));
      const HeldCTilt lent = held_c_tilt(g, axis, held_c_tilt(g, other_axis, c));
      ASSERT_EQ(std::memcmp(&lent, &held, sizeof lent), 0) << name << " at C " << c;
      const double dot = realised_axis(g, expected).dot(axis);
      const double error = std::abs(held.dot_estimate - dot);
      ASSERT_LE(error, HeldCTilt::kDotEstimateError) << name << " at C " << c;
      worst = std::max(worst, error);
    }
  }
  // Far inside the claim, which the rotary path's gates rely on.
  EXPECT_LT(worst, 0.1 * HeldCTilt::kDotEstimateError);
}

// C outside the cone turns the axis' azimuth onto the tilt's sweep direction w; the inverse
// takes atan2 of w's components as constants, which must be std::atan2's bits (signed zeros
// decide between π and -π, 0 and -0).
TEST(Kinematics, InverseCIsTheAzimuthDifferenceFromTheSweepDirection) {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> hint(-10.0, 10.0);
  for (const auto& [name, g] : geometries()) {
    const Vector3d u = g.tilt_axis == TiltAxis::a_about_x ? Vector3d::UnitX() : Vector3d::UnitY();
    const Vector3d head_direction = u.cross(Vector3d::UnitZ());
    const Vector3d w =
        g.type == KinematicsType::head_table ? head_direction : Vector3d(-head_direction);
    const double c_sign = g.c_sense == RotationSense::left_handed ? -1.0 : 1.0;
    for (int i = 0; i < 5000; ++i) {
      // Axes on the half planes where atan2(n.y, n.x) is ±π or ±0 too.
      Vector3d n = random_axis_outside_cone(rng, 0.0);
      if (i % 10 == 0) n.y() = i % 20 == 0 ? 0.0 : -0.0;
      const double near = i % 5 == 0 ? 0.0 : hint(rng);
      const RotaryInverse solution = inverse_rotaries(g, n, {0.0, 0.0, near});
      ASSERT_FALSE(solution.singular);
      const Vector3d unit_n = n.normalized();
      const double expected = unwrap_near(
          c_sign * (std::atan2(w.y(), w.x()) - std::atan2(unit_n.y(), unit_n.x())), near);
      ASSERT_EQ(std::bit_cast<std::uint64_t>(solution.branch[0].c_rad),
                std::bit_cast<std::uint64_t>(expected))
          << name << " azimuth of w " << std::atan2(w.y(), w.x());
    }
  }
}

// The rotary path's first pass: both branches' C and their tilt-limit decisions against
// inverse_rotaries' tilts tested with JointLimits::contains, bit for bit and decision for
// decision, over every polar angle (straight down included), limits placed within a few ulp of
// the axis' own tilt (where the cosine test must leave it to the angle), limits past ±π,
// empty and continuous ranges, and the zero axis.
TEST(Kinematics, InverseCWithinDecidesTheTiltLimitsAsTheAngleDoes) {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> polar(0.0, std::numbers::pi);
  std::uniform_real_distribution<double> azimuth(-std::numbers::pi, std::numbers::pi);
  std::uniform_real_distribution<double> limit(-4.0, 4.0);
  std::uniform_real_distribution<double> hint(-10.0, 10.0);
  std::uniform_int_distribution<int> ulps(-4, 4);
  std::size_t decided = 0, total = 0;
  for (const auto& [name, g] : geometries()) {
    for (int i = 0; i < 4000; ++i) {
      const double t = i % 97 == 0 ? std::numbers::pi : polar(rng);
      const double a = azimuth(rng);
      Vector3d n(std::sin(t) * std::cos(a), std::sin(t) * std::sin(a), std::cos(t));
      if (i % 13 == 0) n *= 1.0 + 1e-3 * (i % 5);  // not unit: normalised first
      if (i == 0) n = Vector3d::Zero();
      const double near = hint(rng);
      const RotaryInverse full = inverse_rotaries(g, n, {0.0, 0.0, near});
      JointLimits tilt;
      switch (i % 6) {
        case 0:  // random, possibly empty or past ±π
          tilt.min = limit(rng);
          tilt.max = limit(rng);
          break;
        case 1:
        case 2: {  // an edge within a few ulp of either branch's tilt
          double edge = full.branch[static_cast<std::size_t>(i % 2)].tilt_rad;
          for (int k = ulps(rng); k != 0; k += k > 0 ? -1 : 1) {
            edge = std::nextafter(edge, k > 0 ? 10.0 : -10.0);
          }
          tilt.min = i % 4 < 2 ? edge : -100.0 * kDeg;
          tilt.max = i % 4 < 2 ? 100.0 * kDeg : edge;
          break;
        }
        case 3:
          tilt.min = -100.0 * kDeg;
          tilt.max = 100.0 * kDeg;
          break;
        case 4:
          tilt.min = 0.0;
          tilt.max = i % 12 == 4 ? -0.0 : std::numbers::pi;
          break;
        default:
          tilt.continuous = true;
          break;
      }
      const TiltLimitTest test(g, tilt);
      const BranchCs within = inverse_c_within(g, n, {0.0, 0.0, near}, test);
      for (std::size_t k = 0; k < 2; ++k) {
        ASSERT_EQ(std::bit_cast<std::uint64_t>(within.c_rad[k]),
                  std::bit_cast<std::uint64_t>(full.branch[k].c_rad))
            << name << " axis " << n.transpose();
        ASSERT_EQ(within.tilt_within[k], tilt.contains(full.branch[k].tilt_rad))
            << name << " branch " << k << " tilt " << full.branch[k].tilt_rad << " in [" << tilt.min
            << ", " << tilt.max << "]";
        decided += test.decide(n.normalized(), k) != TiltLimitTest::Decision::undecided;
        ++total;
      }
    }
  }
  // The point of it: the angle is needed only near an edge (a third of these cases put one
  // within a few ulp of the axis' tilt on purpose) and for the zero axis.
  EXPECT_GT(decided, total / 2);
}

// The subdivision's skip: the exact tip of a table-table machine, its joints interpolated
// linearly, never strays from the chord of its ends by more than the bound, for moves from
// tiny to half-turn rotations, long and short linear moves, offset axes and centred ones.
TEST(Kinematics, ChordErrorBoundHoldsAlongTableTableMoves) {
  std::mt19937_64 rng(19);
  std::uniform_real_distribution<double> coordinate(-150.0, 150.0);
  std::uniform_real_distribution<double> angle(-4.0, 4.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double tightest = 0.0;  // the largest straying seen, as a fraction of the bound
  for (const auto& [name, g] : geometries()) {
    if (g.type != KinematicsType::table_table) continue;
    for (int i = 0; i < 3000; ++i) {
      const double scale = std::pow(10.0, -3.0 + (i % 4));  // turns 1e-3 .. 1 of a radian
      const Vector3d la(coordinate(rng), coordinate(rng), coordinate(rng));
      const Vector3d lb =
          i % 3 == 0
              ? la
              : Vector3d(la + Vector3d(unit(rng), unit(rng), unit(rng)) * (i % 2 ? 1.0 : 50.0));
      const double t0 = angle(rng), c0 = angle(rng);
      const double dt = i % 5 == 0 ? 0.0 : scale * unit(rng);
      const double dc = i % 7 == 0 ? 0.0 : scale * unit(rng);
      const double bound = table_table_chord_error_bound(g, la, lb, dt, dc);
      // The plain formula, the larger lever by two norms: the same bits (the root of the
      // larger square is the larger root).
      const double rate = std::abs(dt) + std::abs(dc);
      const double lever =
          std::max((la - g.tilt_axis_point_mm).norm(), (lb - g.tilt_axis_point_mm).norm());
      const double plain = 0.125 * (rate * rate * lever + 2.0 * rate * (lb - la).norm() +
                                    dc * dc * (g.tilt_axis_point_mm - g.c_axis_point_mm).norm());
      ASSERT_EQ(std::bit_cast<std::uint64_t>(bound), std::bit_cast<std::uint64_t>(plain))
          << name << " move " << i;
      const Vector3d tip_a = forward_tip(g, {la, t0, c0});
      const Vector3d tip_b = forward_tip(g, {lb, t0 + dt, c0 + dc});
      for (int k = 1; k < 32; ++k) {
        const double s = k / 32.0;
        const Vector3d tip = forward_tip(g, {la + s * (lb - la), t0 + s * dt, c0 + s * dc});
        const double straying = (tip - (tip_a + s * (tip_b - tip_a))).norm();
        ASSERT_LE(straying, bound + 1e-11) << name << " move " << i << " at " << s;
        if (bound > 1e-6) tightest = std::max(tightest, straying / bound);
      }
    }
  }
  // Not uselessly loose: some moves come within a factor of 4 of it.
  EXPECT_GT(tightest, 0.25);
}

// The planner's largest distance of several as the root of the largest square: a correctly
// rounded square root never decreases, so it is the largest root bit for bit, for squares
// apart by far, a few ulps apart, equal, zero, subnormal and huge.
TEST(Kinematics, TheRootOfTheLargestSquareIsTheLargestRoot) {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> exponent(-320.0, 300.0);
  std::uniform_int_distribution<int> ulps(0, 4);
  for (int i = 0; i < 1000000; ++i) {
    std::array<double, 3> squares{};
    squares[0] = i % 1000 == 0 ? 0.0 : std::pow(10.0, exponent(rng));
    for (std::size_t k = 1; k < 3; ++k) {
      double x = i % 2 ? squares[0] : std::pow(10.0, exponent(rng));
      for (int step = ulps(rng); step > 0; --step) x = std::nextafter(x, k == 1 ? 0.0 : 1e308);
      squares[k] = x;
    }
    const double root_of_largest = std::sqrt(std::max({squares[0], squares[1], squares[2]}));
    const double largest_root =
        std::max({std::sqrt(squares[0]), std::sqrt(squares[1]), std::sqrt(squares[2])});
    ASSERT_EQ(std::bit_cast<std::uint64_t>(root_of_largest),
              std::bit_cast<std::uint64_t>(largest_root))
        << squares[0] << " " << squares[1] << " " << squares[2];
  }
}

// The subdivision's samples: three quarter steps added to a move's start, against std::sin and
// std::cos of the angle the joints' interpolation gives there. The measured worst over 2 M
// such moves was 1.4e-15 (6.3 ulp of 1), which includes the reference angle's own rounding
// (up to 4.4e-16 for angles within 7 rad).
TEST(Kinematics, AngleAdditionStaysWithinNineUlpOfDirectSines) {
  constexpr double kBound = 2e-15;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> angle(-7.0, 7.0);
  double worst = 0.0;
  for (int i = 0; i < 200000; ++i) {
    const double tilt_from = angle(rng), c_from = angle(rng);
    const double scale = i % 2 ? 1.0 : 0.01;  // long turns and the usual small ones
    const double tilt_step = 0.25 * scale * (angle(rng) - tilt_from);
    const double c_step = 0.25 * scale * (angle(rng) - c_from);
    const RotaryAngles quarter = RotaryAngles::of(tilt_step, c_step);
    RotaryAngles sample = RotaryAngles::of(tilt_from, c_from);
    for (int k = 1; k <= 3; ++k) {
      sample = add_angles(sample, quarter);
      const RotaryAngles direct = RotaryAngles::of(tilt_from + k * tilt_step, c_from + k * c_step);
      worst =
          std::max({worst, std::abs(sample.sin_tilt - direct.sin_tilt),
                    std::abs(sample.cos_tilt - direct.cos_tilt),
                    std::abs(sample.sin_c - direct.sin_c), std::abs(sample.cos_c - direct.cos_c)});
      ASSERT_NEAR(sample.tilt_rad, direct.tilt_rad, 1e-14);
      ASSERT_NEAR(sample.c_rad, direct.c_rad, 1e-14);
    }
  }
  EXPECT_LE(worst, kBound);
}

TEST(Kinematics, UnwrapNearMovesByWholeTurns) {
  EXPECT_NEAR(unwrap_near(0.1, 4.0 * std::numbers::pi), 0.1 + 4.0 * std::numbers::pi, 1e-12);
  EXPECT_NEAR(unwrap_near(3.0, -3.0), 3.0 - 2.0 * std::numbers::pi, 1e-12);
  EXPECT_DOUBLE_EQ(unwrap_near(1.0, 1.2), 1.0);
}

TEST(Kinematics, SingularConeTestUsesTheAngleFromZ) {
  EXPECT_TRUE(within_singular_cone(Vector3d::UnitZ(), 0.0));
  const double t = 5.0 * kDeg;
  EXPECT_TRUE(within_singular_cone({std::sin(t), 0.0, std::cos(t)}, 6.0 * kDeg));
  EXPECT_FALSE(within_singular_cone({std::sin(t), 0.0, std::cos(t)}, 4.0 * kDeg));
  // The hoisted cosine's test is the same at and around the boundary.
  for (double cone : {0.0, 4.0 * kDeg, 6.0 * kDeg, std::numbers::pi}) {
    for (double z : {std::cos(cone), std::nextafter(std::cos(cone), 2.0),
                     std::nextafter(std::cos(cone), -2.0), 1.0, -1.0}) {
      const Vector3d axis(0.0, 0.0, z);
      EXPECT_EQ(within_cone_of_cosine(axis, std::cos(cone)), within_singular_cone(axis, cone));
    }
  }
}

// The inline rounding is the library's, bit for bit: halves and their neighbours either side,
// whole numbers, signed zeros, tiny and subnormal values, the 2^52 and 2^53 boundaries, huge
// values, infinities and NaN, and random values at many scales.
TEST(Rounding, MatchesTheLibraryBitForBit) {
  const auto bits = [](double v) { return std::bit_cast<std::uint64_t>(v); };
  std::vector<double> values = {0.0,
                                -0.0,
                                std::numeric_limits<double>::denorm_min(),
                                -std::numeric_limits<double>::denorm_min(),
                                std::numeric_limits<double>::min(),
                                std::numeric_limits<double>::max(),
                                -std::numeric_limits<double>::max(),
                                std::numeric_limits<double>::infinity(),
                                -std::numeric_limits<double>::infinity(),
                                std::numeric_limits<double>::quiet_NaN(),
                                kWholeFrom,
                                -kWholeFrom,
                                2.0 * kWholeFrom,
                                -2.0 * kWholeFrom,
                                0x1p62,
                                -0x1p62};
  for (double whole = -40.0; whole <= 40.0; whole += 1.0) {
    for (const double v : {whole, whole + 0.5, whole - 0.5}) {
      values.push_back(v);
      values.push_back(std::nextafter(v, 1e300));
      values.push_back(std::nextafter(v, -1e300));
    }
  }
  for (const double edge : {kWholeFrom, 2.0 * kWholeFrom}) {
    for (const double v : {edge, -edge, edge - 0.5, -edge + 0.5, edge - 1.5, -edge + 1.5}) {
      values.push_back(v);
      values.push_back(std::nextafter(v, 0.0));
      values.push_back(std::nextafter(v, 1e300));
      values.push_back(std::nextafter(v, -1e300));
    }
  }
  std::mt19937_64 rng(52);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_int_distribution<int> exponent(-30, 64);
  for (int i = 0; i < 400000; ++i) values.push_back(std::ldexp(unit(rng), exponent(rng)));
  for (const double v : values) {
    ASSERT_EQ(bits(round_half_away(v)), bits(std::round(v))) << v;
    ASSERT_EQ(bits(round_down(v)), bits(std::floor(v))) << v;
    if (std::abs(v) < 0x1p62) {
      ASSERT_EQ(floor_to_int(v), static_cast<std::int64_t>(std::floor(v))) << v;
    }
  }
}

}  // namespace
}  // namespace trunnion::motion
