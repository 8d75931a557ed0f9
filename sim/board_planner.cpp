#include "sim/board_planner.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace trunnion::sim {
namespace {

// The speed at which a move may enter the next: grbl's and Marlin's junction deviation
// (planner.cpp: the centripetal acceleration on a circle of the deviation's radius).
double junction_speed(const std::array<double, 6>& before, const std::array<double, 6>& after,
                      double acceleration, double deviation) {
  double a = 0.0, b = 0.0, dot = 0.0;
  for (std::size_t k = 0; k < before.size(); ++k) {
    a += before[k] * before[k];
    b += after[k] * after[k];
    dot += before[k] * after[k];
  }
  if (a <= 0.0 || b <= 0.0) return 0.0;
  const double cos_theta = -dot / std::sqrt(a * b);  // theta: the angle between the directions
  if (cos_theta > 0.999999) return 0.0;              // a reversal
  if (cos_theta < -0.999999) return std::numeric_limits<double>::infinity();  // straight on
  const double sin_half = std::sqrt(0.5 * (1.0 - cos_theta));
  return std::sqrt(acceleration * deviation * sin_half / (1.0 - sin_half));
}

}  // namespace

Seconds BoardPlanner::block_seconds(double length, double entry, double exit, double nominal,
                                    double acceleration) {
  nominal = std::max({nominal, entry, exit});
  const double accelerating = (nominal * nominal - entry * entry) / (2.0 * acceleration);
  const double braking = (nominal * nominal - exit * exit) / (2.0 * acceleration);
  if (accelerating + braking <= length) {
    return (nominal - entry) / acceleration + (nominal - exit) / acceleration +
           (length - accelerating - braking) / nominal;
  }
  // No cruise: up to the peak and straight down again.
  const double peak =
      std::sqrt(std::max((2.0 * acceleration * length + entry * entry + exit * exit) / 2.0,
                         std::max(entry, exit) * std::max(entry, exit)));
  return (peak - entry) / acceleration + (peak - exit) / acceleration;
}

void BoardPlanner::push(const Move& move, Seconds now) {
  Block block{move};
  if (!move.duration && !blocks_.empty()) {
    const Block& before = blocks_.back();
    if (!before.move.duration && before.move.units == move.units) {
      block.max_entry = std::min(
          {junction_speed(before.move.delta, move.delta, move.acceleration, junction_deviation_),
           before.move.nominal_speed, move.nominal_speed});
    }
  }
  // Into an empty buffer the block waits a moment for others to plan with.
  if (blocks_.empty()) block.start = now + first_move_delay_;
  blocks_.push_back(block);
  replan();
}

void BoardPlanner::replan() {
  std::size_t first = 0;  // the first block whose entry may still change
  while (first < blocks_.size() && blocks_[first].started) ++first;
  if (first == blocks_.size()) return;
  // Reverse pass: the buffer must be able to stop after its last block.
  double next_entry = 0.0;
  for (std::size_t i = blocks_.size(); i-- > first;) {
    Block& b = blocks_[i];
    if (b.move.duration) {
      b.entry = 0.0;
    } else {
      b.entry = std::min(b.max_entry, std::sqrt(next_entry * next_entry +
                                                2.0 * b.move.acceleration * b.move.length));
    }
    next_entry = b.entry;
  }
  // The first free block enters at the executing block's fixed exit (or from rest).
  blocks_[first].entry = first > 0 ? blocks_[first - 1].exit : 0.0;
  // Forward pass: no block enters faster than the one before can reach.
  for (std::size_t i = first + 1; i < blocks_.size(); ++i) {
    const Block& before = blocks_[i - 1];
    const double reachable = before.move.duration
                                 ? 0.0
                                 : std::sqrt(before.entry * before.entry +
                                             2.0 * before.move.acceleration * before.move.length);
    blocks_[i].entry = std::min(blocks_[i].entry, reachable);
  }
}

void BoardPlanner::start_front(Seconds at) {
  Block& b = blocks_.front();
  b.started = true;
  b.start = at;
  if (b.move.duration) {
    b.exit = 0.0;
    b.end = at + *b.move.duration;
    return;
  }
  b.exit = blocks_.size() > 1 ? blocks_[1].entry : 0.0;
  b.end =
      at + block_seconds(b.move.length, b.entry, b.exit, b.move.nominal_speed, b.move.acceleration);
}

void BoardPlanner::advance(Seconds now) {
  while (!blocks_.empty()) {
    Block& front = blocks_.front();
    if (!front.started) {
      if (front.start > now) return;
      start_front(front.start);
      replan();
      continue;
    }
    if (front.end > now) return;
    const Seconds end = front.end;
    blocks_.pop_front();
    // The stepper goes straight on to the next block.
    if (!blocks_.empty()) {
      start_front(end);
      replan();
    }
  }
}

std::optional<Seconds> BoardPlanner::next_event() const {
  if (blocks_.empty()) return std::nullopt;
  const Block& front = blocks_.front();
  return front.started ? front.end : front.start;
}

double trapezoid_seconds(double length, double speed, double acceleration) {
  if (length <= 0.0 || speed <= 0.0) return 0.0;
  return BoardPlanner::block_seconds(length, 0.0, 0.0, speed, acceleration);
}

}  // namespace trunnion::sim
