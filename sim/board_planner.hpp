// The simulated board's own motion planner: the look-ahead a Marlin or grbl firmware runs over
// its block buffer. It is written apart from motion/ on purpose: the host's trajectory is
// checked against an independent model of what the board does with the G-code.
//
// Each block is a trapezoid at the block's acceleration up to its nominal speed. Junction
// speeds follow Marlin's and grbl's junction deviation; the buffer is planned to stop after
// its last block (reverse pass), then limited by what each block can reach (forward pass).
// A block's timing is fixed when the "stepper" takes it up: entry = the previous exit, exit =
// the next block's planned entry, or a stop when no next block has arrived, which is how a
// host that streams too slowly makes the board slow down.
#pragma once

#include <array>
#include <cstddef>
#include <deque>
#include <optional>

namespace trunnion::sim {

using Seconds = double;

class BoardPlanner {
 public:
  // What a move asks of the planner, in the units its feed rule measures (mm, or degrees for
  // rotary-only moves): a junction joins only blocks measured in the same units.
  struct Move {
    double length = 0.0;              // > 0
    double nominal_speed = 0.0;       // units/s, > 0
    double acceleration = 0.0;        // units/s², > 0
    std::array<double, 6> delta{};    // per axis (X Y Z tilt C E), for the junction angle
    int units = 0;                    // which length the feed rule measured
    std::optional<Seconds> duration;  // fixed (G93, homing): no look-ahead, starts and ends at rest
  };

  // junction_deviation_mm: Marlin's JUNCTION_DEVIATION_MM (0.013 by default), grbl's $11.
  // first_move_delay_s: Marlin's BLOCK_DELAY_FOR_1ST_MOVE (100 ms), how long a block into an
  // empty buffer waits for others so the first move is planned with look-ahead.
  explicit BoardPlanner(double junction_deviation_mm = 0.013, double first_move_delay_s = 0.1)
      : junction_deviation_(junction_deviation_mm), first_move_delay_(first_move_delay_s) {}

  void push(const Move& move, Seconds now);
  // Finishes the blocks that ended by `now` and starts the ones whose time came.
  void advance(Seconds now);
  // When something next happens: the executing block's end, or a waiting block's start.
  std::optional<Seconds> next_event() const;
  std::size_t size() const { return blocks_.size(); }
  bool empty() const { return blocks_.empty(); }
  void clear() { blocks_.clear(); }
  // The time of a block of `length` from `entry` to `exit` speed, cruising at most at `nominal`
  // (public for the tests: the closed form every block's duration comes from).
  static Seconds block_seconds(double length, double entry, double exit, double nominal,
                               double acceleration);

 private:
  struct Block {
    Move move;
    double max_entry = 0.0;  // junction and nominal speeds allow
    double entry = 0.0;      // planned
    bool started = false;
    Seconds start = 0.0, end = 0.0;
    double exit = 0.0;  // fixed when started
  };
  void replan();
  void start_front(Seconds at);

  double junction_deviation_;
  double first_move_delay_;
  std::deque<Block> blocks_;
};

// A trapezoid from rest to rest: the board's own acceleration, the feed as cruise speed.
double trapezoid_seconds(double length, double speed, double acceleration);

}  // namespace trunnion::sim
