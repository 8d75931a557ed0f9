#include "planner/timing.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

#include "motion/units.hpp"

namespace trunnion::planner {
using motion::kRadiansPerDegree;
namespace {

motion::JointVector joints_of(const motion::JointPosition& j) {
  return {j.linear_mm.x(), j.linear_mm.y(), j.linear_mm.z(), j.tilt_rad, j.c_rad};
}

}  // namespace

TrajectoryTiming::TrajectoryTiming(const profile::MachineProfile& profile, MoveSink& downstream,
                                   std::size_t window)
    : profile_(profile),
      downstream_(downstream),
      trajectory_(motion::trajectory_limits(profile.limits), window,
                  [this](const motion::TimedSegment& s) { timed(s); }) {}

void TrajectoryTiming::sample_to(std::ostream& csv, double step_s) {
  csv_ = &csv;
  step_s_ = step_s;
  csv << "t_s,x_mm,y_mm,z_mm,tilt_deg,c_deg,e_mm,tip_speed_mm_s\n";
}

void TrajectoryTiming::layer_started(const Layer& layer) {
  Layer header;
  header.name = layer.name;
  header.file = layer.file;
  header.index = layer.index;
  header.tool = layer.tool;
  header.source_layer = layer.source_layer;
  header.source_piece = layer.source_piece;
  header.repaired_normals = layer.repaired_normals;
  header.flipped_normals = layer.flipped_normals;
  if (held_.empty()) {
    downstream_.layer_started(header);
    return;
  }
  layer_starts_.push_back(std::move(header));
  held_.push_back(Held{HeldKind::layer_start, Move{}, motion::JointPosition{}});
}

void TrajectoryTiming::move(const Move& m) {
  if (m.kind == MoveKind::tool_change || !at_) {
    // Nothing to time: a tool change, or the first move, from an unknown position.
    const motion::JointPosition start = at_.value_or(m.end);
    if (m.kind != MoveKind::tool_change) at_ = m.end;
    if (held_.empty()) {
      downstream_.move(m);
      clock_s_ += m.duration_s;
    } else {
      held_.emplace_back(HeldKind::untimed_move, m, start);
    }
    if (m.kind == MoveKind::tool_change) {
      // An exact stop: time everything before it.
      trajectory_.flush();
    }
    return;
  }
  motion::PathSegment segment;
  const motion::JointVector from = joints_of(*at_), to = joints_of(m.end);
  for (std::size_t j = 0; j < motion::kJointCount; ++j) segment.delta[j] = to[j] - from[j];
  if (profile_.geometry.type == motion::KinematicsType::cartesian) {
    segment.delta[3] = segment.delta[4] = 0.0;
  }
  const bool filament_only = m.kind == MoveKind::retract || m.kind == MoveKind::prime;
  segment.fixed_duration_s = filament_only ? m.duration_s : 0.0;
  segment.tip_length_mm =
      m.kind == MoveKind::print ? m.tip_length_mm : (m.end.linear_mm - at_->linear_mm).norm();
  segment.feed_mm_s = m.feed_mm_s;
  // Travel legs (up, over, down) meet at right angles: stop between them.
  segment.stop_after = m.kind == MoveKind::travel;
  segment.id = next_id_++;
  held_.emplace_back(HeldKind::timed_move, m, *at_);
  at_ = m.end;
  trajectory_.push(segment);
}

void TrajectoryTiming::timed(const motion::TimedSegment& segment) {
  // Pass on everything up to and including the move this timing belongs to.
  while (!held_.empty()) {
    Held& h = held_.front();
    if (h.kind == HeldKind::layer_start) {
      const Layer header = std::move(layer_starts_.front());
      layer_starts_.pop_front();
      held_.pop_front();
      downstream_.layer_started(header);
      continue;
    }
    if (h.kind == HeldKind::untimed_move) {
      downstream_.move(h.move);
      held_.pop_front();
      continue;
    }
    Move& m = h.move;
    m.duration_s = segment.duration_s;
    m.peak_over_mean_speed = segment.length > 0.0 && segment.duration_s > 0.0
                                 ? segment.peak_speed * segment.duration_s / segment.length
                                 : 1.0;
    // Only with a CSV: without one the call did nothing but add up the filament.
    if (csv_ != nullptr) sample(h.start, m, segment);
    e_mm_ += m.extrusion_mm;  // the filament fed before the next move, for the samples
    time_by_kind_[static_cast<std::size_t>(m.kind)] += m.duration_s;
    for (Bounds* b : {&bounds_, &bounds_by_kind_[static_cast<std::size_t>(m.kind)]}) {
      b->velocity_limited_s += segment.velocity_limited_s;
      b->least_at_stops_s += segment.least_at_stops_s;
      b->least_s += segment.least_s;
    }
    clock_s_ += m.duration_s;
    downstream_.move(m);
    held_.pop_front();
    break;
  }
}

void TrajectoryTiming::sample(const motion::JointPosition& start, const Move& m,
                              const motion::TimedSegment& segment) {
  const double begin = clock_s_;
  const double end = clock_s_ + segment.duration_s;
  const motion::JointVector a = joints_of(start), b = joints_of(m.end);
  // Tip speed = w times the tip length per unit of λ.
  const double tip_per_length =
      m.kind == MoveKind::print && segment.length > 0.0 ? m.tip_length_mm / segment.length : 0.0;
  for (; next_sample_s_ < end; next_sample_s_ += step_s_) {
    const double t = next_sample_s_ - begin;
    const double f = motion::fraction_at(segment, t);
    motion::JointVector q{};
    for (std::size_t j = 0; j < motion::kJointCount; ++j) q[j] = a[j] + f * (b[j] - a[j]);
    *csv_ << fmt::format("{:.4f},{:.4f},{:.4f},{:.4f},{:.5f},{:.5f},{:.5f},{:.4f}\n",
                         next_sample_s_, q[0], q[1], q[2], q[3] / kRadiansPerDegree,
                         q[4] / kRadiansPerDegree, e_mm_ + f * m.extrusion_mm,
                         motion::speed_at(segment, t) * tip_per_length);
  }
}

void TrajectoryTiming::finish() {
  trajectory_.flush();
  while (!held_.empty()) {
    const Held& h = held_.front();
    if (h.kind == HeldKind::layer_start) {
      const Layer header = std::move(layer_starts_.front());
      layer_starts_.pop_front();
      held_.pop_front();
      downstream_.layer_started(header);
    } else {
      downstream_.move(h.move);
      held_.pop_front();
    }
  }
}

}  // namespace trunnion::planner
