// The planner on synthetic layers whose right answer is known: C held in the singular cone,
// breaks where a bounded C must unwind, soft limits, tool changes, extrusion per mm.
#include "planner/plan.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "motion/units.hpp"
#include "planner/decimal_digits.hpp"
#include "planner/gcode_writer.hpp"
#include "shipped_profile.hpp"

namespace trunnion::planner {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

profile::MachineProfile reference_profile() {
  return testing::shipped_profile("bc-table-reference");
}

struct Recorder final : MoveSink {
  std::vector<Move> moves;
  std::size_t layers = 0;
  void layer_started(const Layer&) override { ++layers; }
  void move(const Move& m) override { moves.push_back(m); }
};

// The i-th waypoint of a section: at p, a vertical nozzle, a 0.5 mm bead, the first after a
// travel.
Waypoint upright_waypoint(const Eigen::Vector3d& p, int i) {
  Waypoint w;
  w.position_mm = p;
  w.normal = Eigen::Vector3d::UnitZ();
  w.width_mm = 0.5;
  w.travel_before = i == 0;
  w.source_line = i + 1;
  return w;
}

// The bead height the planner should find at `at`: the distance to the nearest waypoint of
// the layer below, clamped to [lo, hi], by brute force.
double plain_bead_height(const Layer& below, const Eigen::Vector3d& at, double lo, double hi) {
  double nearest2 = std::numeric_limits<double>::infinity();
  for (const Waypoint& q : below.waypoints) {
    nearest2 = std::min(nearest2, (q.position_mm - at).squaredNorm());
  }
  return std::clamp(std::sqrt(nearest2), lo, hi);
}

// Plans `below` then `layer` (0.5 mm wide beads of 1.75 mm filament): the bead height each of
// `layer`'s print moves extrudes for must be plain_bead_height's. Those heights, in order.
void expect_plain_bead_heights(const profile::MachineProfile& profile, const Layer& below,
                               const Layer& layer, int trial, std::vector<double>& heights) {
  const double lo = profile.layers.min_mm, hi = profile.layers.max_mm;
  const double area = std::numbers::pi * 0.25 * 1.75 * 1.75;
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(below, errors));
  sink.moves.clear();
  ASSERT_TRUE(planner.plan_layer(layer, errors));
  for (const Move& m : sink.moves) {
    if (m.kind != MoveKind::print || m.tip_length_mm < 1e-6) continue;
    const Eigen::Vector3d& at =
        layer.waypoints[static_cast<std::size_t>(m.source_line - 1)].position_mm;
    const double expected = plain_bead_height(below, at, lo, hi);
    ASSERT_NEAR(m.extrusion_mm / m.tip_length_mm * area / 0.5, expected, 1e-9)
        << "trial " << trial << ", waypoint " << m.source_line;
    heights.push_back(expected);
  }
}

// `loops` turns around a circle of radius 20 mm at height z, the nozzle tilted `tilt`
// outwards, one section (no travel inside).
Layer ring(double z, double tilt, int loops, std::size_t index = 0, Tool tool = Tool::model) {
  Layer layer;
  layer.name = "ring";
  layer.file = "ring.txt";
  layer.index = index;
  layer.tool = tool;
  const int per_loop = 120;
  for (int i = 0; i <= loops * per_loop; ++i) {
    const double a = 2.0 * std::numbers::pi * i / per_loop;
    Waypoint w;
    w.position_mm = {20.0 * std::cos(a), 20.0 * std::sin(a), z};
    w.normal = {std::sin(tilt) * std::cos(a), std::sin(tilt) * std::sin(a), std::cos(tilt)};
    w.travel_before = i == 0;
    w.source_line = i + 1;
    layer.waypoints.push_back(w);
  }
  return layer;
}

TEST(Planner, HoldsCInsideTheSingularCone) {
  const auto profile = reference_profile();
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.4, 3.0 * kDeg, 1), errors)) << format_diagnostics(errors);
  // Every print move: C never moves, the deviation stays within the bound.
  for (const Move& m : sink.moves) {
    if (m.kind == MoveKind::print) {
      EXPECT_EQ(m.end.c_rad, sink.moves[1].end.c_rad);
    }
  }
  EXPECT_EQ(planner.statistics().singular_waypoints, 121u);
  EXPECT_LE(planner.statistics().deviation.max(), profile.planning.max_normal_deviation_rad + 1e-9);
}

TEST(Planner, FollowsTheAzimuthOutsideTheConeWithinTheBound) {
  const auto profile = reference_profile();
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.4, 20.0 * kDeg, 2), errors)) << format_diagnostics(errors);
  double c_min = 1e9, c_max = -1e9;
  for (const Move& m : sink.moves) {
    if (m.kind != MoveKind::print) continue;
    c_min = std::min(c_min, m.end.c_rad);
    c_max = std::max(c_max, m.end.c_rad);
  }
  // Two loops: C turns two full turns less what the deviation bound lets it skip.
  EXPECT_GT(c_max - c_min, 2.0 * (360.0 - 2.0 * 18.0) * kDeg);
  EXPECT_EQ(planner.statistics().breaks, 0u);
  EXPECT_LE(planner.statistics().deviation.max(), profile.planning.max_normal_deviation_rad + 1e-9);
}

TEST(Planner, ABoundedCBreaksAndUnwindsDuringTravelNeverWhileExtruding) {
  auto profile = reference_profile();
  profile.limits[motion::Joint::c] =
      motion::JointLimits{-200.0 * kDeg, 200.0 * kDeg, false, 90.0 * kDeg, 900.0 * kDeg};
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.4, 20.0 * kDeg, 3), errors)) << format_diagnostics(errors);
  EXPECT_GE(planner.statistics().breaks, 2u);
  const Move* previous = nullptr;
  for (const Move& m : sink.moves) {
    EXPECT_TRUE(profile.limits[motion::Joint::c].contains(m.end.c_rad));
    if (previous && m.kind == MoveKind::print) {
      EXPECT_LT(std::abs(m.end.c_rad - previous->end.c_rad), 20.0 * kDeg)
          << "C swings while extruding";
    }
    previous = &m;
  }
  EXPECT_EQ(planner.statistics().limit_violations, 0u);
}

TEST(Planner, AnAxisBeyondTheTiltLimitIsAnErrorWithItsLine) {
  auto profile = reference_profile();
  profile.limits[motion::Joint::tilt] =
      motion::JointLimits{-30.0 * kDeg, 30.0 * kDeg, false, 90.0 * kDeg, 900.0 * kDeg};
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  EXPECT_FALSE(planner.plan_layer(ring(0.4, 50.0 * kDeg, 1), errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(format_diagnostic(errors[0]).rfind("ring.txt:1: no tilt within the joint limits", 0),
            0u)
      << format_diagnostic(errors[0]);
}

TEST(Planner, SoftLimitsAreCheckedOnEveryMove) {
  Recorder sink;
  const auto profile = reference_profile();
  Planner planner(profile, sink);
  Layer layer = ring(0.4, 0.0, 1);
  layer.waypoints[60].position_mm.x() = 260.0;  // X limit is 200 mm
  std::vector<Diagnostic> errors;
  EXPECT_FALSE(planner.plan_layer(layer, errors));
  ASSERT_FALSE(errors.empty());
  EXPECT_EQ(
      format_diagnostic(errors[0]).rfind("ring.txt:61: the move to this waypoint takes X to "
                                         "260.000 mm, outside its soft limits [-200.000, 200.000]",
                                         0),
      0u)
      << format_diagnostic(errors[0]);
}

// A waypoint a job puts far outside the machine (5e8 mm, over a printed layer so the bead
// height and the head check meet it first): clear soft-limit errors with its line, each joint
// once a waypoint although the moves to it and on from it are subdivided into many steps.
// Beyond 1e9 mm (or not finite) it is an error of its own before any arithmetic on it.
TEST(Planner, AWaypointFarOutsideGivesEachJointsErrorOnceAWaypoint) {
  const auto profile = reference_profile();
  // Tilted, so that the rotaries turn along the ring and its moves are subdivided.
  const auto plan_with = [&](double x, std::vector<std::string>& messages) {
    Recorder sink;
    Planner planner(profile, sink);
    std::vector<Diagnostic> errors;
    EXPECT_TRUE(planner.plan_layer(ring(0.4, 20.0 * kDeg, 1), errors))
        << format_diagnostics(errors);
    Layer layer = ring(0.8, 20.0 * kDeg, 1);
    layer.waypoints[60].position_mm.x() = x;
    EXPECT_FALSE(planner.plan_layer(layer, errors));
    for (const Diagnostic& e : errors) messages.push_back(format_diagnostic(e));
    return planner.statistics().limit_violations;
  };
  std::vector<std::string> messages;
  const std::uint64_t violations = plan_with(5e8, messages);
  ASSERT_FALSE(messages.empty());
  EXPECT_EQ(messages[0].rfind("ring.txt:61: the move to this waypoint takes X to ", 0), 0u)
      << messages[0];
  // Each message's waypoint and joint ("ring.txt:61: ... takes X"), once each.
  std::vector<std::string> keys;
  for (const std::string& m : messages)
    keys.push_back(m.substr(0, m.find(" to ", m.find(" takes "))));
  std::sort(keys.begin(), keys.end());
  EXPECT_EQ(std::adjacent_find(keys.begin(), keys.end()), keys.end())
      << "a joint reported twice for one waypoint:\n"
      << ::testing::PrintToString(messages);
  // More violations than messages: the steps of each move were all checked.
  EXPECT_GT(violations, messages.size());
  for (const double x :
       {1e30, std::numeric_limits<double>::infinity(), std::numeric_limits<double>::quiet_NaN()}) {
    std::vector<std::string> far;
    EXPECT_EQ(plan_with(x, far), 0u);
    ASSERT_EQ(far.size(), 1u) << ::testing::PrintToString(far);
    EXPECT_EQ(far[0].rfind("ring.txt:61: waypoint at (", 0), 0u) << far[0];
    EXPECT_NE(far[0].find("lies beyond 1e9 mm"), std::string::npos) << far[0];
  }
}

TEST(Planner, ToolChangeRetractsLiftsSwitchesThenTravelsAndPrimes) {
  const auto profile = reference_profile();
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.4, 0.0, 1, 0, Tool::model), errors));
  const std::size_t first = sink.moves.size();
  ASSERT_TRUE(planner.plan_layer(ring(0.8, 0.0, 1, 1, Tool::support), errors));
  std::vector<MoveKind> kinds;
  for (std::size_t i = first; i < first + 6; ++i) kinds.push_back(sink.moves[i].kind);
  EXPECT_EQ(kinds,
            (std::vector<MoveKind>{MoveKind::retract, MoveKind::travel, MoveKind::tool_change,
                                   MoveKind::travel, MoveKind::travel, MoveKind::prime}));
  EXPECT_EQ(sink.moves[first].tool, Tool::model);
  EXPECT_EQ(sink.moves[first + 5].tool, Tool::support);
  EXPECT_GT(sink.moves[first + 1].end.linear_mm.z(), sink.moves[first].end.linear_mm.z());
  EXPECT_EQ(planner.statistics().tool_changes, 1u);
}

TEST(Planner, ExtrusionIsVolumetricAlongThePartFramePath) {
  const auto profile = reference_profile();
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  Layer layer = ring(0.5, 20.0 * kDeg, 1);
  for (Waypoint& w : layer.waypoints) {
    w.width_mm = 0.5;
    w.height_mm = 0.3;
  }
  ASSERT_TRUE(planner.plan_layer(layer, errors));
  const double area = std::numbers::pi * 0.25 * 1.75 * 1.75;
  double length = 0.0, filament = 0.0;
  for (const Move& m : sink.moves) {
    if (m.kind != MoveKind::print) continue;
    EXPECT_NEAR(m.extrusion_mm, 0.5 * 0.3 * m.tip_length_mm / area, 1e-12);
    length += m.tip_length_mm;
    filament += m.extrusion_mm;
  }
  // The polygon's length, whatever the subdivision and however far the rotaries turned.
  EXPECT_NEAR(length, 120 * 2.0 * 20.0 * std::sin(std::numbers::pi / 120), 1e-9);
  EXPECT_NEAR(filament, 0.5 * 0.3 * length / area, 1e-9);
}

// The bead under a waypoint is its distance to the nearest point of the previous layer,
// clamped to the profile's layer thicknesses: the planner's grid search (and its reuse of the
// last waypoint's columns) against the plain minimum over every point, on random layers whose
// steps are shorter and longer than a grid cell, with jumps, repeats and thicknesses past
// either clamp; compact layers (the columns laid out over their box) and sparse ones (hashed).
TEST(Planner, BeadHeightIsTheNearestPointOfThePreviousLayer) {
  const auto profile = reference_profile();
  const double lo = profile.layers.min_mm, hi = profile.layers.max_mm;
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> step(0.0, 3.0);
  for (int trial = 0; trial < 6; ++trial) {
    const double jump = trial % 2 == 0 ? 15.0 : 110.0;  // compact, or sparse over the table
    Layer below;
    below.name = below.file = "below.txt";
    below.index = 0;
    Eigen::Vector3d p(10.0 * unit(rng), 10.0 * unit(rng), 5.0);
    for (int i = 0; i < 1500; ++i) {
      if (i % 97 == 0) {
        p.head<2>() = Eigen::Vector2d(jump * unit(rng), jump * unit(rng));
      } else if (i % 31 != 0) {  // else a repeat
        const double a = std::numbers::pi * unit(rng);
        const double d = step(rng);
        p.x() = std::clamp(p.x() + d * std::cos(a), -120.0, 120.0);
        p.y() = std::clamp(p.y() + d * std::sin(a), -120.0, 120.0);
      }
      p.z() = 5.0 + 0.2 * unit(rng) + 0.01 * p.x();
      below.waypoints.push_back(upright_waypoint(p, i));
    }
    // The layer above follows the one below, a random distance over and up.
    Layer layer;
    layer.name = layer.file = "above.txt";
    layer.index = 1;
    const double rise = std::array{0.3, 0.7, 1.0}[static_cast<std::size_t>(trial / 2)];
    for (std::size_t i = 0; i < below.waypoints.size(); ++i) {
      const Eigen::Vector3d q = below.waypoints[i].position_mm +
                                Eigen::Vector3d(unit(rng), unit(rng), rise + 0.5 * unit(rng));
      layer.waypoints.push_back(upright_waypoint(q, static_cast<int>(i)));
    }
    std::vector<double> heights;
    expect_plain_bead_heights(profile, below, layer, trial, heights);
    if (HasFatalFailure()) return;
    const std::size_t checked = heights.size();
    const auto clamped_lo =
        static_cast<std::size_t>(std::count(heights.begin(), heights.end(), lo));
    const auto clamped_hi =
        static_cast<std::size_t>(std::count(heights.begin(), heights.end(), hi));
    EXPECT_GT(checked, 1000u);
    EXPECT_GT(checked - clamped_lo - clamped_hi, 300u) << "trial " << trial;  // not only clamps
  }
}

// The same against the plain minimum, layer after layer, for the search's edge cases: the
// search starts from the last waypoint's nearest point and walks the layer's path, so query
// sequences that walk beside the layer below, run against it, jump about (where the start is
// useless) or sit on cell boundaries; layers below on cell boundaries (negative coordinates
// included), of one point, empty (the height above the table, clamped, as for a first layer)
// and spread over the table (hashed columns).
TEST(Planner, BeadHeightSearchMatchesThePlainMinimumOnEdgeCases) {
  const auto profile = reference_profile();
  const double lo = profile.layers.min_mm, hi = profile.layers.max_mm;
  const double cell = std::max(hi, 0.1);  // the planner's grid
  const auto& g = profile.geometry;
  const double area = std::numbers::pi * 0.25 * 1.75 * 1.75;
  std::mt19937_64 rng(47);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_int_distribution<int> cells(-25, 25);
  const auto waypoint = [](const Eigen::Vector3d& p, int i, bool travel) {
    Waypoint w;
    w.position_mm = p;
    w.normal = Eigen::Vector3d::UnitZ();
    w.width_mm = 0.5;
    w.travel_before = travel;
    w.source_line = i + 1;
    return w;
  };
  const auto on_boundary = [&] { return cell * cells(rng); };
  // A layer's points: a walk of `count` steps of up to `step` mm, jumping every `jump_every`
  // to anywhere within `spread` mm, every fourth point on cell boundaries when `boundaries`.
  const auto layer_of = [&](int count, double step, int jump_every, double spread, double z,
                            bool boundaries) {
    Layer layer;
    layer.name = layer.file = "layer.txt";
    Eigen::Vector3d p(spread * unit(rng), spread * unit(rng), z);
    for (int i = 0; i < count; ++i) {
      if (i > 0 && i % jump_every == 0) {
        p.head<2>() = Eigen::Vector2d(spread * unit(rng), spread * unit(rng));
      } else {
        p.x() = std::clamp(p.x() + step * unit(rng), -spread, spread);
        p.y() = std::clamp(p.y() + step * unit(rng), -spread, spread);
      }
      Eigen::Vector3d q = p;
      q.z() = z + 0.3 * unit(rng);
      if (boundaries && i % 4 == 0) q = {on_boundary(), on_boundary(), z + cell * (i % 3)};
      layer.waypoints.push_back(waypoint(q, i, i == 0 || i % 50 == 0));
    }
    return layer;
  };
  std::size_t checked = 0, inside = 0, table = 0;
  for (int trial = 0; trial < 8; ++trial) {
    Recorder sink;
    Planner planner(profile, sink);
    std::vector<Diagnostic> errors;
    std::vector<Layer> layers;
    const double spread = trial % 4 == 3 ? 110.0 : 20.0;
    const bool boundaries = trial % 2 == 0;
    layers.push_back(layer_of(800, 1.5, 200, spread, 5.0, boundaries));  // walks
    layers.push_back(layer_of(800, 1.0, 5, spread, 5.8, boundaries));    // jumps about
    layers.push_back(layer_of(1, 0.0, 1, spread, 6.4, false));           // one point
    layers.push_back(layer_of(300, 2.0, 1000, 3.0, 7.0, boundaries));    // close to that point
    layers.push_back(Layer{});                                           // empty
    layers.back().name = layers.back().file = "empty.txt";
    layers.push_back(layer_of(300, 1.0, 40, spread, 7.5, boundaries));  // after the empty one
    // The same path as the layer below, raised, run forwards or backwards: the walk's case.
    Layer along = layers.front();
    if (trial % 2 == 1) std::reverse(along.waypoints.begin(), along.waypoints.end());
    for (std::size_t i = 0; i < along.waypoints.size(); ++i) {
      along.waypoints[i].position_mm += Eigen::Vector3d(0.4 * unit(rng), 0.4 * unit(rng), 4.0);
      along.waypoints[i].travel_before = i == 0;
      along.waypoints[i].source_line = static_cast<int>(i) + 1;
    }
    layers.push_back(layers.front());
    for (Waypoint& w : layers.back().waypoints) w.position_mm.z() += 3.5;
    layers.push_back(along);
    for (std::size_t k = 0; k < layers.size(); ++k) {
      layers[k].index = k;
      sink.moves.clear();
      ASSERT_TRUE(planner.plan_layer(layers[k], errors)) << format_diagnostics(errors);
      if (k == 0) continue;
      const Layer& below = layers[k - 1];
      for (const Move& m : sink.moves) {
        if (m.kind != MoveKind::print || m.tip_length_mm < 1e-6) continue;
        const Eigen::Vector3d& at =
            layers[k].waypoints[static_cast<std::size_t>(m.source_line - 1)].position_mm;
        double expected = 0.0;
        if (below.waypoints.empty()) {
          expected = std::clamp(at.z() + g.part_origin_mm.z() - g.c_axis_point_mm.z(), lo, hi);
          ++table;
        } else {
          expected = plain_bead_height(below, at, lo, hi);
          inside += expected > lo && expected < hi;
        }
        ASSERT_NEAR(m.extrusion_mm / m.tip_length_mm * area / 0.5, expected, 1e-9)
            << "trial " << trial << ", layer " << k << ", waypoint " << m.source_line;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 20000u);
  EXPECT_GT(inside, 3000u);  // not only clamps
  EXPECT_GT(table, 1000u);
}

// bead_height's short cuts at the previous layer's edges: a waypoint hi or more beyond the
// layer's extent takes hi without a search, and one next to it searches the box's empty border
// cells. Waypoints at hi and a hair either side of it beyond each side, beside the corners, and
// inside, against the plain minimum.
TEST(Planner, BeadHeightNearTheLayersEdgeIsThePlainMinimum) {
  const auto profile = reference_profile();
  const double hi = profile.layers.max_mm;
  std::mt19937_64 rng(53);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 4; ++trial) {
    Layer below;
    below.name = below.file = "below.txt";
    below.index = 0;
    const Eigen::Vector3d centre(30.0 * unit(rng), 30.0 * unit(rng), 5.0);
    const double half = trial % 2 == 0 ? 0.2 : 4.0;  // within a cell, or over many
    for (int i = 0; i < 400; ++i) {
      below.waypoints.push_back(
          upright_waypoint(centre + Eigen::Vector3d(half * unit(rng), half * unit(rng), 0.0), i));
    }
    double x_least = 1e9, x_most = -1e9, y_least = 1e9, y_most = -1e9;
    for (const Waypoint& w : below.waypoints) {
      x_least = std::min(x_least, w.position_mm.x());
      x_most = std::max(x_most, w.position_mm.x());
      y_least = std::min(y_least, w.position_mm.y());
      y_most = std::max(y_most, w.position_mm.y());
    }
    Layer layer;
    layer.name = layer.file = "above.txt";
    layer.index = 1;
    const auto add = [&](double x, double y) {
      layer.waypoints.push_back(upright_waypoint({x, y, centre.z() + 0.5 * hi * unit(rng)},
                                                 static_cast<int>(layer.waypoints.size())));
    };
    add(centre.x(), centre.y());
    // In line with the extreme points, at their height: nearer than hi up to hi beyond.
    const auto extreme = [&](int axis, bool most) {
      return std::max_element(below.waypoints.begin(), below.waypoints.end(),
                              [&](const Waypoint& a, const Waypoint& b) {
                                return most ? a.position_mm[axis] < b.position_mm[axis]
                                            : a.position_mm[axis] > b.position_mm[axis];
                              })
          ->position_mm;
    };
    for (const double beyond : {0.3 * hi, 0.9 * hi, 0.99 * hi, hi * (1.0 - 1e-12)}) {
      for (int axis = 0; axis < 2; ++axis) {
        for (const bool most : {false, true}) {
          Eigen::Vector3d p = extreme(axis, most);
          p[axis] += most ? beyond : -beyond;
          layer.waypoints.push_back(upright_waypoint(p, static_cast<int>(layer.waypoints.size())));
        }
      }
    }
    for (const double beyond :
         {0.0, 0.5 * hi, hi * (1.0 - 1e-15), hi, hi * (1.0 + 1e-15), 1.5 * hi, 2.5 * hi}) {
      for (int k = 0; k < 12; ++k) {
        const double along = unit(rng);
        const double x = centre.x() + along * (half + hi), y = centre.y() + along * (half + hi);
        add(x_most + beyond, y);
        add(x_least - beyond, y);
        add(x, y_most + beyond);
        add(x, y_least - beyond);
        add(x_most + beyond * along, y_most + beyond);  // beside the corners
        add(x_least - beyond, y_least - beyond * along);
      }
    }
    std::vector<double> heights;
    expect_plain_bead_heights(profile, below, layer, trial, heights);
    if (HasFatalFailure()) return;
    const std::size_t checked = heights.size();
    const auto inside = static_cast<std::size_t>(
        std::count_if(heights.begin(), heights.end(), [hi](double h) { return h < hi; }));
    EXPECT_GT(checked, 400u);
    EXPECT_GT(inside, 50u) << "trial " << trial;  // not only the far ones
  }
}

// The support nozzle sits at an offset: the subdivision must check its tip, not the model
// nozzle's, or every support move would look 18 mm off and split without end.
TEST(Planner, SupportMovesAreCheckedAtTheSupportNozzle) {
  const profile::MachineProfile trunnion_table = testing::shipped_profile("ac-table-trt");
  Recorder sink;
  Planner planner(trunnion_table, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.4, 20.0 * kDeg, 1, 0, Tool::support), errors))
      << format_diagnostics(errors);
  EXPECT_LE(planner.statistics().max_tip_error_mm, trunnion_table.planning.tip_tolerance_mm);
  EXPECT_LT(planner.statistics().print_moves, 2000u);
  // The support tip lands on the waypoints.
  for (const Move& m : sink.moves) {
    if (m.kind != MoveKind::print) continue;
    motion::JointPosition nozzle = m.end;
    nozzle.linear_mm += trunnion_table.support_extruder->offset_mm;
    const Eigen::Vector3d tip = motion::forward(trunnion_table.geometry, nozzle).tip_mm;
    EXPECT_NEAR(std::hypot(tip.x(), tip.y()), 20.0, 0.011);
  }
}

// Bit for bit, NaN and the sign of zero included.
bool same(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

// Two moves that make the same G-code and timing: kind, end joints, extrusion and duration,
// bit for bit.
::testing::AssertionResult same_motion(const Move& a, const Move& b) {
  bool joints = same(a.end.tilt_rad, b.end.tilt_rad) && same(a.end.c_rad, b.end.c_rad);
  for (int k = 0; k < 3; ++k) joints = joints && same(a.end.linear_mm[k], b.end.linear_mm[k]);
  if (a.kind != b.kind || !joints || !same(a.extrusion_mm, b.extrusion_mm) ||
      !same(a.duration_s, b.duration_s)) {
    return ::testing::AssertionFailure() << "moves differ in kind, joints, extrusion or duration";
  }
  return ::testing::AssertionSuccess();
}

// Without per-move tip errors the planner skips the samples of moves a bound proves within
// the tolerance and under the job's worst so far: the same moves, bit for bit, and the same
// statistics, on rings that subdivide (tilted far, both tools) and rings that do not.
TEST(Planner, SkippingProvenSamplesChangesNoMoveNorStatistic) {
  for (const char* name : {"bc-table-reference", "ac-table-trt"}) {
    const profile::MachineProfile profile = testing::shipped_profile(name);
    Recorder with, without;
    Planner full(profile, with), skipping(profile, without);
    skipping.set_move_tip_errors(false);
    std::vector<Diagnostic> errors;
    // A coarse ring first (every tenth waypoint: 30° of C a move), which subdivides, so the
    // job's worst is well above the fine rings' errors.
    Layer coarse = ring(0.4, 60.0 * kDeg, 1);
    std::vector<Waypoint> every_tenth;
    for (std::size_t i = 0; i < coarse.waypoints.size(); i += 10) {
      every_tenth.push_back(coarse.waypoints[i]);
    }
    coarse.waypoints = every_tenth;
    ASSERT_TRUE(full.plan_layer(coarse, errors)) << format_diagnostics(errors);
    ASSERT_TRUE(skipping.plan_layer(coarse, errors)) << format_diagnostics(errors);
    EXPECT_GT(full.statistics().max_tip_error_mm, 0.2 * profile.planning.tip_tolerance_mm);
    std::size_t index = 1;
    for (double tilt : {0.0, 20.0 * kDeg, 60.0 * kDeg, 85.0 * kDeg}) {
      for (Tool tool : {Tool::model, Tool::support}) {
        const Layer layer = ring(0.4 + 0.4 * static_cast<double>(index), tilt, 2, index, tool);
        ASSERT_TRUE(full.plan_layer(layer, errors)) << format_diagnostics(errors);
        ASSERT_TRUE(skipping.plan_layer(layer, errors)) << format_diagnostics(errors);
        ++index;
      }
    }
    ASSERT_EQ(with.moves.size(), without.moves.size()) << name;
    std::size_t skipped = 0;
    for (std::size_t i = 0; i < with.moves.size(); ++i) {
      const Move& a = with.moves[i];
      const Move& b = without.moves[i];
      ASSERT_TRUE(same_motion(a, b)) << i;
      ASSERT_TRUE(same(a.deviation_rad, b.deviation_rad));
      if (std::isnan(b.tip_error_mm)) {
        ++skipped;
        EXPECT_LE(a.tip_error_mm, full.statistics().max_tip_error_mm);
      } else {
        ASSERT_TRUE(same(a.tip_error_mm, b.tip_error_mm));
      }
      ASSERT_FALSE(std::isnan(a.tip_error_mm));
    }
    // The vertical rings' moves skip (no turn); the tilted ones', C turning 3° a move about
    // a 20 mm lever, are sampled (their bound is above the worst).
    EXPECT_GT(skipped, with.moves.size() / 5) << name;
    EXPECT_TRUE(same(full.statistics().max_tip_error_mm, skipping.statistics().max_tip_error_mm));
    EXPECT_EQ(full.statistics().print_moves, skipping.statistics().print_moves);
    EXPECT_TRUE(same(full.statistics().estimated_time_s, skipping.statistics().estimated_time_s));
  }
}

// add_cosine(x) bins and takes the maximum as add(std::acos(x)) does, bit for bit: random
// angles over the whole range and near the bound, every bin edge's cosine a few ulps either
// way, the ends (1, -1, cos 45°) and runs that fall and rise (the maximum changing or not).
TEST(DeviationHistogram, ACosineIsBinnedAsItsAngle) {
  std::mt19937_64 random(20261218);
  std::vector<double> cosines = {
      1.0, -1.0, 0.0, -0.0, std::cos(45.0 * kDeg), std::nextafter(1.0, 0.0)};
  for (int k = 0; k <= 4501; ++k) {
    double edge = std::cos(static_cast<double>(k) / 100.0 * kDeg);
    for (int step = 0; step < 4; ++step) edge = std::nextafter(edge, 2.0);
    for (int step = 0; step < 8; ++step, edge = std::nextafter(edge, -2.0)) {
      cosines.push_back(std::clamp(edge, -1.0, 1.0));
    }
  }
  std::uniform_real_distribution<double> any_angle(0.0, std::numbers::pi);
  std::uniform_real_distribution<double> near_bound(0.0, 6.0 * kDeg);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int i = 0; i < 200000; ++i) cosines.push_back(std::cos(any_angle(random)));
  for (int i = 0; i < 200000; ++i) cosines.push_back(std::cos(near_bound(random)));
  for (int i = 0; i < 50000; ++i) cosines.push_back(unit(random));
  // At the bound, within a few ulps, again and again (the taut string's touching points).
  const double at_bound = std::cos(6.0 * kDeg * (1.0 - 1e-6));
  for (int i = 0; i < 20000; ++i) {
    double x = at_bound;
    for (int step = static_cast<int>(random() % 9); step > 0; --step) x = std::nextafter(x, 2.0);
    for (int step = static_cast<int>(random() % 9); step > 0; --step) x = std::nextafter(x, -2.0);
    cosines.push_back(x);
  }
  // Falling and rising angles: the maximum rises a little at a time, then never.
  for (int i = 0; i < 20000; ++i) cosines.push_back(std::cos(static_cast<double>(i) * 1e-5));
  for (int i = 20000; i > 0; --i) cosines.push_back(std::cos(static_cast<double>(i) * 1e-5));
  for (const bool shuffled : {false, true}) {
    if (shuffled) std::shuffle(cosines.begin(), cosines.end(), random);
    DeviationHistogram by_angle, by_cosine;
    for (const double x : cosines) {
      by_angle.add(std::acos(x));
      by_cosine.add_cosine(x);
      ASSERT_TRUE(same(by_angle.max(), by_cosine.max())) << x;
    }
    ASSERT_EQ(by_angle.count(), by_cosine.count());
    for (int bin = 0; bin <= 4500; ++bin) {
      const double from = static_cast<double>(bin) / 100.0;
      ASSERT_EQ(by_angle.count_between(from, from + 0.005),
                by_cosine.count_between(from, from + 0.005))
          << bin;
    }
    for (const double fraction : {0.0, 0.5, 0.9, 0.99, 0.999, 1.0}) {
      EXPECT_TRUE(same(by_angle.percentile(fraction), by_cosine.percentile(fraction)));
    }
  }
}

// Without per-move deviations the moves carry NaN for it and nothing else changes: every
// move bit for bit and the deviation statistics (binned from the cosine) the same.
TEST(Planner, MovesWithoutTheirDeviationChangeNoOtherMoveNorStatistic) {
  for (const char* name : {"bc-table-reference", "ac-table-trt"}) {
    const profile::MachineProfile profile = testing::shipped_profile(name);
    Recorder with, without;
    Planner full(profile, with), lean(profile, without);
    lean.set_move_deviations(false);
    std::vector<Diagnostic> errors;
    std::size_t index = 0;
    for (double tilt : {0.0, 3.0 * kDeg, 20.0 * kDeg, 60.0 * kDeg, 85.0 * kDeg}) {
      const Layer layer = ring(0.4 + 0.4 * static_cast<double>(index), tilt, 2, index);
      ASSERT_TRUE(full.plan_layer(layer, errors)) << format_diagnostics(errors);
      ASSERT_TRUE(lean.plan_layer(layer, errors)) << format_diagnostics(errors);
      ++index;
    }
    ASSERT_EQ(with.moves.size(), without.moves.size()) << name;
    for (std::size_t i = 0; i < with.moves.size(); ++i) {
      const Move& a = with.moves[i];
      const Move& b = without.moves[i];
      ASSERT_TRUE(same_motion(a, b)) << i;
      ASSERT_TRUE(same(a.tip_error_mm, b.tip_error_mm));
      ASSERT_FALSE(std::isnan(a.deviation_rad));
      if (a.kind == MoveKind::print) {
        ASSERT_TRUE(std::isnan(b.deviation_rad));
      }
    }
    const DeviationHistogram& d = full.statistics().deviation;
    const DeviationHistogram& e = lean.statistics().deviation;
    EXPECT_GT(d.max(), 1.0 * kDeg) << name;  // the tilted rings deviate
    EXPECT_TRUE(same(d.max(), e.max()));
    EXPECT_EQ(d.count(), e.count());
    for (int bin = 0; bin <= 700; ++bin) {
      const double from = static_cast<double>(bin) / 100.0;
      ASSERT_EQ(d.count_between(from, from + 0.005), e.count_between(from, from + 0.005)) << bin;
    }
    for (const double fraction : {0.5, 0.9, 0.99, 1.0}) {
      EXPECT_TRUE(same(d.percentile(fraction), e.percentile(fraction)));
    }
  }
}

// A ring printed first, 3 mm above where the next ring goes and `offset` mm outside it: the
// head (a 45-degree cone, 2 mm wide 2 mm up) over the lower ring meets it.
Layer overhang(double radius) {
  Layer layer = ring(3.4, 0.0, 1);
  for (Waypoint& w : layer.waypoints) w.position_mm.head<2>() *= radius / 20.0;
  return layer;
}

// The ring's nozzle is vertical (no deviation asked); the axes that clear the head lie on the
// rings of candidates, a third of the bound out at least. The statistics and the moves count
// the deviation of the axis printed, with and without per-move deviations.
TEST(Planner, AnotherAxisWithinTheBoundClearsTheHead) {
  auto profile = reference_profile();
  const double bound = profile.planning.max_normal_deviation_rad;
  for (const bool move_deviations : {true, false}) {
    Recorder sink;
    Planner planner(profile, sink);
    planner.set_move_deviations(move_deviations);
    std::vector<Diagnostic> errors;
    // 23 mm: 0.5 mm farther out than the exact point test needed, for the grid's 0.43 mm.
    ASSERT_TRUE(planner.plan_layer(overhang(23.0), errors)) << format_diagnostics(errors);
    sink.moves.clear();
    Layer below = ring(0.4, 0.0, 1, 1);
    ASSERT_TRUE(planner.plan_layer(below, errors)) << format_diagnostics(errors);
    const PlanStatistics& s = planner.statistics();
    EXPECT_GT(s.head_collisions, 0u);
    EXPECT_EQ(s.head_collisions_avoided, s.head_collisions);
    EXPECT_EQ(s.head_collisions_unavoidable, 0u);
    EXPECT_LE(s.deviation.max(), bound);
    EXPECT_GT(s.deviation.max(), 0.9 * bound / 3.0) << "per-move deviations " << move_deviations;
    EXPECT_GE(s.deviation.count_between(0.9 * bound / 3.0 * 180.0 / std::numbers::pi, 90.0),
              s.head_collisions_avoided);
    if (move_deviations) {
      double most = 0.0;
      for (const Move& m : sink.moves) most = std::max(most, m.deviation_rad);
      EXPECT_GT(most, 0.9 * bound / 3.0);
    }
  }
}

TEST(Planner, AHeadCollisionNoAxisClearsFailsWithItsLine) {
  auto profile = reference_profile();
  profile.planning.on_head_collision = profile::PlanningTolerances::OnHeadCollision::fail;
  Recorder sink;
  Planner planner(profile, sink);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(overhang(20.5), errors)) << format_diagnostics(errors);
  EXPECT_FALSE(planner.plan_layer(ring(0.4, 0.0, 1, 1), errors));
  ASSERT_FALSE(errors.empty());
  EXPECT_EQ(format_diagnostic(errors[0]).rfind(
                "ring.txt:1: the print head would touch printed material", 0),
            0u)
      << format_diagnostic(errors[0]);
  EXPECT_GT(planner.statistics().head_collisions_unavoidable, 0u);
}

}  // namespace
}  // namespace trunnion::planner

// The G-code words: exactly rounded fixed notation (printf's), trailing zeros and point
// trimmed, never "-0"; the writer's fast path for whole numbers of the last digit must give
// the same text as the general one on every value, rounded first or not.
TEST(GcodeWriter, NumbersAreExactlyRoundedFixedNotationTrimmed) {
  const auto reference = [](double v, int decimals) {
    char text[400];
    std::snprintf(text, sizeof text, "%.*f", decimals, v);
    std::string s = text;
    if (s.find('.') != std::string::npos) {
      while (s.back() == '0') s.pop_back();
      if (s.back() == '.') s.pop_back();
    }
    return s == "-0" ? std::string("0") : s;
  };
  std::mt19937_64 random(4);
  std::uniform_real_distribution<double> wide(-2000.0, 2000.0);
  std::vector<double> values = {
      0.0,    -0.0,   1.0,      -1.0,   0.5,   0.0005, -0.0005,
      1.0005, 2.675,  123.4565, 1e-9,   -1e-9, 1e8,    -999999999.0,
      1e9,    1.5e12, 1e300,    -1e300, 0.1,   0.2,    0.30000000000000004};
  // Every count of trailing zeros in the fraction and of digits in the whole part (the fast
  // path writes them two at a time): d / 10^f for d of 1 to 10 digits, with either sign.
  for (int f = 0; f <= 6; ++f) {
    for (double d = 1.0; d < 1e10; d *= 10.0) {
      for (const double digits : {d, 7.0 * d, d + 3.0, 10.0 * d - 1.0}) {
        values.push_back(digits / std::pow(10.0, f));
        values.push_back(-digits / std::pow(10.0, f));
      }
    }
  }
  for (int i = 0; i < 20000; ++i) values.push_back(wide(random));
  for (int decimals = 0; decimals <= 6; ++decimals) {
    const double scale = std::pow(10.0, decimals);
    for (const double v : values) {
      EXPECT_EQ(trunnion::planner::format_number(v, decimals), reference(v, decimals))
          << v << " " << decimals;
      const double rounded = std::round(v * scale) / scale;  // as the writer rounds its words
      EXPECT_EQ(trunnion::planner::format_number(rounded, decimals), reference(rounded, decimals))
          << rounded << " " << decimals;
      const double floored = std::floor(v * scale) / scale;  // as it floors F
      EXPECT_EQ(trunnion::planner::format_number(floored, decimals), reference(floored, decimals))
          << floored << " " << decimals;
    }
  }
}

// The writer writes its words' digits in place (not through format_number): every word of
// random moves, of every length, sign and count of trailing zeros, must read as
// format_number gives its rounded value.
TEST(GcodeWriter, MoveWordsReadAsFormatNumberGivesThem) {
  using trunnion::planner::format_number;
  const trunnion::profile::MachineProfile profile =
      trunnion::testing::shipped_profile("bc-table-reference");
  std::ostringstream out;
  trunnion::planner::GcodeWriter writer(profile, out);
  std::mt19937_64 random(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  // Magnitudes from 1e-5 to 1e8, either sign, some exactly whole or on few decimals, and
  // some at the edges of the writer's 8-digit path (10^8 of 10^-3, -4, -5: 100000 mm, 10000
  // deg, 1000 mm of filament) and of the digit counts, or rounding onto them.
  const std::array<double, 12> edges = {99999.999, 100000.0,   99999.9995, 9999.9999,
                                        10000.0,   9999.99995, 999.99999,  1000.0,
                                        0.00001,   0.0001,     0.0005,     0.0};
  const auto value = [&] {
    const double magnitude = std::pow(10.0, 13.0 * unit(random) - 5.0);
    const double v = random() % 2 ? -magnitude : magnitude;
    switch (random() % 5) {
      case 0:
        return std::round(v);
      case 1:
        return std::round(v * 10.0) / 10.0;
      case 2: {
        const double edge = edges[random() % edges.size()];
        return random() % 2 ? -edge : edge;
      }
      default:
        return v;
    }
  };
  using trunnion::motion::kRadiansPerDegree;
  const auto rounded = [](double v, int decimals) {
    const double scale = std::pow(10.0, decimals);
    return std::round(v * scale) / scale;
  };
  std::vector<std::string> expected;
  std::array<std::optional<double>, 5> last;
  for (int i = 0; i < 20000; ++i) {
    trunnion::planner::Move m;
    m.end.linear_mm = {value(), value(), value()};
    m.end.tilt_rad = value() * kRadiansPerDegree;
    m.end.c_rad = value() * kRadiansPerDegree;
    m.extrusion_mm = random() % 3 ? value() : 0.0;
    m.duration_s = 1.0;
    const std::array<double, 5> words = {
        rounded(m.end.linear_mm.x(), 3), rounded(m.end.linear_mm.y(), 3),
        rounded(m.end.linear_mm.z(), 3), rounded(m.end.tilt_rad / kRadiansPerDegree, 4),
        rounded(m.end.c_rad / kRadiansPerDegree, 4)};
    const char letters[] = {'X', 'Y', 'Z', 'B', 'C'};
    std::string line = "G1";
    for (std::size_t k = 0; k < 5; ++k) {
      if (last[k] && *last[k] == words[k]) continue;
      last[k] = words[k];
      line += std::string(" ") + letters[k] + format_number(words[k], k < 3 ? 3 : 4);
    }
    const double e = rounded(m.extrusion_mm, 5);
    if (e != 0.0) line += " E" + format_number(e, 5);
    if (line == "G1") continue;  // nothing to write
    expected.push_back(line);
    writer.move(m);
  }
  std::istringstream lines(out.str());
  std::size_t index = 0;
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("G1 ", 0) != 0) continue;
    ASSERT_LT(index, expected.size());
    // The writer's F word (the feed rule's) ends the line; the test does not compute it.
    const std::size_t feed = line.rfind(" F");
    ASSERT_NE(feed, std::string::npos) << line;
    EXPECT_EQ(line.substr(0, feed), expected[index]) << index;
    ++index;
  }
  EXPECT_EQ(index, expected.size());
}

// The writer's digits: eight_digits against printf's, at every power of ten and one below,
// and over random numbers below 10^8.
TEST(GcodeWriter, EightDigitsAreTheDecimalDigits) {
  std::vector<std::uint32_t> numbers = {0, 99999999, 12345678, 10000001};
  for (std::uint32_t p = 1; p <= 10000000; p *= 10) {
    for (const std::uint32_t n : {p, p - 1, p + 1, 9 * p, 10 * p - 1}) numbers.push_back(n);
  }
  std::mt19937 random(11);
  std::uniform_int_distribution<std::uint32_t> below(0, 99999999);
  for (int i = 0; i < 200000; ++i) numbers.push_back(below(random));
  for (const std::uint32_t n : numbers) {
    char expected[16];
    std::snprintf(expected, sizeof expected, "%08u", n);
    const std::uint64_t digits = trunnion::planner::eight_digits(n);
    std::string text(8, ' ');
    for (std::size_t i = 0; i < 8; ++i) {
      const auto digit = static_cast<unsigned>((digits >> (8 * i)) & 0xFF);
      ASSERT_LT(digit, 10u) << n;
      text[i] = static_cast<char>('0' + digit);
    }
    ASSERT_EQ(text, expected) << n;
  }
}

// The feed rule: F from the longest of the planned duration and each rounded joint step at
// its max velocity (the writer divides only where a step could lengthen the move), F
// floored. Random small moves whose durations sit at, just around and away from their
// joints' least time, in units-per-minute (Marlin) and inverse-time (RepRapFirmware)
// dialects: every F as the plain rule gives it.
TEST(GcodeWriter, FeedWordsFollowThePlainFeedRule) {
  using trunnion::motion::kRadiansPerDegree;
  using trunnion::planner::format_number;
  for (const char* name : {"bc-table-reference", "head-table"}) {
    const trunnion::profile::MachineProfile profile = trunnion::testing::shipped_profile(name);
    const bool inverse_time = profile.board.dialect != trunnion::profile::Dialect::marlin;
    std::ostringstream out;
    trunnion::planner::GcodeWriter writer(profile, out);
    std::mt19937_64 random(5);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    const auto rounded = [](double v, int decimals) {
      const double scale = std::pow(10.0, decimals);
      return std::round(v * scale) / scale;
    };
    const std::array<trunnion::motion::Joint, 5> joints = {
        trunnion::motion::Joint::x, trunnion::motion::Joint::y, trunnion::motion::Joint::z,
        trunnion::motion::Joint::tilt, trunnion::motion::Joint::c};
    std::array<double, 5> at = {0, 0, 0, 0, 0};  // degrees for the rotaries
    std::vector<std::string> expected;
    bool first = true;
    for (int i = 0; i < 20000; ++i) {
      std::array<double, 5> next = at;
      for (std::size_t k = 0; k < 5; ++k) {
        if (random() % 4 == 0) continue;  // this word repeats
        next[k] += (unit(random) - 0.5) * (random() % 2 ? 2.0 : 0.01);
      }
      trunnion::planner::Move m;
      m.end.linear_mm = {next[0], next[1], next[2]};
      m.end.tilt_rad = next[3] * kRadiansPerDegree;
      m.end.c_rad = next[4] * kRadiansPerDegree;
      m.extrusion_mm = random() % 2 ? 0.01 + unit(random) : 0.0;
      // The words as written, and the least time of their steps.
      const std::array<double, 5> written = {next[0], next[1], next[2],
                                             m.end.tilt_rad / kRadiansPerDegree,
                                             m.end.c_rad / kRadiansPerDegree};
      double least = 0.0, linear2 = 0.0, angular2 = 0.0;
      bool changed = first;
      for (std::size_t k = 0; k < 5; ++k) {
        const int decimals = k < 3 ? 3 : 4;
        const double from = rounded(at[k], decimals);
        const double to = rounded(written[k], decimals);
        changed = changed || from != to;
        const double delta = first || from == to ? 0.0 : to - from;
        (k < 3 ? linear2 : angular2) += delta * delta;
        least = std::max(least, std::abs(delta) * (k < 3 ? 1.0 : kRadiansPerDegree) /
                                    profile.limits[joints[k]].max_velocity);
      }
      switch (random() % 6) {
        case 0:
          m.duration_s = least;
          break;
        case 1:
          m.duration_s = std::nextafter(least, 1.0);
          break;
        case 2:
          m.duration_s = std::nextafter(least, 0.0);
          break;
        case 3:
          m.duration_s = least * (1.0 - 1e-15);
          break;
        default:
          m.duration_s = least * (0.5 + unit(random));
          break;
      }
      if (first) m.duration_s = 0.0;  // the first move runs at the travel feed
      writer.move(m);
      at = written;
      const double e = rounded(m.extrusion_mm, 5);
      if (!changed && e == 0.0) continue;  // nothing written
      if (first || m.duration_s <= 0.0) {
        first = false;
        expected.emplace_back();  // no planned duration: not this rule
        continue;
      }
      const double minutes = std::max(m.duration_s, least) / 60.0;
      const double moved = linear2 > 0.0    ? std::sqrt(linear2)
                           : angular2 > 0.0 ? std::sqrt(angular2)
                                            : std::abs(e);
      const double feed = inverse_time ? std::floor(1.0 / minutes * 1e4) / 1e4
                                       : std::floor(moved / minutes * 100.0) / 100.0;
      expected.push_back(format_number(feed, inverse_time ? 4 : 2));
    }
    std::istringstream lines(out.str());
    std::size_t index = 0;
    for (std::string line; std::getline(lines, line);) {
      if (line.rfind("G1 ", 0) != 0) continue;
      ASSERT_LT(index, expected.size());
      if (!expected[index].empty()) {
        EXPECT_EQ(line.substr(line.rfind(" F") + 2), expected[index]) << name << " " << line;
      }
      ++index;
    }
    EXPECT_EQ(index, expected.size()) << name;
  }
}

namespace trunnion::planner {
namespace {

// The rotary path's tilt gates, bounded first and computed exactly only where the string
// touches them or cannot pass them by their bounds, give the plain computation's choices bit
// for bit, and so do C's sines reused where C runs flat: over random sections (smooth and jumping
// normals, vertical stretches, repeated waypoints, normals a hair off unit and far off it),
// deviation bounds from 0 to past the series' reach, tilt limits that clip the gates or empty them,
// continuous or bounded joints.
TEST(RotaryPath, BoundedTiltGatesGiveThePlainChoicesBitForBit) {
  using Eigen::Vector3d;
  using trunnion::motion::kRadiansPerDegree;
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, 1.0);
  const auto same_bits = [](double a, double b) {
    return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
  };
  std::size_t compared = 0, flat_c = 0;
  for (const char* name : {"bc-table-reference", "ac-table-trt", "head-table"}) {
    const profile::MachineProfile profile = testing::shipped_profile(name);
    const motion::MachineGeometry& g = profile.geometry;
    for (int trial = 0; trial < 1500; ++trial) {
      RotaryPathOptions options;
      const double bounds_deg[] = {0.0, 0.5, 2.0, 6.0, 6.0, 6.0, 15.0, 40.0, 60.0};
      options.max_deviation_rad = bounds_deg[trial % 9] * kRadiansPerDegree;
      options.singular_cone_rad = trial % 4 == 0 ? 0.0 : 2.0 * kRadiansPerDegree;
      options.feed_mm_s = trial % 3 == 0 ? 5.0 : 40.0;
      options.deviation_angles = trial % 2 == 0;
      options.tilt = profile.limits[motion::Joint::tilt];
      options.c = profile.limits[motion::Joint::c];
      switch (trial % 5) {
        case 1:  // narrow: clips most gates, empties some
          options.tilt.continuous = false;
          options.tilt.min = -12.0 * kRadiansPerDegree;
          options.tilt.max = 12.0 * kRadiansPerDegree;
          break;
        case 2:  // one-sided, its edge at the vertical
          options.tilt.continuous = false;
          options.tilt.min = 0.0;
          options.tilt.max = 95.0 * kRadiansPerDegree;
          break;
        case 3:
          options.tilt.continuous = true;
          options.c.continuous = true;
          break;
        default:
          break;
      }
      // A walk over the sphere: tilts up to ~70 degrees, steps from none to jumps.
      const std::size_t n = 1 + static_cast<std::size_t>(fraction(rng) * 240.0);
      std::vector<Waypoint> section(n);
      Vector3d position(unit(rng) * 30.0, unit(rng) * 30.0, 5.0);
      Vector3d normal = Vector3d(0.5 * unit(rng), 0.5 * unit(rng), 1.0).normalized();
      const double wander = trial % 7 == 0 ? 0.6 : 0.05 * fraction(rng);
      for (std::size_t i = 0; i < n; ++i) {
        const double r = fraction(rng);
        if (r > 0.1) position += Vector3d(unit(rng), unit(rng), 0.0) * 0.8;  // else repeated
        if (r < 0.03) {
          normal = Vector3d::UnitZ();
        } else {
          normal = (normal + wander * Vector3d(unit(rng), unit(rng), unit(rng))).normalized();
          if (normal.z() < 0.3) normal = (normal + Vector3d(0.0, 0.0, 0.5)).normalized();
        }
        section[i].position_mm = position;
        section[i].normal = normal;
        if (r > 0.98) section[i].normal *= 1.0 + 1e-13 * unit(rng);  // a hair off unit
        if (r > 0.995) section[i].normal *= 1.0 + 1e-6;              // far off: exact gates
      }
      const double c_start = unit(rng) * 4.0;
      options.exact_tilt_gates = true;
      const RotaryPath plain = choose_rotaries(g, section, c_start, options);
      options.exact_tilt_gates = false;
      const RotaryPath bounded = choose_rotaries(g, section, c_start, options);
      ASSERT_EQ(bounded.break_at, plain.break_at) << name << " trial " << trial;
      ASSERT_EQ(bounded.choices.size(), plain.choices.size()) << name << " trial " << trial;
      for (std::size_t i = 0; i < plain.choices.size(); ++i) {
        const RotaryChoice& a = bounded.choices[i];
        const RotaryChoice& b = plain.choices[i];
        const std::array<std::pair<double, double>, 11> fields = {{
            {a.rotary.tilt_rad, b.rotary.tilt_rad},
            {a.rotary.c_rad, b.rotary.c_rad},
            {a.rotary.sin_tilt, b.rotary.sin_tilt},
            {a.rotary.cos_tilt, b.rotary.cos_tilt},
            {a.rotary.sin_c, b.rotary.sin_c},
            {a.rotary.cos_c, b.rotary.cos_c},
            {a.realised_axis.x(), b.realised_axis.x()},
            {a.realised_axis.y(), b.realised_axis.y()},
            {a.realised_axis.z(), b.realised_axis.z()},
            {a.cos_deviation, b.cos_deviation},
            {a.deviation_rad, b.deviation_rad},
        }};
        for (std::size_t f = 0; f < fields.size(); ++f) {
          ASSERT_TRUE(same_bits(fields[f].first, fields[f].second))
              << name << " trial " << trial << " waypoint " << i << " field " << f << ": "
              << fields[f].first << " against " << fields[f].second;
        }
        ASSERT_EQ(a.singular, b.singular);
        ++compared;
        flat_c += i > 0 && same_bits(b.rotary.c_rad, plain.choices[i - 1].rotary.c_rad);
      }
    }
  }
  EXPECT_GT(compared, 100000u);
  // C's sines are reused along flat stretches of C: the cases must hold many.
  EXPECT_GT(flat_c, compared / 10);
}

}  // namespace
}  // namespace trunnion::planner
