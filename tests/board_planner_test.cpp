// The simulated board's look-ahead (sim/board_planner): junction deviation, the stop
// planned after the last block, and a block's timing fixed when the stepper takes it.
#include "sim/board_planner.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace trunnion::sim {
namespace {

constexpr double kAccel = 1000.0;  // mm/s²
constexpr double kSpeed = 50.0;    // mm/s

BoardPlanner::Move line(double dx, double dy) {
  BoardPlanner::Move m;
  m.length = std::hypot(dx, dy);
  m.nominal_speed = kSpeed;
  m.acceleration = kAccel;
  m.delta = {dx, dy, 0, 0, 0, 0};
  return m;
}

// Runs every block pushed at t = 0 to the end; returns when the last one finished.
double run_to_end(BoardPlanner& planner) {
  double t = 0.0;
  while (auto next = planner.next_event()) {
    t = *next;
    planner.advance(t);
  }
  return t;
}

TEST(BoardPlanner, BlockTimesAreTheTrapezoidsClosedForm) {
  // Rest to rest with a cruise: two ramps of v/a and the rest at v.
  EXPECT_NEAR(BoardPlanner::block_seconds(10.0, 0, 0, kSpeed, kAccel),
              2 * kSpeed / kAccel + (10.0 - kSpeed * kSpeed / kAccel) / kSpeed, 1e-12);
  // Entering and leaving at cruise speed: just the length at it.
  EXPECT_NEAR(BoardPlanner::block_seconds(10.0, kSpeed, kSpeed, kSpeed, kAccel), 10.0 / kSpeed,
              1e-12);
  // Too short to cruise from rest: a triangle.
  EXPECT_NEAR(BoardPlanner::block_seconds(1.0, 0, 0, kSpeed, kAccel), 2 * std::sqrt(1.0 / kAccel),
              1e-12);
}

TEST(BoardPlanner, CollinearBlocksRunThroughAtFullSpeed) {
  BoardPlanner planner(0.013, 0.1);
  for (int i = 0; i < 10; ++i) planner.push(line(1.0, 0.0), 0.0);
  // As one 10 mm move from rest to rest, after the first-move delay.
  EXPECT_NEAR(run_to_end(planner), 0.1 + BoardPlanner::block_seconds(10.0, 0, 0, kSpeed, kAccel),
              1e-9);
}

TEST(BoardPlanner, ACornerSlowsToItsJunctionSpeed) {
  BoardPlanner square(0.013, 0.0), reversal(0.013, 0.0), straight(0.013, 0.0);
  square.push(line(10, 0), 0.0);
  square.push(line(0, 10), 0.0);
  reversal.push(line(10, 0), 0.0);
  reversal.push(line(-10, 0), 0.0);
  straight.push(line(10, 0), 0.0);
  straight.push(line(10, 0), 0.0);
  const double t_square = run_to_end(square), t_reversal = run_to_end(reversal),
               t_straight = run_to_end(straight);
  // 90°: sin(θ/2) = √½, v² = a·δ·sin/(1 − sin).
  const double s = std::sqrt(0.5);
  const double v = std::sqrt(kAccel * 0.013 * s / (1 - s));
  EXPECT_NEAR(t_square, 2 * BoardPlanner::block_seconds(10, 0, v, kSpeed, kAccel), 1e-9);
  EXPECT_NEAR(t_reversal, 2 * BoardPlanner::block_seconds(10, 0, 0, kSpeed, kAccel), 1e-9);
  EXPECT_LT(t_straight, t_square);
  EXPECT_LT(t_square, t_reversal);
}

TEST(BoardPlanner, ABlockTakenUpBeforeTheNextArrivedPlansToStop) {
  // The next block comes while the first already runs: the first was fixed to stop, so the
  // second starts from rest when the first ends, as a board whose host is late.
  BoardPlanner late(0.013, 0.0);
  late.push(line(10, 0), 0.0);
  late.advance(0.0);  // the stepper takes it up
  late.push(line(10, 0), 0.01);
  EXPECT_NEAR(run_to_end(late), 2 * BoardPlanner::block_seconds(10, 0, 0, kSpeed, kAccel), 1e-9);
}

TEST(BoardPlanner, AFixedDurationBlockStartsAndEndsAtRest) {
  BoardPlanner planner(0.013, 0.0);
  BoardPlanner::Move g93;
  g93.duration = 0.5;
  planner.push(line(10, 0), 0.0);
  planner.push(g93, 0.0);
  planner.push(line(10, 0), 0.0);
  EXPECT_NEAR(run_to_end(planner), 0.5 + 2 * BoardPlanner::block_seconds(10, 0, 0, kSpeed, kAccel),
              1e-9);
}

}  // namespace
}  // namespace trunnion::sim
