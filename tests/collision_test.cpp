#include "planner/collision.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "jobs/waypoint_job.hpp"
#include "machine_profiles/profile.hpp"
#include "planner/plan.hpp"
#include "planner/timing.hpp"

namespace trunnion::planner {
namespace {

using Eigen::Vector3d;
using profile::HeadModel;
using profile::HeadShape;

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSource = TRUNNION_SOURCE_DIR;

// Default cone: bare nozzle 0.5 mm radius up to 2 mm, then 3 mm widening by tan 40° up to 40 mm.
HeadModel cone() {
  return HeadModel{};
}

HeadModel cylinder() {
  HeadModel h;
  h.shape = HeadShape::cylinder;
  h.radius_mm = 5.0;
  h.half_angle_rad = 0.0;
  h.height_mm = 20.0;
  return h;
}

// The default nozzle under another upper part: a cone of that height, radius and half angle,
// or a cylinder of that radius and height.
HeadModel cone(double height_mm, double radius_mm, double half_angle_deg) {
  HeadModel h = cone();
  h.height_mm = height_mm;
  h.radius_mm = radius_mm;
  h.half_angle_rad = half_angle_deg * kDeg;
  return h;
}

HeadModel cylinder(double radius_mm, double height_mm) {
  HeadModel h = cylinder();
  h.radius_mm = radius_mm;
  h.height_mm = height_mm;
  return h;
}

// One point against one head: the volume holds only that point. The default cell (0.04 mm,
// subcells of 5 µm, 8.7 µm across) is fine enough for the definition's own edges below.
bool touches(const HeadModel& head, const Vector3d& point, const Vector3d& tip = Vector3d::Zero(),
             const Vector3d& axis = Vector3d::UnitZ(), double ignore = 0.0, double cell = 0.04) {
  PrintedVolume volume(cell);
  volume.add(point);
  return volume.head_touches(head, tip, axis, ignore);
}

// The definition, point by point.
bool inside_by_definition(const HeadModel& head, const Vector3d& q, const Vector3d& tip,
                          const Vector3d& axis, double ignore) {
  const Vector3d a = axis.normalized();
  const double h = (q - tip).dot(a);
  if (h <= std::max(ignore, 0.0) || h > head.height_mm) return false;
  const double r = (q - tip - h * a).norm();
  return r < head_radius_at(head, h);
}

// What a reported touch guarantees: the subcell centre it returns lies within the solid grown
// by `k` (the subcell's half diagonal) along the axis and, for the cone, by k·sqrt(1 + tan²)
// across it (the distance to a cone's surface is the radial gap times its cosine).
bool inside_grown(const HeadModel& head, const Vector3d& q, const Vector3d& tip,
                  const Vector3d& axis, double ignore, double k) {
  const Vector3d a = axis.normalized();
  const double h = (q - tip).dot(a);
  if (h <= std::max(ignore, 0.0) - k || h > head.height_mm + k) return false;
  const double r = (q - tip - h * a).norm();
  const double slope = head.shape == HeadShape::cylinder ? 0.0 : std::tan(head.half_angle_rad);
  const bool in_nozzle = h <= head.nozzle_length_mm + k && r < head.nozzle_radius_mm + k;
  const double upper = head.radius_mm + (h - head.nozzle_length_mm) * slope;
  return in_nozzle || r < upper + k * std::sqrt(1.0 + slope * slope);
}

TEST(Collision, ConeRadiusFollowsTheProfileFormula) {
  const HeadModel h = cone();
  EXPECT_DOUBLE_EQ(head_radius_at(h, 1.0), 0.5);
  EXPECT_DOUBLE_EQ(head_radius_at(h, 2.0), 0.5);  // the nozzle up to and including 2 mm
  EXPECT_NEAR(head_radius_at(h, 10.0), 3.0 + 8.0 * std::tan(40.0 * kDeg), 1e-12);
  EXPECT_NEAR(head_radius_at(h, 10.0), 9.7128, 1e-4);
  EXPECT_DOUBLE_EQ(head_radius_at(cylinder(), 15.0), 5.0);
}

TEST(Collision, APreparedHeadKeepsTheConesSlopeAndScale) {
  const HeadSolid prepared(cone());
  EXPECT_NEAR(prepared.slope, std::tan(40.0 * kDeg), 1e-15);
  EXPECT_NEAR(prepared.cone_scale, std::cos(40.0 * kDeg), 1e-15);  // 1 / sqrt(1 + tan²)
  HeadModel tilted_cylinder = cylinder();
  tilted_cylinder.half_angle_rad = 30.0 * kDeg;  // ignored: a cylinder does not widen
  const HeadSolid straight(tilted_cylinder);
  EXPECT_EQ(straight.slope, 0.0);
  EXPECT_EQ(straight.cone_scale, 1.0);
  // Queried through the prepared head, the answers are the model's.
  PrintedVolume volume(2.0);
  volume.add({0.0, 0.0, 5.0});
  EXPECT_TRUE(volume.head_touches(prepared, Vector3d::Zero(), Vector3d::UnitZ(), 0.0));
  EXPECT_FALSE(volume.head_touches(prepared, {20.0, 0.0, 0.0}, Vector3d::UnitZ(), 0.0));
}

TEST(Collision, PointsInsideAndOutsideTheCone) {
  const HeadModel h = cone();
  EXPECT_TRUE(touches(h, {0.0, 0.0, 1.0}));    // on the nozzle's axis
  EXPECT_TRUE(touches(h, {0.45, 0.0, 1.9}));   // in the bare nozzle (r 0.45 < 0.5)
  EXPECT_FALSE(touches(h, {0.6, 0.0, 1.0}));   // beside the bare nozzle
  EXPECT_TRUE(touches(h, {2.9, 0.0, 2.5}));    // r(2.5) = 3.4195
  EXPECT_FALSE(touches(h, {3.5, 0.0, 2.5}));   //
  EXPECT_TRUE(touches(h, {0.0, 9.70, 10.0}));  // r(10) = 9.7128
  EXPECT_FALSE(touches(h, {0.0, 9.73, 10.0}));
  EXPECT_TRUE(touches(h, {-6.0, -6.8, 10.0}));   // |r| = 9.069
  EXPECT_FALSE(touches(h, {-6.9, -6.9, 10.0}));  // |r| = 9.758
  EXPECT_TRUE(touches(h, {0.0, 34.8, 40.0}));    // r(40) = 34.886, h = height still inside
  EXPECT_FALSE(touches(h, {0.0, 0.0, 40.01}));   // above the head
  EXPECT_FALSE(touches(h, {0.0, 0.0, -0.1}));    // below the tip
  // The tip itself (h = 0) is not above it, but within the grid's resolution of the solid.
  EXPECT_TRUE(touches(h, {0.0, 0.0, 0.0}));
  EXPECT_FALSE(touches(h, {0.0, 0.0, -0.01}));
}

TEST(Collision, PointsInsideAndOutsideTheCylinder) {
  const HeadModel h = cylinder();
  EXPECT_TRUE(touches(h, {0.4, 0.0, 1.5}));  // the bare nozzle below 2 mm
  EXPECT_FALSE(touches(h, {0.6, 0.0, 1.5}));
  EXPECT_TRUE(touches(h, {4.9, 0.0, 3.0}));
  EXPECT_FALSE(touches(h, {5.1, 0.0, 3.0}));
  EXPECT_TRUE(touches(h, {3.0, -3.9, 19.9}));  // r 4.92, just under the top
  EXPECT_FALSE(touches(h, {4.9, 0.0, 20.1}));  // above the top
  EXPECT_FALSE(touches(h, {9.0, 0.0, 15.0}));  // where the 40° cone would be
  EXPECT_TRUE(touches(cone(), {9.0, 0.0, 15.0}));
}

TEST(Collision, TheIgnoreBandAlongTheAxis) {
  const HeadModel h = cone();
  EXPECT_TRUE(touches(h, {0.0, 0.0, 0.5}, Vector3d::Zero(), Vector3d::UnitZ(), 0.4));
  EXPECT_FALSE(touches(h, {0.0, 0.0, 0.5}, Vector3d::Zero(), Vector3d::UnitZ(), 0.6));
  EXPECT_FALSE(touches(h, {0.0, 0.0, 0.59}, Vector3d::Zero(), Vector3d::UnitZ(), 0.6));
  // The band is a slab across the whole head, not a cylinder about the axis.
  EXPECT_FALSE(touches(h, {3.2, 0.0, 2.5}, Vector3d::Zero(), Vector3d::UnitZ(), 2.6));
  EXPECT_TRUE(touches(h, {3.2, 0.0, 2.5}, Vector3d::Zero(), Vector3d::UnitZ(), 2.4));
  // A band above the head's top leaves nothing; a negative band ignores nothing below the tip.
  EXPECT_FALSE(touches(h, {0.0, 0.0, 30.0}, Vector3d::Zero(), Vector3d::UnitZ(), 41.0));
  EXPECT_FALSE(touches(h, {0.0, 0.0, -0.2}, Vector3d::Zero(), Vector3d::UnitZ(), -1.0));
}

TEST(Collision, TiltedAxis) {
  const HeadModel h = cone();
  const Vector3d tip(10.0, -5.0, 3.0);
  const Vector3d a(std::sin(30.0 * kDeg), 0.0, std::cos(30.0 * kDeg));
  const Vector3d across(std::cos(30.0 * kDeg), 0.0, -std::sin(30.0 * kDeg));  // ⊥ a, in XZ
  EXPECT_TRUE(touches(h, tip + 10.0 * a + 9.70 * across, tip, a));
  EXPECT_FALSE(touches(h, tip + 10.0 * a + 9.73 * across, tip, a));
  EXPECT_TRUE(touches(h, tip + 10.0 * a - 9.70 * across, tip, a));
  EXPECT_TRUE(touches(h, tip + 10.0 * a + Vector3d(0.0, 9.70, 0.0), tip, a));
  EXPECT_FALSE(touches(h, tip + 10.0 * a + Vector3d(0.0, -9.73, 0.0), tip, a));
  // 1.5 mm up the tilted nozzle: inside it, but beside a vertical one (h 1.30, r 0.75).
  EXPECT_TRUE(touches(h, tip + 1.5 * a, tip, a));
  EXPECT_FALSE(touches(h, tip + 1.5 * a, tip, Vector3d::UnitZ()));
  // The axis need not be unit length.
  EXPECT_TRUE(touches(h, tip + 1.5 * a, tip, 3.0 * a));
  // A zero axis names no head.
  EXPECT_FALSE(touches(h, tip + 1.5 * a, tip, Vector3d::Zero()));
}

TEST(Collision, EmptyVolumeTouchesNothing) {
  const PrintedVolume volume;
  EXPECT_EQ(volume.size(), 0u);
  EXPECT_TRUE(volume.empty());
  EXPECT_FALSE(volume.head_touches(cone(), Vector3d::Zero(), Vector3d::UnitZ(), 0.0));
  EXPECT_FALSE(volume.touching_point(cone(), Vector3d::Zero(), Vector3d::UnitZ(), 0.0));
}

TEST(Collision, CellBoundariesAndNegativeCoordinates) {
  // Points on and beside the boundaries of 2 mm cells around the origin, tip in another cell.
  const HeadModel h = cone();
  const Vector3d tip(-0.05, -0.05, -3.0);
  const Vector3d up = Vector3d::UnitZ();
  for (double cell : {2.0, 0.04}) {  // the planner's cells, and fine ones
    EXPECT_TRUE(touches(h, {0.0, 0.0, -2.0}, tip, up, 0.0, cell));   // a corner shared by 8 cells
    EXPECT_TRUE(touches(h, {-2.0, 0.0, 0.0}, tip, up, 0.0, cell));   // r 1.95 at h 3 < r(3) 3.84
    EXPECT_TRUE(touches(h, {0.3, 0.1, -2.0}, tip, up, 0.0, cell));   // r 0.38 in the nozzle
    EXPECT_TRUE(touches(h, {-4.0, -4.0, 4.0}, tip, up, 0.0, cell));  // r 5.59 at h 7 < r(7) 7.2
  }
  // Outside by more than the fine cells' resolution, less than the planner's (0.43 mm).
  EXPECT_FALSE(touches(h, {0.6, -0.05, -2.0}, tip));  // r 0.65 beside the nozzle
  EXPECT_TRUE(touches(h, {0.6, -0.05, -2.0}, tip, up, 0.0, 2.0));
  EXPECT_FALSE(touches(h, {-4.0, -4.0, 0.0}, tip));  // r 5.59 at h 3 > r(3)
  EXPECT_TRUE(touches(h, {-0.1, -0.1, -2.0}, tip, Vector3d::UnitZ(), 0.0, 0.3));
  // Far outside stays outside at the planner's cells.
  EXPECT_FALSE(touches(h, {3.0, 0.0, -2.5}, tip, up, 0.0, 2.0));    // r 3.05 at h 0.5
  EXPECT_FALSE(touches(h, {-4.0, -4.0, -1.0}, tip, up, 0.0, 2.0));  // r 5.59 at h 2, r(2) 3

  // The grid against the definition, every point and head for several cell sizes: no point
  // inside is missed, and every touch is within the resolution.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> coordinate(-12.0, 12.0);
  std::uniform_real_distribution<double> component(-1.0, 1.0);
  std::vector<Vector3d> points(1500);
  for (Vector3d& p : points) p = {coordinate(rng), coordinate(rng), coordinate(rng)};
  const HeadModel small = cone(6.0, 1.0, 20.0);
  const HeadModel thin = cylinder(2.0, 9.0);
  for (const HeadModel& head : {small, thin}) {
    for (double cell : {0.3, 1.0, 2.0, 7.0}) {
      PrintedVolume volume(cell);
      for (const Vector3d& p : points) volume.add(p);
      ASSERT_EQ(volume.size(), points.size());
      int agreed_touching = 0, conservative = 0;
      const double k = 0.5 * volume.resolution_mm() * (1.0 + 1e-6);
      for (int q = 0; q < 300; ++q) {
        const Vector3d query_tip(coordinate(rng), coordinate(rng), coordinate(rng));
        const Vector3d axis(component(rng), component(rng), component(rng));
        const double ignore = 0.5 * (component(rng) + 1.0);
        bool expected = false;
        for (const Vector3d& p : points)
          expected = expected || inside_by_definition(head, p, query_tip, axis, ignore);
        const auto found = volume.touching_point(head, query_tip, axis, ignore);
        if (expected) {
          ASSERT_TRUE(found.has_value()) << "cell " << cell << " query " << q;
          ++agreed_touching;
        }
        if (found) {
          EXPECT_TRUE(inside_grown(head, *found, query_tip, axis, ignore, k));
          // The subcell it names holds a printed point.
          double nearest = 1e9;
          for (const Vector3d& p : points) nearest = std::min(nearest, (p - *found).norm());
          EXPECT_LE(nearest, k) << "cell " << cell << " query " << q;
          if (!expected) ++conservative;
        }
      }
      RecordProperty("cell_" + std::to_string(cell) + "_conservative", conservative);
      // Both answers occur, so the comparison means something.
      EXPECT_GT(agreed_touching, 20) << "cell " << cell;
      EXPECT_LT(agreed_touching, 280) << "cell " << cell;
    }
  }
}

// The plain computation the query must agree with: every occupied subcell (the subcell of each
// point, as PrintedVolume::add sets it) in the cells of the head solid's bounding box, each put
// to the exact test on its own (the lower bound on its centre's distance from the solid, less
// its reach, as planner/collision.cpp states it). No blocks, no walk order, no pruning.
struct PlainVolume {
  double cell;
  std::vector<Vector3d> centres;  // of the occupied subcells, each once

  PlainVolume(double cell_mm, const std::vector<Vector3d>& points) : cell(cell_mm) {
    std::vector<std::array<long long, 6>> seen;
    for (const Vector3d& p : points) {
      std::array<long long, 6> key{};
      for (int k = 0; k < 3; ++k) {
        const double c = std::floor(p[k] / cell);
        key[k] = static_cast<long long>(c);
        key[k + 3] = std::clamp(static_cast<long long>(std::floor((p[k] - cell * c) * 8.0 / cell)),
                                0LL, 7LL);
      }
      if (std::find(seen.begin(), seen.end(), key) != seen.end()) continue;
      seen.push_back(key);
      Vector3d centre;
      for (int k = 0; k < 3; ++k) {
        centre[k] = cell * static_cast<double>(key[k]) +
                    (static_cast<double>(key[k + 3]) + 0.5) * cell / 8.0;
      }
      centres.push_back(centre);
    }
  }

  // Whether a subcell about `centre` may meet the solid (the query's exact test).
  static bool subcell_touches(const HeadModel& head, const Vector3d& centre, const Vector3d& tip,
                              const Vector3d& a, double h_lo, double sub) {
    const double slope = head.shape == HeadShape::cylinder ? 0.0 : std::tan(head.half_angle_rad);
    const double slack = 1.0 + 1e-6;
    const double along = 0.5 * sub * a.lpNorm<1>() * slack;
    const double across = 0.5 * std::sqrt(3.0) * sub * slack;
    const Vector3d d = centre - tip;
    const double h = d.dot(a);
    const double slab = std::max(h_lo - (h + along), (h - along) - head.height_mm);
    if (slab > 0.0) return false;
    if (slab == 0.0) return true;
    const double r = std::sqrt(std::max(0.0, d.squaredNorm() - h * h));
    const double radius = head.radius_mm + (h - head.nozzle_length_mm) * slope;
    const double upper =
        std::max((r - radius) / std::sqrt(1.0 + slope * slope), head.nozzle_length_mm - h);
    const double nozzle = std::max(r - head.nozzle_radius_mm, h - head.nozzle_length_mm);
    return std::min(upper, nozzle) - across <= 0.0;
  }

  // Whether a cell lies in the bounding box the query takes the solid to lie in.
  bool cell_in_box(const HeadModel& head, const Vector3d& centre, const Vector3d& tip,
                   const Vector3d& a, double h_lo) const {
    const double slope = head.shape == HeadShape::cylinder ? 0.0 : std::tan(head.half_angle_rad);
    const auto upper_radius = [&](double h) {
      return head.radius_mm + (h - head.nozzle_length_mm) * slope;
    };
    const double r_lo =
        std::max(head.nozzle_radius_mm, upper_radius(std::max(h_lo, head.nozzle_length_mm)));
    const double r_hi = std::max(r_lo, upper_radius(head.height_mm));
    for (int k = 0; k < 3; ++k) {
      const double spread = std::sqrt(std::max(0.0, 1.0 - a[k] * a[k]));
      const double lo_end = tip[k] + h_lo * a[k], hi_end = tip[k] + head.height_mm * a[k];
      const double box_lo = std::min(lo_end - r_lo * spread, hi_end - r_hi * spread);
      const double box_hi = std::max(lo_end + r_lo * spread, hi_end + r_hi * spread);
      const double c = std::floor(centre[k] / cell);
      if (c < std::floor(box_lo / cell) || c > std::floor(box_hi / cell)) return false;
    }
    return true;
  }

  bool touches(const HeadModel& head, const Vector3d& tip, const Vector3d& axis,
               double ignore) const {
    const Vector3d a = axis.normalized();
    const double h_lo = std::max(ignore, 0.0);
    if (!(h_lo < head.height_mm)) return false;
    for (const Vector3d& centre : centres) {
      if (cell_in_box(head, centre, tip, a, h_lo) &&
          subcell_touches(head, centre, tip, a, h_lo, cell / 8.0)) {
        return true;
      }
    }
    return false;
  }
};

// The query against the plain computation over many random volumes and queries: every axis
// direction, near and exactly along ±x, ±y, ±z, in a coordinate plane (a component zero or
// within 1e-13 of it, either sign), cone and cylinder heads, ignore bands from none to beyond
// the head, tips inside and outside the printed box; volumes queried while they grow (the
// index re-laid between), and towers taller than 64 blocks (a column's bits in two words and
// more). The answer must be the same on every query; a reported point must be an occupied
// subcell's centre that the exact test accepts.
TEST(Collision, TheQueryAgreesWithThePlainComputation) {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, 1.0);
  const HeadModel small_cone = cone(9.0, 1.5, 35.0);
  const HeadModel wide_cone = cone(14.0, 2.0, 45.0);  // the reference machine's shape, smaller
  const HeadModel thin = cylinder(2.5, 10.0);
  const std::vector<Vector3d> axes_exact{Vector3d::UnitX(),  -Vector3d::UnitX(), Vector3d::UnitY(),
                                         -Vector3d::UnitY(), Vector3d::UnitZ(),  -Vector3d::UnitZ(),
                                         Vector3d(1, 1, 0),  Vector3d(0, -1, 1), Vector3d(-1, 0, 1),
                                         Vector3d(1, 1, 1)};
  int touching = 0, clear = 0;
  for (int volume_index = 0; volume_index < 8; ++volume_index) {
    const bool tower = volume_index >= 6;
    const double cell = tower ? std::array<double, 2>{0.25, 0.5}[volume_index - 6]
                              : std::array<double, 3>{0.5, 1.0, 2.0}[volume_index % 3];
    // A tilted, wavy sheet of points (a printed layer) and a scattered cloud about it; or a
    // helix up a tower 80 or 150 mm tall (80 and 75 blocks, more with the index's slack).
    std::vector<Vector3d> points;
    const Vector3d normal = Vector3d(unit(rng), unit(rng), 1.5 + unit(rng)).normalized();
    const Vector3d u = normal.unitOrthogonal(), v = normal.cross(u);
    const Vector3d offset(20.0 * unit(rng), 20.0 * unit(rng), 20.0 * unit(rng));
    if (tower) {
      const double tall = cell == 0.25 ? 80.0 : 150.0;
      for (int n = 0; n < 1200; ++n) {
        const double turn = 0.05 * n;
        points.push_back(offset + Vector3d(3.0 * std::cos(turn) + 0.3 * unit(rng),
                                           3.0 * std::sin(turn) + 0.3 * unit(rng),
                                           tall * (n / 1200.0 - 0.5)));
      }
    } else {
      for (int n = 0; n < 900; ++n) {
        const double s = 14.0 * unit(rng), t = 14.0 * unit(rng);
        points.push_back(offset + s * u + t * v + (0.6 * std::sin(s) + 0.3 * unit(rng)) * normal);
      }
      for (int n = 0; n < 300; ++n) {
        points.push_back(offset + Vector3d(12.0 * unit(rng), 12.0 * unit(rng), 12.0 * unit(rng)));
      }
    }
    // Queried twice: with the first 40 % of the points (in an order that starts in the middle,
    // so the rest grows the index both ways), and with all of them.
    std::rotate(points.begin(), points.begin() + static_cast<std::ptrdiff_t>(points.size() / 3),
                points.end());
    PrintedVolume volume(cell);
    for (const std::size_t stage_size : {points.size() * 2 / 5, points.size()}) {
      const std::vector<Vector3d> stage_points(
          points.begin(), points.begin() + static_cast<std::ptrdiff_t>(stage_size));
      for (std::size_t i = volume.size(); i < stage_size; ++i) ASSERT_TRUE(volume.add(points[i]));
      const PlainVolume plain(cell, stage_points);
      for (const HeadModel& head : {small_cone, wide_cone, thin}) {
        for (int q = 0; q < 250; ++q) {
          Vector3d axis;
          switch (q % 5) {
            case 0:  // exactly along a listed direction
              axis = axes_exact[static_cast<std::size_t>(q / 5) % axes_exact.size()];
              break;
            case 1: {  // within 1e-9..1e-3 rad of one, either side
              axis = axes_exact[static_cast<std::size_t>(q / 5) % axes_exact.size()].normalized() +
                     std::pow(10.0, -9.0 + 6.0 * fraction(rng)) *
                         Vector3d(unit(rng), unit(rng), unit(rng));
              break;
            }
            case 2:  // in a coordinate plane: one component zero, or next to it either side
              axis = Vector3d(unit(rng), unit(rng), unit(rng));
              axis[q % 3] = std::array<double, 4>{0.0, -0.0, 1e-13, -1e-13}[(q / 5) % 4];
              break;
            default:
              axis = Vector3d(unit(rng), unit(rng), unit(rng));
          }
          if (axis.norm() < 1e-6) axis = Vector3d::UnitZ();
          // Tips on the sheet (where the planner queries), in the cloud, or outside it all.
          Vector3d tip = offset + 14.0 * unit(rng) * u + 14.0 * unit(rng) * v;
          if (q % 4 == 1)
            tip = offset + Vector3d(12.0 * unit(rng), 12.0 * unit(rng), 12.0 * unit(rng));
          if (q % 4 == 2)
            tip = offset + Vector3d(40.0 * unit(rng), 40.0 * unit(rng), 40.0 * unit(rng));
          if (q % 4 == 3) tip += 1.0 * unit(rng) * normal;
          if (tower && q % 4 == 1) tip.z() = offset.z() + 75.0 * unit(rng);
          if (q % 3 == 0) {
            // A printed point near the solid's surface, at any height up the head: the
            // highest material in the head's box is then often well below its top.
            const Vector3d a = axis.normalized();
            const Vector3d across = a.unitOrthogonal();
            const double h = head.height_mm * fraction(rng);
            const double r = head_radius_at(head, h) + 0.6 * unit(rng);
            tip = stage_points[static_cast<std::size_t>(fraction(rng) * 0.999 *
                                                        stage_points.size())] -
                  h * a - r * (std::cos(3.0 * q) * across + std::sin(3.0 * q) * a.cross(across));
          }
          const double ignore = q % 7 == 0   ? 0.0
                                : q % 7 == 1 ? head.height_mm * (1.0 + fraction(rng))
                                : q % 7 == 2 ? -1.0
                                             : head.height_mm * fraction(rng) * fraction(rng);
          const bool expected = plain.touches(head, tip, axis, ignore);
          const auto found = volume.touching_point(head, tip, axis, ignore);
          ASSERT_EQ(found.has_value(), expected)
              << "volume " << volume_index << " query " << q << " axis " << axis.transpose()
              << " tip " << tip.transpose() << " ignore " << ignore;
          ASSERT_EQ(volume.head_touches(head, tip, axis, ignore), expected);
          if (!found) {
            ++clear;
            continue;
          }
          ++touching;
          // What it reports is an occupied subcell's centre that the exact test accepts.
          const auto same = [&](const Vector3d& c) { return (c - *found).norm() < 1e-9; };
          EXPECT_TRUE(std::any_of(plain.centres.begin(), plain.centres.end(), same));
          EXPECT_TRUE(PlainVolume::subcell_touches(head, *found, tip, axis.normalized(),
                                                   std::max(ignore, 0.0), cell / 8.0));
        }
      }
    }
  }
  // Both answers occur often, so the comparison means something.
  EXPECT_GT(touching, 1000);
  EXPECT_GT(clear, 1000);
  RecordProperty("touching", touching);
  RecordProperty("clear", clear);
}

// A sweep (the planner's queries, each near the last) against the plain query, query by query:
// tips walking over a printed sheet in steps of 0.05..3 mm with the axis turning a little
// each step, now and then a jump or an axis far off; points added to the volume between
// queries (its list must then be made anew), a second volume and a copy of the first queried
// by the same sweep in between. Heads of both shapes, bands from none to beyond the head.
TEST(Collision, ASweepAnswersAsTheQueryAlongAPath) {
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, 1.0);
  const HeadModel heads[] = {cone(9.0, 1.5, 35.0), cone(14.0, 2.0, 45.0), cylinder(2.5, 10.0)};
  int touching = 0, clear = 0;
  for (int run = 0; run < 6; ++run) {
    const double cell = std::array<double, 3>{0.5, 1.0, 2.0}[run % 3];
    const HeadModel& head = heads[run % 3];
    const Vector3d normal = Vector3d(unit(rng), unit(rng), 2.0 + unit(rng)).normalized();
    const Vector3d u = normal.unitOrthogonal(), v = normal.cross(u);
    const Vector3d offset(20.0 * unit(rng), 20.0 * unit(rng), 20.0 * unit(rng));
    const auto sheet = [&](double s, double t, double lift) {
      return Vector3d(offset + s * u + t * v + (0.6 * std::sin(0.4 * s) + lift) * normal);
    };
    std::vector<Vector3d> points;
    for (int layer = 0; layer < 4; ++layer) {
      for (int n = 0; n < 700; ++n) {
        points.push_back(sheet(14.0 * unit(rng), 14.0 * unit(rng), 0.4 * layer));
      }
    }
    PrintedVolume volume(cell), other(cell);
    for (std::size_t i = 0; i < points.size() / 2; ++i) ASSERT_TRUE(volume.add(points[i]));
    for (std::size_t i = points.size() / 2; i < points.size(); ++i)
      ASSERT_TRUE(other.add(points[i]));
    HeadSweep sweep{HeadSolid(head)};
    std::size_t added = points.size() / 2;
    double s = -12.0, t = -12.0;
    Vector3d axis = normal;
    for (int q = 0; q < 1500; ++q) {
      // A step along the sheet, the axis turned a little; every 97th query a jump, every 61st
      // an axis far off.
      const double step = q % 97 == 0 ? 10.0 : 0.05 + 3.0 * fraction(rng) * fraction(rng);
      const double heading = 0.3 * q;
      s = std::clamp(s + step * std::cos(heading), -14.0, 14.0);
      t = std::clamp(t + step * std::sin(heading), -14.0, 14.0);
      axis = (axis + 0.02 * Vector3d(unit(rng), unit(rng), unit(rng))).normalized();
      if ((axis - normal).norm() > 0.6) axis = normal;
      const Vector3d query_axis = q % 61 == 0 ? Vector3d(unit(rng), unit(rng), unit(rng)) : axis;
      // On the top layer mostly, under it (material above the band) now and then.
      const Vector3d tip = sheet(s, t, 0.4 * (q % 3 == 0 ? q % 4 : 4) + 0.3 * unit(rng));
      const double ignore = q % 11 == 0   ? 0.0
                            : q % 11 == 1 ? head.height_mm * 1.5
                                          : 0.2 + 1.5 * fraction(rng);
      // Now and then the volume grows: a layer's worth of the sheet at once, or a point just
      // ahead in the head's way (often in a block the volume did not have, which the sweep must
      // then see).
      if (q % 150 == 149 && added < points.size()) {
        std::vector<std::size_t> refused;
        const std::size_t more = std::min<std::size_t>(200, points.size() - added);
        volume.add(std::span<const Vector3d>(points.data() + added, more), refused);
        ASSERT_TRUE(refused.empty());
        added += more;
      } else if (q % 50 == 25) {
        ASSERT_TRUE(volume.add(tip + (2.0 + 4.0 * fraction(rng)) * axis +
                               0.5 * Vector3d(unit(rng), unit(rng), unit(rng))));
      }
      // Between the path's queries, now and then another volume, or a copy of this one.
      if (q % 40 == 20) {
        ASSERT_EQ(sweep.touches(other, tip, query_axis, ignore),
                  other.head_touches(head, tip, query_axis, ignore));
      }
      if (q % 200 == 100) {
        const PrintedVolume copy = volume;
        ASSERT_EQ(sweep.touches(copy, tip, query_axis, ignore),
                  copy.head_touches(head, tip, query_axis, ignore));
      }
      const bool expected = volume.head_touches(head, tip, query_axis, ignore);
      ASSERT_EQ(sweep.touches(volume, tip, query_axis, ignore), expected)
          << "run " << run << " query " << q << " tip " << tip.transpose() << " axis "
          << query_axis.transpose() << " ignore " << ignore;
      (expected ? touching : clear) += 1;
    }
  }
  // Both answers occur often, so the comparison means something.
  EXPECT_GT(touching, 300);
  EXPECT_GT(clear, 300);
  RecordProperty("touching", touching);
  RecordProperty("clear", clear);
}

// The box test at the edge of what it accepts: one printed point (one subcell), the tip placed
// so that the subcell's centre lies within 1e-11..1e-6 (relative) of the bound's zero, inside
// or outside, beside the nozzle and beside the upper part, for cones and a cylinder, along
// tilted axes. The query must answer as the plain computation, and by the side of the zero.
TEST(Collision, TheBoxTestDecidesAsTheBoundAtItsEdge) {
  std::mt19937_64 rng(404);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, 1.0);
  const HeadModel wide_cone = cone(30.0, 2.0, 45.0);
  int inside = 0, outside = 0, in_box = 0;
  for (const HeadModel& head : {cone(), wide_cone, cylinder()}) {
    const double slope = head.shape == HeadShape::cylinder ? 0.0 : std::tan(head.half_angle_rad);
    for (double cell : {2.0, 0.7}) {
      const double sub = cell / 8.0;
      const double across = 0.5 * std::sqrt(3.0) * sub * (1.0 + 1e-6);
      for (int q = 0; q < 400; ++q) {
        const Vector3d point(30.0 * unit(rng), 30.0 * unit(rng), 30.0 * unit(rng));
        PrintedVolume volume(cell);
        ASSERT_TRUE(volume.add(point));
        const PlainVolume plain(cell, {point});
        const Vector3d centre = plain.centres.front();
        const Vector3d axis =
            q % 4 == 0 ? Vector3d::UnitZ() : Vector3d(unit(rng), unit(rng), unit(rng));
        const Vector3d a = axis.normalized();
        const double along = 0.5 * sub * a.lpNorm<1>() * (1.0 + 1e-6);
        // Beside the nozzle (its radius decides) or beside the upper part (its cone does).
        const bool by_nozzle = q % 2 == 0;
        const double h = by_nozzle ? along + (head.nozzle_length_mm - across - along) *
                                                 (0.1 + 0.8 * fraction(rng))
                                   : head.nozzle_length_mm + across +
                                         (head.height_mm - along - head.nozzle_length_mm - across) *
                                             (0.1 + 0.8 * fraction(rng));
        const double edge = by_nozzle ? head.nozzle_radius_mm + across
                                      : head.radius_mm + (h - head.nozzle_length_mm) * slope +
                                            across * std::sqrt(1.0 + slope * slope);
        const double offset =
            (q % 3 == 0 ? -1.0 : 1.0) * std::pow(10.0, -11.0 + 5.0 * fraction(rng));
        const double r = edge * (1.0 + offset);
        const Vector3d side = a.unitOrthogonal();
        const double turn = 6.0 * fraction(rng);
        const Vector3d tip =
            centre - h * a - r * (std::cos(turn) * side + std::sin(turn) * a.cross(side));
        const bool expected = plain.touches(head, tip, axis, 0.0);
        const std::optional<Vector3d> found = volume.touching_point(head, tip, axis, 0.0);
        ASSERT_EQ(found.has_value(), expected)
            << "cell " << cell << " query " << q << " offset " << offset;
        // Where the cell is in the bounding box, the side of the zero decides.
        if (plain.cell_in_box(head, centre, tip, a, 0.0)) {
          ++in_box;
          EXPECT_EQ(expected, offset < 0.0) << "cell " << cell << " query " << q;
        }
        (expected ? inside : outside) += 1;
      }
    }
  }
  // Both sides occur often, and most cases are decided by the side of the zero.
  EXPECT_GT(inside, 600);
  EXPECT_GT(outside, 600);
  EXPECT_GT(in_box, 1800);
}

// A layer added at once (the planner's way) holds what adding its points one by one does, in
// any order: the same answers to every query, whatever the order the points came in (the bits,
// boxes and bounds do not depend on it), and the same points refused, reported in order.
TEST(Collision, AddingALayerAtOnceHoldsWhatAddingItPointByPointDoes) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> coordinate(-30.0, 30.0);
  std::uniform_real_distribution<double> component(-1.0, 1.0);
  std::uniform_int_distribution<int> cell_index(-12, 12);
  for (double cell : {2.0, 0.7}) {
    std::vector<Vector3d> points;
    for (int i = 0; i < 3000; ++i) {
      if (i % 5 == 0) {  // on cell (and block) boundaries, negative ones too
        points.emplace_back(cell * cell_index(rng), cell * cell_index(rng), cell * cell_index(rng));
      } else {
        points.emplace_back(coordinate(rng), coordinate(rng), 0.3 * coordinate(rng));
      }
    }
    std::vector<Vector3d> shuffled = points;
    std::shuffle(shuffled.begin(), shuffled.end(), rng);
    PrintedVolume one_by_one(cell), at_once(cell), shuffled_at_once(cell),
        shuffled_one_by_one(cell);
    for (const Vector3d& p : points) ASSERT_TRUE(one_by_one.add(p));
    for (const Vector3d& p : shuffled) ASSERT_TRUE(shuffled_one_by_one.add(p));
    std::vector<std::size_t> not_added;
    at_once.add(points, not_added);
    shuffled_at_once.add(shuffled, not_added);
    EXPECT_TRUE(not_added.empty());
    EXPECT_EQ(at_once.size(), points.size());
    EXPECT_EQ(shuffled_at_once.size(), points.size());
    EXPECT_EQ(at_once.held_bytes(), one_by_one.held_bytes());
    int touching = 0;
    for (int q = 0; q < 2000; ++q) {
      const HeadModel head = q % 2 == 0 ? cone() : cylinder();
      const Vector3d tip(coordinate(rng), coordinate(rng), coordinate(rng));
      const Vector3d axis(component(rng), component(rng), component(rng));
      const double ignore = 4.0 * (component(rng) + 1.0);
      const std::optional<Vector3d> expected = one_by_one.touching_point(head, tip, axis, ignore);
      touching += expected.has_value();
      for (const PrintedVolume* volume : {&at_once, &shuffled_at_once, &shuffled_one_by_one}) {
        const std::optional<Vector3d> found = volume->touching_point(head, tip, axis, ignore);
        ASSERT_EQ(found.has_value(), expected.has_value()) << "cell " << cell << " query " << q;
        if (found) {
          EXPECT_EQ(*found, *expected) << "cell " << cell << " query " << q;
        }
      }
    }
    // Both answers occur, so the comparison means something.
    EXPECT_GT(touching, 200) << "cell " << cell;
    EXPECT_LT(touching, 1800) << "cell " << cell;
  }

  // Points add() refuses (not finite, or too far from the rest to index) among ones it takes.
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<Vector3d> mixed{{1.0, 2.0, 3.0},          {inf, 0.0, 0.0}, {-5.0, 4.0, 0.5},
                                    {0.0, std::nan(""), 0.0}, {1e7, 0.0, 0.0}, {6.0, -7.0, 1.0},
                                    {0.0, 0.0, -1e7},         {2.0, 2.0, 2.0}};
  PrintedVolume one_by_one, at_once;
  std::vector<std::size_t> refused;
  for (std::size_t i = 0; i < mixed.size(); ++i) {
    if (!one_by_one.add(mixed[i])) refused.push_back(i);
  }
  std::vector<std::size_t> not_added{99};  // appended to, not replaced
  at_once.add(mixed, not_added);
  refused.insert(refused.begin(), 99);
  EXPECT_EQ(not_added, refused);
  EXPECT_EQ(refused.size(), 5u);
  EXPECT_EQ(at_once.size(), one_by_one.size());
  EXPECT_EQ(at_once.size(), 4u);
}

// model_1 (the reference machine's job): layers 1..16 printed, then layer 17's waypoints with
// their own normals and the reference machine's head (a 45° cone from 2 mm at 2 mm above the
// tip, 30 mm high). The part is a low dome (about 48 mm across, 11 mm high, normals within
// 26.7° of vertical), so its surface never rises steeper than the cone: no waypoint touches.
// A 20 mm cylinder head (the mesh's top part taken all the way down to the nozzle) touches at
// about half of them, which shows the query sees the part at all.
TEST(Collision, Model1Layer17ClearsTheReferenceHead) {
  const profile::LoadResult loaded =
      profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  const profile::MachineProfile& machine = *loaded.profile;
  std::vector<Diagnostic> errors;
  auto job = WaypointJob::open(kSource + "/examples/model_1/waypoint", {}, errors);
  ASSERT_TRUE(job) << format_diagnostics(errors);
  ASSERT_EQ(job->layer_count(), 17u);

  PrintedVolume volume;
  Layer layer, previous;
  for (int k = 0; k < 16; ++k) {
    ASSERT_TRUE(job->next(layer, errors)) << format_diagnostics(errors);
    for (const Waypoint& w : layer.waypoints) volume.add(w.position_mm);
    previous = layer;
  }
  EXPECT_EQ(volume.size(), 31704u);
  ASSERT_TRUE(job->next(layer, errors));
  ASSERT_EQ(layer.name, "17");

  HeadModel wide;
  wide.shape = HeadShape::cylinder;
  wide.radius_mm = 20.0;
  wide.half_angle_rad = 0.0;
  wide.height_mm = 30.0;
  int touching = 0, touching_wide = 0;
  for (const Waypoint& w : layer.waypoints) {
    // The bead height as the planner takes it: the distance to the previous layer, clamped.
    double nearest = machine.layers.max_mm;
    for (const Waypoint& below : previous.waypoints)
      nearest = std::min(nearest, (below.position_mm - w.position_mm).norm());
    const double band = 1.5 * std::clamp(nearest, machine.layers.min_mm, machine.layers.max_mm);
    touching += volume.head_touches(machine.head, w.position_mm, w.normal, band) ? 1 : 0;
    touching_wide += volume.head_touches(wide, w.position_mm, w.normal, band) ? 1 : 0;
  }
  EXPECT_EQ(touching, 0);
  // A brute-force Python count over the same points found 1,221; the grid, conservative to
  // 0.43 mm, finds those and 56 more where the cylinder passes within that of a point.
  EXPECT_GE(touching_wide, 1221);
  EXPECT_EQ(touching_wide, 1277);
  RecordProperty("layer17_waypoints", static_cast<int>(layer.waypoints.size()));
  RecordProperty("layer17_touching_wide_cylinder", touching_wide);
  std::printf("model_1 layer 17: %zu waypoints, %d touch the reference head, %d a 20 mm cylinder\n",
              layer.waypoints.size(), touching, touching_wide);
}

class NullSink final : public MoveSink {
 public:
  void layer_started(const Layer&) override {}
  void move(const Move&) override {}
};

PlanStatistics plan_model_1(const profile::MachineProfile& machine) {
  std::vector<Diagnostic> errors;
  auto job = WaypointJob::open(kSource + "/examples/model_1/waypoint", {}, errors);
  EXPECT_TRUE(job) << format_diagnostics(errors);
  NullSink sink;
  Planner planner(machine, sink);
  Layer layer;
  while (job && job->next(layer, errors)) EXPECT_TRUE(planner.plan_layer(layer, errors));
  EXPECT_TRUE(errors.empty()) << format_diagnostics(errors);
  planner.finish();
  return planner.statistics();
}

// The planner's hooks: every printed waypoint is checked about its realised axis against the
// layers before it, and the first 20 are kept.
TEST(Collision, PlannerCountsHeadCollisionsOnModel1) {
  const profile::LoadResult loaded =
      profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  ASSERT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  profile::MachineProfile machine = *loaded.profile;
  const PlanStatistics clear = plan_model_1(machine);
  EXPECT_EQ(clear.waypoints, 34114u);
  EXPECT_EQ(clear.head_collisions, 0u);
  EXPECT_TRUE(clear.first_head_collisions.empty());

  machine.head.shape = HeadShape::cylinder;
  machine.head.radius_mm = 20.0;
  machine.head.half_angle_rad = 0.0;
  const PlanStatistics wide = plan_model_1(machine);
  EXPECT_GT(wide.head_collisions, 1000u);
  ASSERT_EQ(wide.first_head_collisions.size(), kReportedHeadCollisions);
  EXPECT_GE(wide.first_head_collisions.front().layer_index, 1u);  // nothing under layer 0
  EXPECT_GT(wide.first_head_collisions.front().source_line, 0);
  std::printf("model_1 planned: %llu waypoints touch a 20 mm cylinder head\n",
              static_cast<unsigned long long>(wide.head_collisions));
}

}  // namespace
}  // namespace trunnion::planner

namespace trunnion::planner {
namespace {

// Rings of 120 waypoints filling the same 20 mm tall tube, in `layers` layers: more layers,
// finer pitch, the same space printed.
class Tube final : public JobSource {
 public:
  explicit Tube(std::size_t layers) : layers_(layers) {}
  std::size_t layer_count() const override { return layers_; }
  bool next(Layer& layer, std::vector<Diagnostic>&) override {
    if (index_ == layers_) return false;
    layer.index = index_;
    layer.name = std::to_string(index_);
    layer.file = "tube";
    layer.tool = Tool::model;
    layer.waypoints.resize(120);
    const double z = 20.0 * static_cast<double>(index_ + 1) / static_cast<double>(layers_);
    for (std::size_t i = 0; i < 120; ++i) {
      const double a = 2.0 * std::numbers::pi * static_cast<double>(i) / 119.0;
      Waypoint& w = layer.waypoints[i];
      w.position_mm = {12.0 * std::cos(a), 12.0 * std::sin(a), z};
      w.normal = {0.1 * std::cos(a), 0.1 * std::sin(a), 1.0};
      w.normal.normalize();
      w.travel_before = i == 0;
      w.source_line = static_cast<int>(i) + 1;
    }
    ++index_;
    return true;
  }

 private:
  std::size_t layers_;
  std::size_t index_ = 0;
};

struct Streamed {
  std::size_t held_bytes = 0;
  std::size_t points = 0;
  std::size_t max_held_moves = 0;
  std::size_t bound = 0;
};

Streamed stream_tube(std::size_t layers) {
  const profile::LoadResult loaded =
      profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  EXPECT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  Streamed s;
  if (!loaded.profile) return s;
  NullSink sink;
  TrajectoryTiming timing(*loaded.profile, sink);
  Planner planner(*loaded.profile, timing);
  Tube job(layers);
  Layer layer;
  std::vector<Diagnostic> errors;
  while (job.next(layer, errors)) {
    EXPECT_TRUE(planner.plan_layer(layer, errors)) << format_diagnostics(errors);
    s.max_held_moves = std::max(s.max_held_moves, timing.held());
  }
  planner.finish();
  timing.finish();
  s.held_bytes = planner.held_bytes();
  s.points = planner.printed().size();
  // The most the volume may hold for anything within the tube's box, however many points.
  // and the previous layer's 120 points (twice, for the vectors' growth): in path order and by
  // column, each with its index and its column's key.
  s.bound = planner.printed().max_held_bytes(Vector3d(26.0, 26.0, 22.0)) +
            120 * (2 * sizeof(Vector3d) + sizeof(std::uint32_t) + sizeof(std::uint64_t)) * 2;
  return s;
}

// The "peak memory that does not grow with the number of layers": the same space
// printed in 4 times the layers holds 4 times the points but not one byte more, both stay
// under the bound the tube's size sets, and the lookahead holds no more than its window.
TEST(Collision, ALongJobStreamsWithBoundedMemory) {
  const Streamed short_job = stream_tube(60);
  const Streamed long_job = stream_tube(240);
  EXPECT_EQ(short_job.points, 60u * 120u);
  EXPECT_EQ(long_job.points, 240u * 120u);
  EXPECT_GT(short_job.held_bytes, 0u);
  EXPECT_LE(long_job.held_bytes, short_job.held_bytes);
  EXPECT_LE(long_job.held_bytes, long_job.bound);
  EXPECT_LE(long_job.max_held_moves, 256u + 8u);
  RecordProperty("held_bytes_60_layers", std::to_string(short_job.held_bytes));
  RecordProperty("held_bytes_240_layers", std::to_string(long_job.held_bytes));
  RecordProperty("bound_bytes", std::to_string(long_job.bound));
  std::printf("tube: 60 layers hold %zu bytes, 240 layers %zu, bound %zu\n", short_job.held_bytes,
              long_job.held_bytes, long_job.bound);
}

}  // namespace
}  // namespace trunnion::planner
