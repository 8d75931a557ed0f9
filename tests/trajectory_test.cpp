// The trajectory planner, and the timed plan checked from its sampled trajectory alone.
#include "motion/trajectory.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <sstream>
#include <vector>

#include "io/line_numbers.hpp"
#include "motion/kinematics.hpp"
#include "motion/square_root.hpp"
#include "planner/plan.hpp"
#include "planner/timing.hpp"
#include "shipped_profile.hpp"

namespace trunnion {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

motion::TrajectoryLimits simple_limits() {
  motion::TrajectoryLimits l;
  l.max_velocity = {100, 100, 100, 90 * kDeg, 90 * kDeg};
  l.max_acceleration = {1000, 1000, 1000, 900 * kDeg, 900 * kDeg};
  l.max_jerk = {5, 5, 5, 4.5 * kDeg, 4.5 * kDeg};
  return l;
}

std::vector<motion::TimedSegment> run(const std::vector<motion::PathSegment>& path,
                                      std::size_t window) {
  std::vector<motion::TimedSegment> out;
  motion::TrajectoryPlanner planner(simple_limits(), window,
                                    [&](const motion::TimedSegment& s) { out.push_back(s); });
  for (const auto& s : path) planner.push(s);
  planner.flush();
  return out;
}

TEST(Trajectory, OneLongMoveIsATrapezoidFromRestToRest) {
  motion::PathSegment s;
  s.delta = {100.0, 0, 0, 0, 0};  // 1 s at 100 mm/s; 0.1 s to reach it at 1000 mm/s²
  const auto timed = run({s}, 0);
  ASSERT_EQ(timed.size(), 1u);
  EXPECT_NEAR(timed[0].duration_s, 1.1, 1e-12);
  EXPECT_NEAR(timed[0].peak_speed, 1.0, 1e-12);
  EXPECT_NEAR(motion::fraction_at(timed[0], 0.1), 0.05, 1e-12);
  EXPECT_NEAR(motion::fraction_at(timed[0], 1.1), 1.0, 1e-12);
}

TEST(Trajectory, TheFeedCapsTheTipAndAShortMoveNeverReachesIt) {
  motion::PathSegment s;
  s.delta = {10.0, 0, 0, 0, 0};
  s.tip_length_mm = 10.0;
  s.feed_mm_s = 25.0;
  const auto timed = run({s}, 0);
  // 25 mm/s is w = 0.25; up in 0.025 s over 0.3125 mm, the same down, cruise 9.375 mm.
  EXPECT_NEAR(timed[0].duration_s, 0.025 + 0.025 + 9.375 / 25.0, 1e-12);
  s.delta = {0.1, 0, 0, 0, 0};
  s.tip_length_mm = 0.1;
  const auto short_move = run({s}, 0);
  EXPECT_NEAR(short_move[0].peak_speed, std::sqrt(10.0 * 0.001), 1e-12);  // sqrt(α λ)
}

TEST(Trajectory, JunctionsLimitTheSpeedByTheJerkAllowance) {
  motion::PathSegment a, b;
  a.delta = {50.0, 0, 0, 0, 0};
  b.delta = {0, 50.0, 0, 0, 0};  // a right angle: X stops, Y starts
  const auto timed = run({a, b}, 0);
  // Each of X and Y may jump by 5 mm/s: w at the corner is 0.05.
  EXPECT_NEAR(timed[0].exit_speed, 0.05, 1e-12);
  EXPECT_NEAR(timed[1].entry_speed, 0.05, 1e-12);
  a.stop_after = true;
  EXPECT_EQ(run({a, b}, 0)[0].exit_speed, 0.0);
}

TEST(Trajectory, LookaheadOverAWindowMatchesTheOfflinePlan) {
  // A long gentle curve: 4,000 short segments whose direction turns slowly.
  std::vector<motion::PathSegment> path;
  for (int i = 0; i < 4000; ++i) {
    motion::PathSegment s;
    const double a = 0.002 * i;
    s.delta = {0.5 * std::cos(a), 0.5 * std::sin(a), 0.0, 0.0, 0.3 * kDeg * std::sin(0.01 * i)};
    s.tip_length_mm = 0.5;
    s.feed_mm_s = 40.0;
    s.stop_after = i % 1000 == 999;
    path.push_back(s);
  }
  double offline = 0.0, windowed = 0.0;
  for (const auto& t : run(path, 0)) offline += t.duration_s;
  for (const auto& t : run(path, 64)) windowed += t.duration_s;
  EXPECT_NEAR(windowed, offline, 1e-9 * offline);
  // A window too short for the braking distance is slower, never faster.
  double tiny = 0.0;
  for (const auto& t : run(path, 2)) tiny += t.duration_s;
  EXPECT_GE(tiny, offline - 1e-9);
}

// The lower bounds each timed segment carries: equal to the plan where nothing couples the
// segments (one move from rest to rest), and never above it on a long path, whatever the
// window; stops-only below junctions, velocity-limited below both.
TEST(Trajectory, TheLeastTimeBoundsNeverExceedThePlan) {
  motion::PathSegment one;
  one.delta = {100.0, 0, 0, 0, 0};
  const auto single = run({one}, 0);
  EXPECT_NEAR(single[0].velocity_limited_s, 1.0, 1e-12);
  EXPECT_NEAR(single[0].least_at_stops_s, 1.1, 1e-12);
  EXPECT_NEAR(single[0].least_s, 1.1, 1e-12);
  // A right angle at full speed: X must come down to the 5 mm/s junction (0.0975 s over
  // 4.99 mm more than cruising), Y start from it.
  motion::PathSegment x, y;
  x.delta = {50.0, 0, 0, 0, 0};
  y.delta = {0, 50.0, 0, 0, 0};
  const auto corner = run({x, y}, 0);
  double planned = 0.0, least = 0.0, at_stops = 0.0;
  for (const auto& t : corner) {
    planned += t.duration_s;
    least += t.least_s;
    at_stops += t.least_at_stops_s;
  }
  EXPECT_NEAR(least, planned, 1e-12);
  EXPECT_NEAR(at_stops, 2 * (0.5 + 0.05), 1e-12);  // rest to rest, the corner at full speed

  std::vector<motion::PathSegment> path;
  for (int i = 0; i < 3000; ++i) {
    motion::PathSegment s;
    const double a = 0.01 * i + 0.3 * std::sin(0.05 * i);
    s.delta = {0.6 * std::cos(a), 0.6 * std::sin(a), 0.01, 0.0, 0.8 * kDeg * std::sin(0.02 * i)};
    s.tip_length_mm = 0.6;
    s.feed_mm_s = i % 700 < 350 ? 30.0 : 60.0;
    s.stop_after = i % 500 == 499;
    s.fixed_duration_s = i % 900 == 450 ? 0.2 : 0.0;
    if (s.fixed_duration_s > 0.0) s.delta = {};
    path.push_back(s);
  }
  for (std::size_t window : {std::size_t{0}, std::size_t{64}, std::size_t{3}}) {
    double total = 0.0, velocity = 0.0, stops = 0.0, bound = 0.0;
    for (const auto& t : run(path, window)) {
      EXPECT_LE(t.least_s, t.duration_s + 1e-12) << "window " << window << " segment " << t.id;
      total += t.duration_s;
      velocity += t.velocity_limited_s;
      stops += t.least_at_stops_s;
      bound += t.least_s;
    }
    EXPECT_LT(velocity, stops) << window;
    EXPECT_LT(stops, bound) << window;
    EXPECT_LE(bound, total) << window;
    if (window != 3) {
      EXPECT_LT(total, 1.01 * bound) << window;  // near optimal here
    }
  }
}

struct Discard final : planner::MoveSink {
  void layer_started(const planner::Layer&) override {}
  void move(const planner::Move&) override {}
};

planner::Layer ring(double z, double tilt, int loops) {
  planner::Layer layer;
  layer.file = "ring.txt";
  const int per_loop = 90;
  for (int i = 0; i <= loops * per_loop; ++i) {
    const double a = 2.0 * std::numbers::pi * i / per_loop;
    planner::Waypoint w;
    w.position_mm = {20.0 * std::cos(a), 20.0 * std::sin(a), z};
    w.normal = {std::sin(tilt) * std::cos(a), std::sin(tilt) * std::sin(a), std::cos(tilt)};
    w.travel_before = i == 0;
    w.width_mm = 0.5;
    w.height_mm = 0.3;
    w.source_line = i + 1;
    layer.waypoints.push_back(w);
  }
  return layer;
}

struct Sample {
  double t;
  std::array<double, 5> q;  // mm, mm, mm, deg, deg
  double e, tip_speed;
};

std::vector<Sample> parse_csv(const std::string& text) {
  std::vector<Sample> samples;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    for (char& c : line) c = c == ',' ? ' ' : c;
    std::array<double, 8> v{};
    EXPECT_EQ(parse_numbers(line, v), "") << line;
    samples.push_back({v[0], {v[1], v[2], v[3], v[4], v[5]}, v[6], v[7]});
  }
  return samples;
}

// The sampled trajectory, on its own: no joint faster than its limit, no velocity change
// between samples beyond acceleration times the step plus one junction's allowed jump, and
// filament per millimetre of tip path constant along a feature of constant bead.
TEST(Trajectory, SampledPlanStaysWithinEveryJointsLimits) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  Discard discard;
  planner::TrajectoryTiming timing(p, discard);
  std::ostringstream csv;
  const double dt = 0.002;
  timing.sample_to(csv, dt);
  planner::Planner planner(p, timing);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(ring(0.5, 25.0 * kDeg, 3), errors)) << format_diagnostics(errors);
  planner.finish();
  timing.finish();
  const auto samples = parse_csv(csv.str());
  ASSERT_GT(samples.size(), 1000u);

  const motion::TrajectoryLimits limits = motion::trajectory_limits(p.limits);
  const std::array<double, 5> unit = {1, 1, 1, kDeg, kDeg};
  double worst_velocity = 0.0, worst_change = 0.0;
  for (std::size_t i = 2; i < samples.size(); ++i) {
    for (std::size_t j = 0; j < 5; ++j) {
      const double v1 = (samples[i - 1].q[j] - samples[i - 2].q[j]) * unit[j] / dt;
      const double v2 = (samples[i].q[j] - samples[i - 1].q[j]) * unit[j] / dt;
      worst_velocity = std::max(worst_velocity, std::abs(v2) / limits.max_velocity[j]);
      // Rounding of the CSV (1e-4 mm, 1e-5 deg) allows a little on top.
      const double allowed =
          limits.max_acceleration[j] * dt + limits.max_jerk[j] + 2e-4 * unit[j] / dt;
      worst_change = std::max(worst_change, std::abs(v2 - v1) / allowed);
    }
  }
  EXPECT_LE(worst_velocity, 1.0 + 0.01);
  EXPECT_LE(worst_change, 1.0);

  // Filament per mm of tip path, wherever the tip prints.
  const double per_mm = 0.5 * 0.3 / (std::numbers::pi * 0.25 * 1.75 * 1.75);
  std::size_t checked = 0;
  for (std::size_t i = 1; i < samples.size(); ++i) {
    const double de = samples[i].e - samples[i - 1].e;
    if (samples[i].tip_speed < 5.0 || samples[i - 1].tip_speed < 5.0 || de <= 0.0) continue;
    const auto tip = [&](const Sample& s) {
      return motion::forward(p.geometry, {{s.q[0], s.q[1], s.q[2]}, s.q[3] * kDeg, s.q[4] * kDeg})
          .tip_mm;
    };
    const double ds = (tip(samples[i]) - tip(samples[i - 1])).norm();
    if (ds < 0.02) continue;  // too short for the CSV's rounding
    EXPECT_NEAR(de / ds, per_mm, 0.03 * per_mm) << "t=" << samples[i].t;
    ++checked;
  }
  EXPECT_GT(checked, 500u);
  RecordProperty("samples", std::to_string(samples.size()));
  RecordProperty("worst_velocity_ratio", std::to_string(worst_velocity));
  RecordProperty("worst_velocity_change_ratio", std::to_string(worst_change));
}

// A tight curl (radius 2 mm, nozzle tilted 20 degrees outwards, so C must turn a full turn
// every 12.6 mm) then a straight line with the nozzle held: the rotary joint limits the tip
// in the curl and nowhere else.
TEST(Trajectory, RotariesSlowTheTipOnlyWhereTheyMustTurnFast) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  planner::Layer layer;
  layer.file = "curl.txt";
  const double tilt = 20.0 * kDeg;
  int line = 0;
  for (int i = 0; i <= 4 * 60; ++i) {  // four turns of the curl
    const double a = 2.0 * std::numbers::pi * i / 60.0;
    planner::Waypoint w;
    w.position_mm = {2.0 * std::cos(a), 2.0 * std::sin(a), 0.5};
    w.normal = {std::sin(tilt) * std::cos(a), std::sin(tilt) * std::sin(a), std::cos(tilt)};
    w.travel_before = i == 0;
    w.source_line = ++line;
    layer.waypoints.push_back(w);
  }
  for (int i = 1; i <= 400; ++i) {  // then 40 mm straight on, the nozzle as it was
    planner::Waypoint w = layer.waypoints.back();
    w.position_mm = {2.0 + 0.1 * i, 0.0, 0.5};
    w.travel_before = false;
    w.source_line = ++line;
    layer.waypoints.push_back(w);
  }
  Discard discard;
  planner::TrajectoryTiming timing(p, discard);
  std::ostringstream csv;
  timing.sample_to(csv, 0.005);
  planner::Planner planner(p, timing);
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(planner.plan_layer(layer, errors)) << format_diagnostics(errors);
  planner.finish();
  timing.finish();
  const auto samples = parse_csv(csv.str());
  double curl_fastest = 0.0, line_fastest = 0.0, c_fastest = 0.0;
  std::vector<double> curl_speeds;
  for (std::size_t i = 1; i < samples.size(); ++i) {
    const Sample& s = samples[i];
    if (s.e <= samples[i - 1].e) continue;  // printing only
    const auto tip =
        motion::forward(p.geometry, {{s.q[0], s.q[1], s.q[2]}, s.q[3] * kDeg, s.q[4] * kDeg})
            .tip_mm;
    const bool in_curl = tip.head<2>().norm() < 2.2 && tip.x() < 2.05;
    (in_curl ? curl_fastest : line_fastest) =
        std::max(in_curl ? curl_fastest : line_fastest, s.tip_speed);
    if (in_curl) curl_speeds.push_back(s.tip_speed);
    if (in_curl) c_fastest = std::max(c_fastest, std::abs(s.q[4] - samples[i - 1].q[4]) / 0.005);
  }
  // In the curl C runs at its limit (90 deg/s) and the tip far below feed (a turn in 4 s is
  // 3.1 mm/s; the bound's freedom lets the ends run faster); on the straight, the feed.
  ASSERT_FALSE(curl_speeds.empty());
  std::nth_element(curl_speeds.begin(), curl_speeds.begin() + curl_speeds.size() / 2,
                   curl_speeds.end());
  const double curl_median = curl_speeds[curl_speeds.size() / 2];
  EXPECT_LT(curl_median, 0.2 * p.feeds.model_mm_s);
  EXPECT_LT(curl_fastest, 0.5 * p.feeds.model_mm_s);
  RecordProperty("curl_median_tip_speed_mm_s", std::to_string(curl_median));
  EXPECT_GT(c_fastest, 0.8 * 90.0);
  EXPECT_GT(line_fastest, 0.99 * p.feeds.model_mm_s);
  EXPECT_LE(line_fastest, p.feeds.model_mm_s * 1.001);
  RecordProperty("curl_tip_speed_mm_s", std::to_string(curl_fastest));
  RecordProperty("curl_c_speed_deg_s", std::to_string(c_fastest));
  RecordProperty("line_tip_speed_mm_s", std::to_string(line_fastest));
}

// least_time's shortcut for ends allowed at least the ceiling gives the bits of the full
// trapezoid: the plain computation here, over random speeds around the ceiling (equal to it,
// just above and below, infinite caps), accelerations and lengths, zeros included.
TEST(Trajectory, LeastTimeMatchesTheFullTrapezoidBitForBit) {
  const auto plain = [](double length, double entry, double exit, double ceiling, double a) {
    entry = std::min({entry, ceiling, std::sqrt(exit * exit + 2.0 * a * length)});
    exit = std::min({exit, ceiling, std::sqrt(entry * entry + 2.0 * a * length)});
    const double reachable =
        std::sqrt(std::max(0.0, (2.0 * a * length + entry * entry + exit * exit) / 2.0));
    const double peak = std::max({std::min(ceiling, reachable), entry, exit});
    const double up = (peak * peak - entry * entry) / (2.0 * a);
    const double down = (peak * peak - exit * exit) / (2.0 * a);
    const double cruise = std::max(0.0, length - up - down);
    return (peak - entry) / a + (peak - exit) / a + (peak > 1e-12 ? cruise / peak : 0.0);
  };
  std::mt19937_64 random(11);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double infinity = std::numeric_limits<double>::infinity();
  const auto around = [&](double ceiling) {
    switch (random() % 6) {
      case 0:
        return ceiling;
      case 1:
        return std::nextafter(ceiling, infinity);
      case 2:
        return std::nextafter(ceiling, 0.0);
      case 3:
        return infinity;
      case 4:
        return ceiling * (1.0 + unit(random));
      default:
        return ceiling * unit(random);
    }
  };
  int shortcut = 0;
  for (int i = 0; i < 200000; ++i) {
    const double ceiling = i % 97 == 0 ? 1e-13 : std::pow(10.0, -6.0 * unit(random));
    const double a = i % 89 == 0 ? infinity : std::pow(10.0, 4.0 * unit(random) - 2.0);
    const double length = i % 83 == 0 ? 0.0 : std::pow(10.0, 6.0 * unit(random) - 5.0);
    const double entry = around(ceiling), exit = around(ceiling);
    shortcut += entry >= ceiling && exit >= ceiling;
    const double fast = motion::least_time(length, entry, exit, ceiling, a);
    const double reference = plain(length, entry, exit, ceiling, a);
    ASSERT_EQ(std::bit_cast<std::uint64_t>(fast), std::bit_cast<std::uint64_t>(reference))
        << length << " " << entry << " " << exit << " " << ceiling << " " << a;
  }
  EXPECT_GT(shortcut, 50000);  // the shortcut was exercised
}

// min_with_square_root against std::min(m, std::sqrt(y)), bit for bit: caps across the whole
// range (zeros, subnormals, the ends of the range where the root is skipped, infinities, NaN)
// and y at, one ulp around and far from m * m, and 0, negative, infinite and NaN.
TEST(SquareRoot, MinWithSquareRootIsTheMinOfTheRoot) {
  std::mt19937_64 random(29);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double infinity = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto cap = [&]() {
    switch (random() % 10) {
      case 0:
        return random() % 2 == 0 ? 0.0 : -0.0;
      case 1:
        return std::ldexp(1.0 + unit(random), -1074 + static_cast<int>(random() % 40));
      case 2:
        return std::nextafter(0x1p-500, random() % 2 == 0 ? 0.0 : infinity);
      case 3:
        return std::nextafter(0x1p500, random() % 2 == 0 ? 0.0 : infinity);
      case 4:
        return random() % 2 == 0 ? infinity : nan;
      case 5:
        return -unit(random);
      default:
        return std::ldexp(1.0 + unit(random), static_cast<int>(random() % 1200) - 600);
    }
  };
  int skipped = 0;
  for (int i = 0; i < 400000; ++i) {
    const double m = cap();
    const double square = m * m;
    double y = 0.0;
    switch (random() % 8) {
      case 0:
        y = square;
        break;
      case 1:
        y = std::nextafter(square, infinity);
        break;
      case 2:
        y = std::nextafter(square, -infinity);
        break;
      case 3:
        y = square * (1.0 + unit(random));
        break;
      case 4:
        y = square * unit(random);
        break;
      case 5:
        y = random() % 2 == 0 ? 0.0 : -unit(random);
        break;
      case 6:
        y = random() % 2 == 0 ? infinity : nan;
        break;
      default:
        y = std::ldexp(unit(random), static_cast<int>(random() % 2100) - 1050);
    }
    skipped += m >= 0x1p-500 && m <= 0x1p500 && y >= square;
    const double fast = motion::min_with_square_root(m, y);
    const double plain = std::min(m, std::sqrt(y));
    ASSERT_EQ(std::bit_cast<std::uint64_t>(fast), std::bit_cast<std::uint64_t>(plain))
        << std::hexfloat << m << " " << y;
  }
  EXPECT_GT(skipped, 50000);  // the shortcut was exercised
}

// The plain computation of the trajectory (every quotient divided out, every trapezoid's
// ramps computed, the whole backward pass), which the planner must reproduce bit for bit:
// its backward pass stops where the entries stop changing, its lower bounds share a
// trapezoid where the caps are the ceilings, and any shortcut taken later must keep the bits.
class PlainTrajectory {
 public:
  PlainTrajectory(const motion::TrajectoryLimits& limits, std::size_t window)
      : limits_(limits), window_(window) {}

  void push(const motion::PathSegment& path) {
    Pending p;
    p.fixed = path.fixed_duration_s;
    p.id = path.id;
    p.stop_after = path.stop_after;
    motion::JointVector direction{};
    for (std::size_t j = 0; j < motion::kJointCount; ++j) {
      p.length = std::max(p.length, std::abs(path.delta[j]) / limits_.max_velocity[j]);
    }
    if (p.length > kTiny && path.fixed_duration_s <= 0.0) {
      p.ceiling = 1.0;
      if (path.feed_mm_s > 0.0 && path.tip_length_mm > kTiny) {
        p.ceiling = std::min(1.0, path.feed_mm_s * p.length / path.tip_length_mm);
      }
      p.acceleration = kInfinity;
      for (std::size_t j = 0; j < motion::kJointCount; ++j) {
        direction[j] = path.delta[j] / p.length;
        if (std::abs(path.delta[j]) > kTiny) {
          p.acceleration = std::min(
              p.acceleration, limits_.max_acceleration[j] * p.length / std::abs(path.delta[j]));
        }
      }
      p.junction = 0.0;
      if (have_last_) {
        p.junction = kInfinity;
        for (std::size_t j = 0; j < motion::kJointCount; ++j) {
          const double jump = std::abs(direction[j] - last_[j]);
          if (jump > kTiny) p.junction = std::min(p.junction, limits_.max_jerk[j] / jump);
        }
        ++(p.junction >= 1.0 ? junctions_not_limiting : junctions_limiting);
      }
      p.after_stop = !have_last_;
      last_ = direction;
      have_last_ = !path.stop_after;
    } else {
      p.length = 0.0;
      p.ceiling = 0.0;
      p.acceleration = 1.0;
      have_last_ = false;
    }
    window_items_.push_back(p);
    // The whole backward pass, without stopping early.
    double next_entry = 0.0;
    for (std::size_t k = window_items_.size(); k-- > 0;) {
      Pending& q = window_items_[k];
      const double exit = q.stop_after ? 0.0 : next_entry;
      double entry = std::min(
          {q.junction, q.ceiling, std::sqrt(exit * exit + 2.0 * q.acceleration * q.length)});
      if (k > 0) entry = std::min(entry, window_items_[k - 1].ceiling);
      q.entry = next_entry = entry;
    }
    if (window_ > 0 && window_items_.size() > window_) {
      release(std::min(window_items_[1].entry, window_items_[0].ceiling));
    }
  }

  void flush() {
    while (!window_items_.empty()) {
      release(window_items_.size() > 1 ? window_items_[1].entry : 0.0);
    }
    have_last_ = false;
  }

  std::vector<motion::TimedSegment> out;
  std::size_t junctions_limiting = 0;
  std::size_t junctions_not_limiting = 0;
  std::size_t flat_ramps = 0;  // trapezoids entering or leaving at their peak

 private:
  static constexpr double kTiny = 1e-12;
  static constexpr double kInfinity = std::numeric_limits<double>::infinity();
  struct Pending {
    double fixed = 0.0;
    std::size_t id = 0;
    bool stop_after = false;
    double length = 0.0, ceiling = 1.0, acceleration = 0.0, junction = 0.0, entry = 0.0;
    bool after_stop = true;
  };

  motion::TimedSegment trapezoid(double length, double entry, double exit, double ceiling,
                                 double a) {
    motion::TimedSegment t;
    t.length = length;
    t.entry_speed = entry;
    t.exit_speed = exit;
    t.acceleration = a;
    const double reachable =
        std::sqrt(std::max(0.0, (2.0 * a * length + entry * entry + exit * exit) / 2.0));
    const double peak = std::max({std::min(ceiling, reachable), entry, exit});
    t.peak_speed = peak;
    flat_ramps += peak == entry || peak == exit;
    const double up = (peak * peak - entry * entry) / (2.0 * a);
    const double down = (peak * peak - exit * exit) / (2.0 * a);
    const double cruise = std::max(0.0, length - up - down);
    t.duration_s = (peak - entry) / a + (peak - exit) / a + (peak > kTiny ? cruise / peak : 0.0);
    return t;
  }

  double least(double length, double entry, double exit, double ceiling, double a) {
    entry = std::min({entry, ceiling, std::sqrt(exit * exit + 2.0 * a * length)});
    exit = std::min({exit, ceiling, std::sqrt(entry * entry + 2.0 * a * length)});
    return trapezoid(length, entry, exit, ceiling, a).duration_s;
  }

  void release(double exit) {
    const Pending s = window_items_.front();
    window_items_.erase(window_items_.begin());
    motion::TimedSegment t;
    if (s.length <= 0.0) {
      t.duration_s = t.velocity_limited_s = t.least_at_stops_s = t.least_s = s.fixed;
      exit = 0.0;
      ceiling_of_last_ = 0.0;
    } else {
      const double reach = std::sqrt(entry_ * entry_ + 2.0 * s.acceleration * s.length);
      exit = s.stop_after ? 0.0 : std::min(exit, reach);
      t = trapezoid(s.length, entry_, exit, s.ceiling, s.acceleration);
      const Pending* next = window_items_.empty() ? nullptr : &window_items_.front();
      const bool stop_at_end = s.stop_after || next == nullptr || next->after_stop;
      const double entry_cap = s.after_stop ? 0.0 : std::min(s.junction, ceiling_of_last_);
      const double exit_cap = stop_at_end ? 0.0 : std::min(next->junction, next->ceiling);
      t.velocity_limited_s = s.length / s.ceiling;
      t.least_at_stops_s = least(s.length, s.after_stop ? 0.0 : s.ceiling,
                                 stop_at_end ? 0.0 : s.ceiling, s.ceiling, s.acceleration);
      t.least_s = least(s.length, entry_cap, exit_cap, s.ceiling, s.acceleration);
      ceiling_of_last_ = stop_at_end ? 0.0 : s.ceiling;
    }
    t.id = s.id;
    entry_ = exit;
    out.push_back(t);
  }

  motion::TrajectoryLimits limits_;
  std::size_t window_;
  std::vector<Pending> window_items_;
  double entry_ = 0.0;
  double ceiling_of_last_ = 0.0;
  motion::JointVector last_{};
  bool have_last_ = false;
};

std::uint64_t bits(double x) {
  return std::bit_cast<std::uint64_t>(x);
}

// Random paths (smooth runs with small turns, sharp corners, tiny and zero joint steps,
// filament-only moves, stops, feed ceilings) under limits with joints that share a velocity
// or acceleration, all distinct ones, and zero jerk allowances, through windows of several
// sizes: every field of every timed segment as the plain computation gives it.
TEST(Trajectory, PlanMatchesThePlainComputationBitForBit) {
  std::mt19937_64 random(23);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const auto pick = [&](std::initializer_list<double> values) {
    return *(values.begin() + random() % values.size());
  };
  std::size_t limiting = 0, not_limiting = 0, flat_ramps = 0;
  for (int run = 0; run < 60; ++run) {
    motion::TrajectoryLimits limits;
    for (std::size_t j = 0; j < motion::kJointCount; ++j) {
      const bool shared = run % 3 != 2;
      limits.max_velocity[j] = shared ? pick({100.0, 90.0 * kDeg}) : 10.0 + 100.0 * unit(random);
      limits.max_acceleration[j] =
          shared ? pick({1500.0, 1350.0 * kDeg, 0.0}) : 100.0 + 2000.0 * unit(random);
      limits.max_jerk[j] = run % 5 == 4 ? 0.0 : pick({5.0, 4.5 * kDeg, 50.0});
    }
    const std::size_t window = pick({0.0, 1.0, 3.0, 256.0});
    std::vector<motion::TimedSegment> fast;
    motion::TrajectoryPlanner recorded(limits, window,
                                       [&](const motion::TimedSegment& s) { fast.push_back(s); });
    PlainTrajectory plain(limits, window);
    motion::JointVector heading = {1.0, 0.5, 0.1, 0.01, 0.02};
    for (std::size_t i = 0; i < 2000; ++i) {
      motion::PathSegment s;
      const double turn = random() % 10 == 0 ? 1.0 : 0.01;
      for (std::size_t j = 0; j < motion::kJointCount; ++j) {
        heading[j] += turn * (unit(random) - 0.5);
        const double size = pick({1.0, 1.0, 1.0, 1e-13, 0.0});
        s.delta[j] = size * heading[j] * pick({1.0, 0.1, 3.0});
      }
      s.tip_length_mm = random() % 4 == 0 ? 0.0 : 0.1 + 2.0 * unit(random);
      s.feed_mm_s = random() % 3 == 0 ? 0.0 : pick({25.0, 87.5, 1e4});
      s.fixed_duration_s = random() % 50 == 0 ? 0.1 : 0.0;
      s.stop_after = random() % 40 == 0;
      s.id = i;
      recorded.push(s);
      plain.push(s);
      if (random() % 500 == 0) {
        recorded.flush();
        plain.flush();
      }
    }
    recorded.flush();
    plain.flush();
    ASSERT_EQ(fast.size(), plain.out.size());
    for (std::size_t i = 0; i < fast.size(); ++i) {
      const motion::TimedSegment& a = fast[i];
      const motion::TimedSegment& b = plain.out[i];
      ASSERT_EQ(a.id, b.id);
      ASSERT_EQ(bits(a.duration_s), bits(b.duration_s)) << "run " << run << " segment " << i;
      ASSERT_EQ(bits(a.length), bits(b.length));
      ASSERT_EQ(bits(a.entry_speed), bits(b.entry_speed));
      ASSERT_EQ(bits(a.peak_speed), bits(b.peak_speed));
      ASSERT_EQ(bits(a.exit_speed), bits(b.exit_speed));
      ASSERT_EQ(bits(a.acceleration), bits(b.acceleration));
      ASSERT_EQ(bits(a.velocity_limited_s), bits(b.velocity_limited_s));
      ASSERT_EQ(bits(a.least_at_stops_s), bits(b.least_at_stops_s));
      ASSERT_EQ(bits(a.least_s), bits(b.least_s)) << "run " << run << " segment " << i;
    }
    limiting += plain.junctions_limiting;
    not_limiting += plain.junctions_not_limiting;
    flat_ramps += plain.flat_ramps;
  }
  // Junctions that limit and that cannot, and ramps of no height, were all exercised.
  EXPECT_GT(limiting, 1000u);
  EXPECT_GT(not_limiting, 1000u);
  EXPECT_GT(flat_ramps, 1000u);
}

// The trajectory's window and the timing's held moves: first in, first out across the bulk
// erases of the taken prefix, and the items left always one array in order.
TEST(FrontQueue, KeepsOrderAndContiguityAcrossCompaction) {
  motion::FrontQueue<int> queue;
  int next_in = 0, next_out = 0;
  for (int round = 0; round < 200; ++round) {
    for (int k = 0; k < round % 7 + 1; ++k) {
      if (k % 2 == 0) {
        queue.push_back(next_in++);
      } else {
        queue.emplace_back(next_in++);
      }
    }
    for (int k = 0; k < round % 5 + 1 && !queue.empty(); ++k) {
      ASSERT_EQ(queue.front(), next_out);
      queue.pop_front();
      ++next_out;
    }
    ASSERT_EQ(queue.size(), static_cast<std::size_t>(next_in - next_out));
    for (std::size_t k = 0; k < queue.size(); ++k) {
      ASSERT_EQ(queue[k], next_out + static_cast<int>(k));
      ASSERT_EQ(queue.data()[k], next_out + static_cast<int>(k));
    }
  }
  while (!queue.empty()) {
    ASSERT_EQ(queue.front(), next_out++);
    queue.pop_front();
  }
  EXPECT_EQ(next_out, next_in);
}

}  // namespace
}  // namespace trunnion
