// Between the planner and the G-code: the moves' durations from the trajectory planner
// (acceleration, junctions, lookahead), and optionally the trajectory sampled at a fixed step.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <ostream>
#include <vector>

#include "motion/trajectory.hpp"
#include "planner/plan.hpp"

namespace trunnion::planner {

class TrajectoryTiming final : public MoveSink {
 public:
  // Moves reach `downstream` in order, each with its timed duration, at most `window` moves
  // after they arrive.
  TrajectoryTiming(const profile::MachineProfile& profile, MoveSink& downstream,
                   std::size_t window = 256);

  // Writes "t_s,x_mm,y_mm,z_mm,tilt_deg,c_deg,e_mm,tip_speed_mm_s" every `step_s`.
  void sample_to(std::ostream& csv, double step_s);

  void layer_started(const Layer& layer) override;
  void move(const Move& move) override;
  void finish();  // the path ends at rest: everything pending is timed and passed on

  // Moves (and layer starts) held for the lookahead: at most about the window.
  std::size_t held() const { return held_.size(); }
  double total_time_s() const { return clock_s_; }
  double time_s(MoveKind kind) const { return time_by_kind_[static_cast<std::size_t>(kind)]; }

  // Lower bounds on the time of any plan of these moves within the same limits, summed from
  // the trajectory's per-segment bounds (motion::TimedSegment, docs/trajectory.md).
  struct Bounds {
    double velocity_limited_s = 0.0;  // acceleration free
    double least_at_stops_s = 0.0;    // + ramps from and to rest at the exact stops
    double least_s = 0.0;             // + junction caps and neighbours' ceilings
  };
  const Bounds& bounds() const { return bounds_; }
  const Bounds& bounds(MoveKind kind) const {
    return bounds_by_kind_[static_cast<std::size_t>(kind)];
  }

 private:
  void timed(const motion::TimedSegment& segment);
  void sample(const motion::JointPosition& start, const Move& move,
              const motion::TimedSegment& segment);

  const profile::MachineProfile& profile_;
  MoveSink& downstream_;
  motion::TrajectoryPlanner trajectory_;
  // Moves (and layer starts) waiting for their timing, in order; holding a move allocates
  // nothing once the queue has grown. A layer start's header waits in layer_starts_.
  enum class HeldKind : std::uint8_t { layer_start, untimed_move, timed_move };
  struct Held {
    // A constructor, not an aggregate: FrontQueue::emplace_back builds it in place with
    // parentheses, which clang 14 (the fuzz build's) does not allow for aggregates.
    Held(HeldKind kind_, const Move& move_, const motion::JointPosition& start_)
        : kind(kind_), move(move_), start(start_) {}
    HeldKind kind = HeldKind::untimed_move;
    Move move;
    motion::JointPosition start;
  };
  motion::FrontQueue<Held> held_;
  std::deque<Layer> layer_starts_;
  std::optional<motion::JointPosition> at_;
  std::size_t next_id_ = 0;
  double clock_s_ = 0.0;
  std::array<double, 5> time_by_kind_{};
  Bounds bounds_;
  std::array<Bounds, 5> bounds_by_kind_{};
  std::ostream* csv_ = nullptr;
  double step_s_ = 0.01;
  double next_sample_s_ = 0.0;
  double e_mm_ = 0.0;
};

}  // namespace trunnion::planner
