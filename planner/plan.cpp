#include "planner/plan.hpp"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <numbers>

#include "motion/rounding.hpp"
#include "motion/units.hpp"
#include "planner/rotary_path.hpp"

namespace trunnion::planner {
using motion::kRadiansPerDegree;
namespace {

using Eigen::Vector3d;
using motion::Joint;
using motion::JointPosition;

constexpr int kMaxSubdivisionDepth = 24;

// Squared distances from points to the segment a-b, its direction and squared length computed
// once for them all. Squared: norm() is the square root of squaredNorm(), and a correctly
// rounded square root never decreases, so the largest distance of several is the root of the
// largest square, bit for bit (one root instead of one each).
class SegmentDistance {
 public:
  SegmentDistance(const Vector3d& a, const Vector3d& b)
      : a_(a), ab_(b - a), length2_(ab_.squaredNorm()) {}
  double squared_to(const Vector3d& p) const {
    const double t = length2_ > 0.0 ? std::clamp((p - a_).dot(ab_) / length2_, 0.0, 1.0) : 0.0;
    return (p - (a_ + t * ab_)).squaredNorm();
  }

 private:
  Vector3d a_, ab_;
  double length2_;
};

JointPosition lerp(const JointPosition& a, const JointPosition& b, double s) {
  return {a.linear_mm + s * (b.linear_mm - a.linear_mm), a.tilt_rad + s * (b.tilt_rad - a.tilt_rad),
          a.c_rad + s * (b.c_rad - a.c_rad)};
}

constexpr std::uint64_t kGridField = 0x1FFFFF;  // a column key's 21 bits of x and of y

// The cell holding coordinate v on a grid of 1 / inverse_cell.
std::int64_t grid_cell(double v, double inverse_cell) {
  return motion::floor_to_int(v * inverse_cell);
}

// A cell as a key field. Fields wrap at 2^21 cells, so far points may share a column with near
// ones; a search that measures every point of the columns it visits only meets more points.
std::uint64_t grid_field(std::int64_t cell) {
  return static_cast<std::uint64_t>(cell + (std::int64_t{1} << 20)) & kGridField;
}

// Where a key's probe sequence starts in a table of `mask` + 1 (a power of two, at least 2)
// slots: the product's top bits (Fibonacci hashing). Its bits from 32 up, as before, ignored a
// column key's x field in tables under 1024 slots, so every column of a row shared a cluster.
std::size_t run_slot(std::uint64_t key, std::size_t mask) {
  return static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >>
                                  std::countl_zero(static_cast<std::uint64_t>(mask)));
}

const profile::Extruder& extruder_of(const profile::MachineProfile& p, Tool tool) {
  return tool == Tool::support && p.support_extruder ? *p.support_extruder : p.model_extruder;
}

}  // namespace

void DeviationHistogram::add(double deviation_rad) {
  const double degrees = deviation_rad / kRadiansPerDegree;
  const auto bin = static_cast<std::size_t>(std::clamp(degrees * 100.0, 0.0, 4500.0));
  ++bins_[bin];
  ++count_;
  max_ = std::max(max_, deviation_rad);
}

namespace {

constexpr std::size_t kLastDeviationBin = 4500;

// Bin k's lower edge's cosine: cos(k hundredths of a degree).
const std::array<double, kLastDeviationBin + 1>& deviation_edge_cosines() {
  static const std::array<double, kLastDeviationBin + 1> cosines = [] {
    std::array<double, kLastDeviationBin + 1> c{};
    for (std::size_t k = 0; k <= kLastDeviationBin; ++k) {
      c[k] = std::cos(static_cast<double>(k) / 100.0 * kRadiansPerDegree);
    }
    return c;
  }();
  return cosines;
}

}  // namespace

void DeviationHistogram::add_cosine(double cos_deviation) {
  // Why the bin is add()'s: cos is 1-Lipschitz, so a cosine 1e-12 below an edge's (itself
  // within 2e-16 of the exact cosine of the edge angle E, which is within 3e-16 relative of k
  // hundredths of a degree) is an angle at least 0.99e-12 rad past E, and acos (error under an
  // ulp, 4.5e-16 rad) and add()'s division and product (relative 2.3e-16) keep it past k by
  // ~5.6e-9 of a bin; likewise 1e-12 above the next edge's cosine keeps it below k + 1.
  constexpr double kEdgeGuard = 1e-12;
  // And the maximum: a cosine 1e-14 above one whose angle was taken is an angle smaller by
  // 1e-14 rad, more than two ulps of acos', so its computed angle is below that one's, which
  // max_ already holds: only cosines within 1e-14 of the least so far can raise it.
  constexpr double kMaximumGuard = 1e-14;
  const std::array<double, kLastDeviationBin + 1>& edge = deviation_edge_cosines();
  const double x = cos_deviation;
  // The bin guessed from acos(1 - u)'s series, sqrt(2u)(1 + u/12 + 3u²/160 + 5u³/896 +
  // 35u⁴/18432) (under 2e-6 relative up to 45°), then proven by the edges or left to the angle.
  std::size_t bin = kLastDeviationBin;
  if (x > edge[kLastDeviationBin]) {
    const double u = 1.0 - x;
    const double series =
        1.0 + u * (1.0 / 12.0 + u * (3.0 / 160.0 + u * (5.0 / 896.0 + u * (35.0 / 18432.0))));
    constexpr double kHundredthsPerRadian = 100.0 / kRadiansPerDegree;
    const double hundredths = std::sqrt(2.0 * u) * series * kHundredthsPerRadian;
    bin = static_cast<std::size_t>(std::min(hundredths, static_cast<double>(kLastDeviationBin)));
  }
  const bool past_lower = bin == 0 || x <= edge[bin] - kEdgeGuard;
  const bool before_upper = bin == kLastDeviationBin || x > edge[bin + 1] + kEdgeGuard;
  // NaN fails every comparison: add() has it.
  if (!(past_lower && before_upper && x > least_cosine_ + kMaximumGuard)) {
    least_cosine_ = std::min(least_cosine_, x);
    add(std::acos(x));
    return;
  }
  ++bins_[bin];
  ++count_;
}

std::uint64_t DeviationHistogram::count_between(double lo_deg, double hi_deg) const {
  std::uint64_t total = 0;
  for (std::size_t bin = 0; bin < bins_.size(); ++bin) {
    const double from = static_cast<double>(bin) / 100.0;
    if (from >= lo_deg && from < hi_deg) total += bins_[bin];
  }
  return total;
}

double DeviationHistogram::percentile(double fraction) const {
  if (count_ == 0) return 0.0;
  const auto rank = static_cast<std::uint64_t>(std::ceil(fraction * static_cast<double>(count_)));
  std::uint64_t seen = 0;
  for (std::size_t bin = 0; bin < bins_.size(); ++bin) {
    seen += bins_[bin];
    if (seen >= rank)
      return std::min(max_, (static_cast<double>(bin) + 1.0) / 100.0 * kRadiansPerDegree);
  }
  return max_;
}

Planner::Planner(const profile::MachineProfile& profile, MoveSink& sink)
    : profile_(profile), sink_(sink) {
  previous_layer_.cell = std::max(profile.layers.max_mm, 0.1);
  previous_layer_.inverse_cell = 1.0 / previous_layer_.cell;
}

// Joints that put the active tool's tip on `tip_mm`: the support nozzle sits at its offset
// from the model nozzle, so the carriage goes the other way (machine frame).
JointPosition Planner::tip_joints(const Vector3d& tip_mm,
                                  const motion::RotaryAngles& rotary) const {
  Vector3d linear = motion::linear_joints_for_tip(profile_.geometry, tip_mm, rotary);
  if (tool_ == Tool::support && profile_.support_extruder)
    linear -= profile_.support_extruder->offset_mm;
  return {linear, rotary.tilt_rad, rotary.c_rad};
}

// Where the active tool's tip is, part frame: tip_joints() undone.
Vector3d Planner::tool_tip(const Vector3d& linear_mm, const motion::RotaryAngles& rotary) const {
  Vector3d model_nozzle = linear_mm;
  if (tool_ == Tool::support && profile_.support_extruder) {
    model_nozzle += profile_.support_extruder->offset_mm;
  }
  return motion::forward_tip(profile_.geometry, model_nozzle, rotary);
}

void Planner::emit(Move move) {
  if (move.kind == MoveKind::print) move.feed_mm_s = feed_;
  if (move.kind == MoveKind::travel) move.feed_mm_s = profile_.feeds.travel_mm_s;
  move.source_line = current_line_;
  move.deviation_rad = current_deviation_rad_;
  move.singular = move.kind == MoveKind::print && current_singular_;
  if (move.kind == MoveKind::travel && pending_break_) {
    move.after_break = true;
    pending_break_ = false;
  }
  if (move.kind != MoveKind::tool_change) {
    if (at_) {
      stats_.tilt_travel_rad += std::abs(move.end.tilt_rad - at_->tilt_rad);
      stats_.c_travel_rad += std::abs(move.end.c_rad - at_->c_rad);
    }
    at_ = move.end;
    check_soft_limits(move.end);
  }
  stats_.time_s[static_cast<std::size_t>(move.kind)] += move.duration_s;
  stats_.estimated_time_s += move.duration_s;
  stats_.filament_mm[static_cast<std::size_t>(move.tool)] += move.extrusion_mm;
  ++stats_.moves;
  if (move.kind == MoveKind::print) ++stats_.print_moves;
  sink_.move(move);
}

// Every move's end inside the soft limits; joints interpolate linearly, so the whole move is.
bool Planner::inside_soft_limits(const JointPosition& j) const {
  const auto& l = profile_.limits;
  const bool rotary_inside = profile_.geometry.type == motion::KinematicsType::cartesian ||
                             (l[Joint::tilt].contains(j.tilt_rad) && l[Joint::c].contains(j.c_rad));
  return rotary_inside && l[Joint::x].contains(j.linear_mm.x()) &&
         l[Joint::y].contains(j.linear_mm.y()) && l[Joint::z].contains(j.linear_mm.z());
}

void Planner::check_soft_limits(const JointPosition& j) {
  // Nearly every move is inside: five comparisons decide it, without building the list below
  // (contains() is the same test).
  if (inside_soft_limits(j)) return;
  const auto& l = profile_.limits;
  const std::array<std::pair<Joint, double>, 5> values = {{{Joint::x, j.linear_mm.x()},
                                                           {Joint::y, j.linear_mm.y()},
                                                           {Joint::z, j.linear_mm.z()},
                                                           {Joint::tilt, j.tilt_rad},
                                                           {Joint::c, j.c_rad}}};
  const bool rotary = profile_.geometry.type != motion::KinematicsType::cartesian;
  for (const auto& [joint, value] : values) {
    if (!rotary && (joint == Joint::tilt || joint == Joint::c)) continue;
    const motion::JointLimits& limit = l[joint];
    if (limit.contains(value)) continue;
    ++stats_.limit_violations;
    if (current_line_ != limit_reported_line_ || current_file_ != limit_reported_file_) {
      limit_reported_file_ = current_file_;
      limit_reported_line_ = current_line_;
      limit_reported_joints_ = 0;
    }
    const unsigned joint_bit = 1u << static_cast<unsigned>(joint);
    if ((limit_reported_joints_ & joint_bit) == 0 && limit_errors_.size() < 20) {
      limit_reported_joints_ |= joint_bit;
      const bool angle = joint == Joint::tilt || joint == Joint::c;
      const double shown = angle ? value / kRadiansPerDegree : value;
      const char* names[] = {"X", "Y", "Z", "tilt", "C"};
      limit_errors_.push_back(
          {current_file_, current_line_, 0,
           fmt::format(
               "the move to this waypoint takes {} to {:.3f} {}, outside its soft limits "
               "[{:.3f}, {:.3f}]; expected a placement (part_origin, --translate) that fits",
               names[static_cast<std::size_t>(joint)], shown, angle ? "deg" : "mm",
               angle ? limit.min / kRadiansPerDegree : limit.min,
               angle ? limit.max / kRadiansPerDegree : limit.max)});
    }
  }
}

double Planner::joint_time(const JointPosition& a, const JointPosition& b) const {
  const auto& l = profile_.limits;
  double t = 0.0;
  for (int k = 0; k < 3; ++k) {
    t = std::max(t, std::abs(b.linear_mm[k] - a.linear_mm[k]) /
                        l.joint[static_cast<std::size_t>(k)].max_velocity);
  }
  if (profile_.geometry.type != motion::KinematicsType::cartesian) {
    t = std::max(t, std::abs(b.tilt_rad - a.tilt_rad) / l[Joint::tilt].max_velocity);
    t = std::max(t, std::abs(b.c_rad - a.c_rad) / l[Joint::c].max_velocity);
  }
  return t;
}

// Any printed point, under any rotation of the table, stays within printed radius plus the
// C-to-tilt axis distance of the tilt axis point: above that the nozzle can rotate freely.
double Planner::safe_height_mm() const {
  const auto& g = profile_.geometry;
  const double clearance = profile_.planning.travel_clearance_mm;
  double height = 0.0;
  if (g.type == motion::KinematicsType::table_table) {
    const double arm = (g.c_axis_point_mm - g.tilt_axis_point_mm).norm();
    // The largest norm is the root of the largest square (the root never decreases).
    height = g.tilt_axis_point_mm.z() + std::sqrt(printed_radius2_mm2_) + arm + clearance;
  } else {
    height = printed_top_mm_ + clearance;
  }
  return std::clamp(height, profile_.limits[Joint::z].min, profile_.limits[Joint::z].max);
}

void Planner::retract() {
  if (!at_ || retracted_) return;
  const profile::Extruder& extruder = extruder_of(profile_, tool_);
  emit(Move{MoveKind::retract, tool_, *at_, -extruder.retract_length_mm, 0.0,
            extruder.retract_length_mm / extruder.retract_speed_mm_s, layer_});
  retracted_ = true;
}

// Straight up to the safe height, nothing else moving. From an unknown position (the first
// move of a job) there is nothing to lift from.
void Planner::lift_clear() {
  if (!at_ || at_->linear_mm.z() >= safe_height_mm()) return;
  JointPosition up = *at_;
  up.linear_mm.z() = safe_height_mm();
  emit(Move{MoveKind::travel, tool_, up, 0.0, 0.0, travel_time(*at_, up), layer_});
}

double Planner::travel_time(const JointPosition& a, const JointPosition& b) const {
  return std::max((b.linear_mm - a.linear_mm).norm() / profile_.feeds.travel_mm_s,
                  joint_time(a, b));
}

void Planner::travel_to(const Pose& target) {
  ++stats_.travels;
  retract();
  lift_clear();
  const double safe_z = safe_height_mm();
  // Over: rotaries and XY at the safe height (the first move of a job names everything).
  JointPosition over = target.joints;
  over.linear_mm.z() = std::max(target.joints.linear_mm.z(), safe_z);
  emit(Move{MoveKind::travel, tool_, over, 0.0, 0.0, at_ ? travel_time(*at_, over) : 0.0, layer_});
  // Down onto the start of the section, then prime.
  emit(Move{MoveKind::travel, tool_, target.joints, 0.0, 0.0, travel_time(over, target.joints),
            layer_});
  const profile::Extruder& extruder = extruder_of(profile_, tool_);
  emit(Move{MoveKind::prime, tool_, target.joints, extruder.prime_length_mm, 0.0,
            extruder.prime_length_mm / extruder.retract_speed_mm_s, layer_});
  retracted_ = false;
}

void Planner::print_segment(const Pose& from, const Pose& to, double extrusion_per_mm, double feed,
                            std::uint32_t layer, int depth) {
  const JointPosition& a = from.joints;
  const JointPosition& b = to.joints;
  const double tolerance = profile_.planning.tip_tolerance_mm;
  if (!move_tip_errors_ && profile_.geometry.type == motion::KinematicsType::table_table) {
    const Vector3d offset = tool_ == Tool::support && profile_.support_extruder
                                ? profile_.support_extruder->offset_mm
                                : Vector3d::Zero();
    // The samples' worst is at most the bound: the exact tip's straying from the chord of
    // the exact ends, plus the rounding (the ends' round trip through tip_joints, the samples'
    // sines, the distance: each about 1e-13 mm at this machine's sizes, the slack is 1e-9).
    // Then it would not subdivide (that needs more than 0.8 of the tolerance) nor raise the
    // job's maximum: nothing it decides or records depends on the samples.
    constexpr double kRoundingSlackMm = 1e-9;
    const double bound = motion::table_table_chord_error_bound(
                             profile_.geometry, a.linear_mm + offset, b.linear_mm + offset,
                             b.tilt_rad - a.tilt_rad, b.c_rad - a.c_rad) +
                         kRoundingSlackMm;
    if (bound <= 0.8 * tolerance && bound <= stats_.max_tip_error_mm) {
      emit_print(from, to, extrusion_per_mm, feed, layer, std::numeric_limits<double>::quiet_NaN());
      return;
    }
  }
  // The board interpolates joints linearly; check the tip against the part-frame segment. The
  // samples' sines follow from the start's by adding a quarter of the move's turn (a few ulp
  // from std::sin's, motion::add_angles): one sine and cosine a joint instead of three.
  const motion::RotaryAngles quarter =
      motion::RotaryAngles::of(0.25 * (b.tilt_rad - a.tilt_rad), 0.25 * (b.c_rad - a.c_rad));
  motion::RotaryAngles sample = from.rotary;
  const SegmentDistance chord(from.tip_mm, to.tip_mm);
  double worst2 = 0.0;
  for (double s : {0.25, 0.5, 0.75}) {
    sample = motion::add_angles(sample, quarter);
    const Vector3d tip = tool_tip(a.linear_mm + s * (b.linear_mm - a.linear_mm), sample);
    worst2 = std::max(worst2, chord.squared_to(tip));
  }
  const double worst = std::sqrt(worst2);
  // A segment that leaves the soft limits fails the plan whatever its steps: past a depth no
  // real move needs, it is not split further (a waypoint at 1e30 mm would be 2^24 steps).
  constexpr int kDeepSubdivision = 12;
  const bool hopeless =
      depth >= kDeepSubdivision && !(inside_soft_limits(a) && inside_soft_limits(b));
  if (worst > 0.8 * tolerance && depth < kMaxSubdivisionDepth && !hopeless) {
    Pose middle;
    middle.tip_mm = 0.5 * (from.tip_mm + to.tip_mm);
    const JointPosition halfway = lerp(from.joints, to.joints, 0.5);
    middle.rotary = motion::RotaryAngles::of(halfway.tilt_rad, halfway.c_rad);
    middle.joints = tip_joints(middle.tip_mm, middle.rotary);
    print_segment(from, middle, extrusion_per_mm, feed, layer, depth + 1);
    print_segment(middle, to, extrusion_per_mm, feed, layer, depth + 1);
    return;
  }
  stats_.max_tip_error_mm = std::max(stats_.max_tip_error_mm, worst);
  emit_print(from, to, extrusion_per_mm, feed, layer, worst);
}

void Planner::emit_print(const Pose& from, const Pose& to, double extrusion_per_mm, double feed,
                         std::uint32_t layer, double tip_error_mm) {
  const double length = (to.tip_mm - from.tip_mm).norm();
  Move move{MoveKind::print,
            tool_,
            to.joints,
            extrusion_per_mm * length,
            length,
            std::max(length / feed, joint_time(from.joints, to.joints)),
            layer};
  move.tip_error_mm = tip_error_mm;
  emit(move);
}

double Planner::bead_height(const Vector3d& point) {
  const double lo = profile_.layers.min_mm, hi = profile_.layers.max_mm;
  Grid& grid = previous_layer_;
  if (grid.points.empty()) {
    const auto& g = profile_.geometry;
    const double above_table = point.z() + g.part_origin_mm.z() - g.c_axis_point_mm.z();
    return std::clamp(above_table, lo, hi);
  }
  // The answer is the least squared distance from the point to the layer's points, hi² at
  // most: a minimum, so exact whatever order the points are measured in and whichever are
  // skipped, provided none is skipped that could be nearer than the least found so far.
  // A point's column is floor(coordinate / cell) to within a few ulps of the quotient, far
  // inside these margins, so the columns and gaps below never exclude a point they hold.
  constexpr double kCellMargin = 1e-6;  // cells
  constexpr double kGapMargin = 1e-6;   // mm²
  const double cell = grid.cell, inverse_cell = grid.inverse_cell;
  const auto first_cell = [inverse_cell](double v, double reach) {
    return motion::floor_to_int((v - reach) * inverse_cell - kCellMargin);
  };
  const auto last_cell = [inverse_cell](double v, double reach) {
    return motion::floor_to_int((v + reach) * inverse_cell + kCellMargin);
  };
  double nearest2 = hi * hi;
  // A point whose x or y is hi or more (as rounded, which is monotone) beyond the layer's
  // extent is that far from every point of it along that axis, so its squared distance is at
  // least hi² (as rounded): the answer is hi² (the previous layer is elsewhere, as under a
  // support layer's waypoints after a model layer, and the other way).
  if (point.x() - grid.x_most >= hi || grid.x_least - point.x() >= hi ||
      point.y() - grid.y_most >= hi || grid.y_least - point.y() >= hi) {
    return std::clamp(std::sqrt(nearest2), lo, hi);
  }
  if (!grid.box.empty()) {
    // Every point nearer than hi lies in the columns within hi of the point, at most three
    // each way (a column is at least hi wide, the constructor's; at 2 hi, 2 × 2 cells measured
    // 16 hi² for 9): the 3 × 3 cells from the first. Each row's three are adjacent in `points`
    // (counting-sorted in the box's x-major order), one range a row, and every point of them is
    // measured. So no search waits for the one before (the walk below starts from the last
    // one's nearest point), nor on a square root for its columns, and no branch depends on the
    // distances (the walk's and the gap tests' mispredicted). The first cells' fields are not
    // the last two (where a later one's field wraps to 0).
    const std::int64_t x_first = first_cell(point.x(), hi), y_first = first_cell(point.y(), hi);
    const std::uint64_t x_field = grid_field(x_first), y_field = grid_field(y_first);
    const std::uint64_t i = x_field - grid.box_x0;  // below the box wraps
    const std::uint64_t j = y_field - grid.box_y0;
    if (last_cell(point.x(), hi) - x_first <= 2 && last_cell(point.y(), hi) - y_first <= 2 &&
        i < grid.box_nx - 2 && j < grid.box_ny - 2 && x_field < kGridField - 1 &&
        y_field < kGridField - 1) {
      const auto* row = &grid.box[i * grid.box_ny + j];
      const std::size_t ny = grid.box_ny;
      const std::array<std::pair<std::uint32_t, std::uint32_t>, 3> ranges{
          {{row[0].first, row[2].second},
           {row[ny].first, row[ny + 2].second},
           {row[2 * ny].first, row[2 * ny + 2].second}}};
      for (const auto& [begin, end] : ranges) {
        for (std::uint32_t k = begin; k < end; ++k) {
          nearest2 = std::min(nearest2, (grid.points[k].position - point).squaredNorm());
        }
      }
      return std::clamp(std::sqrt(nearest2), lo, hi);
    }
  }
  // Elsewhere (sparse layers, the box's edges) the search starts from an upper bound, a real
  // point of the layer: the last such search's nearest, walked along the layer's path while
  // its neighbours come nearer (consecutive layers run alongside, so this lands within a step
  // of the nearest). Only the columns within that bound of the point are then measured, every
  // point in them, so every point nearer than the bound is: the plain minimum over all points.
  const auto& path = grid.path;
  if (grid.nearest != Grid::kNoPoint) {
    constexpr int kMaxWalk = 8;  // the bound needs no more: the columns decide
    std::uint32_t at = grid.nearest;
    double at2 = (path[at] - point).squaredNorm();
    for (const std::uint32_t step : {std::uint32_t{1}, ~std::uint32_t{0}}) {  // on, then back
      const std::uint32_t from = at;
      for (int walked = 0; walked < kMaxWalk; ++walked) {
        const std::uint32_t next = at + step;  // past either end wraps to past the end
        if (next >= path.size()) break;
        const double next2 = (path[next] - point).squaredNorm();
        if (!(next2 < at2)) break;
        at = next;
        at2 = next2;
      }
      if (at != from) break;  // walking on came nearer: back would not
    }
    grid.nearest = at;
    nearest2 = std::min(nearest2, at2);
  }
  const double reach = std::sqrt(nearest2);
  const std::int64_t x_first = first_cell(point.x(), reach), x_last = last_cell(point.x(), reach);
  const std::int64_t y_first = first_cell(point.y(), reach), y_last = last_cell(point.y(), reach);
  // How far a column's points lie at the least from the point, along one axis.
  const auto gap = [cell](std::int64_t column, double v) {
    const double from = static_cast<double>(column) * cell;
    return std::max({0.0, from - v, v - (from + cell)});
  };
  const auto find_run = [&grid](std::uint64_t qx, std::uint64_t qy) {
    if (!grid.box.empty()) {
      const std::uint64_t i = qx - grid.box_x0, j = qy - grid.box_y0;  // below the box wraps
      if (i >= grid.box_nx || j >= grid.box_ny) return std::pair<std::uint32_t, std::uint32_t>{};
      return grid.box[i * grid.box_ny + j];
    }
    const std::uint64_t column = (qx << 21) | qy;
    const std::size_t mask = grid.runs.size() - 1;
    for (std::size_t slot = run_slot(column, mask);; slot = (slot + 1) & mask) {
      const Grid::Run& run = grid.runs[slot];
      if (run.key == Grid::kNoKey) return std::pair<std::uint32_t, std::uint32_t>{};
      if (run.key == column) return std::pair{run.begin, run.end};
    }
  };
  std::uint32_t nearest = Grid::kNoPoint;  // in `points`
  for (std::int64_t x = x_first; x <= x_last; ++x) {
    const double gap_x = gap(x, point.x());
    for (std::int64_t y = y_first; y <= y_last; ++y) {
      const double gap_y = gap(y, point.y());
      if (gap_x * gap_x + gap_y * gap_y > nearest2 + kGapMargin) continue;
      const auto [begin, end] = find_run(grid_field(x), grid_field(y));
      for (std::uint32_t i = begin; i < end; ++i) {
        // Selects, not a branch: which points come nearer is no pattern.
        const double d2 = (grid.points[i].position - point).squaredNorm();
        const bool nearer = d2 < nearest2;
        nearest2 = nearer ? d2 : nearest2;
        nearest = nearer ? i : nearest;
      }
    }
  }
  if (nearest != Grid::kNoPoint) grid.nearest = grid.points[nearest].source;
  return std::clamp(std::sqrt(nearest2), lo, hi);
}

void Planner::remember_printed(const Layer& layer) {
  const auto& g = profile_.geometry;
  Grid& grid = previous_layer_;
  grid.path.clear();
  grid.columns.clear();
  grid.nearest = Grid::kNoPoint;
  std::uint64_t x_min = kGridField, x_max = 0, y_min = kGridField, y_max = 0;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  grid.x_least = grid.y_least = kInf;
  grid.x_most = grid.y_most = -kInf;
  for (const Waypoint& w : layer.waypoints) {
    grid.x_least = std::min(grid.x_least, w.position_mm.x());
    grid.x_most = std::max(grid.x_most, w.position_mm.x());
    grid.y_least = std::min(grid.y_least, w.position_mm.y());
    grid.y_most = std::max(grid.y_most, w.position_mm.y());
    const Vector3d table = w.position_mm + g.part_origin_mm;
    printed_radius2_mm2_ =
        std::max(printed_radius2_mm2_, (table - g.c_axis_point_mm).squaredNorm());
    printed_top_mm_ = std::max(printed_top_mm_, table.z());
    grid.path.push_back(w.position_mm);
    const std::uint64_t x = grid_field(grid_cell(w.position_mm.x(), grid.inverse_cell));
    const std::uint64_t y = grid_field(grid_cell(w.position_mm.y(), grid.inverse_cell));
    x_min = std::min(x_min, x);
    x_max = std::max(x_max, x);
    y_min = std::min(y_min, y);
    y_max = std::max(y_max, y);
    grid.columns.push_back((x << 21) | y);
  }
  std::vector<std::size_t> not_added;
  printed_.add(grid.path, not_added);
  for (const std::size_t i : not_added) {
    head_errors_.push_back({layer.file.string(), layer.waypoints[i].source_line, 0,
                            "this waypoint lies too far from the rest of the print to check the "
                            "head against it; expected a job within the build volume"});
  }
  const std::size_t n = grid.path.size();
  grid.points.resize(n);
  grid.box.clear();
  grid.runs.clear();
  if (n == 0) return;
  const std::uint64_t box_cells = (x_max - x_min + 1) * (y_max - y_min + 1);
  if (box_cells <= 8 * n + 4096) {
    // The runs laid out over the box, filled by a counting sort: each column's count, then
    // its begin, then its points placed in source order from there. bead_height takes a
    // minimum over a column's points, so their order within it does not matter.
    grid.box_x0 = x_min - 1;  // modulo 2^64, as the lookups subtract it
    grid.box_y0 = y_min - 1;
    grid.box_nx = x_max - x_min + 3;
    grid.box_ny = y_max - y_min + 3;
    grid.box.assign(grid.box_nx * grid.box_ny, {0, 0});
    const auto run_of = [&grid](std::uint64_t column) -> auto& {
      return grid.box[((column >> 21) - grid.box_x0) * grid.box_ny +
                      ((column & kGridField) - grid.box_y0)];
    };
    for (const std::uint64_t column : grid.columns) ++run_of(column).second;
    std::uint32_t begin = 0;
    for (auto& run : grid.box) {
      const std::uint32_t count = run.second;
      run = {begin, begin};
      begin += count;
    }
    for (std::uint32_t i = 0; i < n; ++i) {
      auto& run = run_of(grid.columns[i]);
      grid.points[run.second] = {grid.path[i], i};
      ++run.second;
    }
    return;
  }
  // Sparse: the points' indices sorted by column, and the columns' runs hashed in a table at
  // most half full (sized by the columns, not the points, so it stays small).
  grid.source_of.resize(n);
  for (std::uint32_t i = 0; i < n; ++i) grid.source_of[i] = i;
  std::sort(
      grid.source_of.begin(), grid.source_of.end(),
      [&grid](std::uint32_t a, std::uint32_t b) { return grid.columns[a] < grid.columns[b]; });
  std::size_t columns = 0;
  for (std::size_t i = 0; i < n; ++i) {
    grid.points[i] = {grid.path[grid.source_of[i]], grid.source_of[i]};
    columns += i == 0 || grid.columns[grid.source_of[i]] != grid.columns[grid.source_of[i - 1]];
  }
  std::size_t slots = 16;
  while (slots < 2 * columns) slots *= 2;
  grid.runs.assign(slots, Grid::Run{Grid::kNoKey, 0, 0});
  for (std::size_t begin = 0; begin < n;) {
    const std::uint64_t column = grid.columns[grid.source_of[begin]];
    std::size_t end = begin + 1;
    while (end < n && grid.columns[grid.source_of[end]] == column) ++end;
    std::size_t slot = run_slot(column, slots - 1);
    while (grid.runs[slot].key != Grid::kNoKey) slot = (slot + 1) & (slots - 1);
    grid.runs[slot] = {column, static_cast<std::uint32_t>(begin), static_cast<std::uint32_t>(end)};
    begin = end;
  }
}

// The head at this waypoint against the earlier layers, about its realised axis; the bead
// being printed and the layer under it are ignored up to 1.5 bead heights above the tip.
// Where it would touch, other axes within the deviation bound are tried, the nearest to the
// chosen rotaries first; where none clears, the waypoint cannot be printed from here.
bool Planner::clear_head(const Layer& layer, const Waypoint& w, double bead, RotaryChoice& choice) {
  const auto& g = profile_.geometry;
  const auto touches = [&](const Vector3d& realised_axis) {
    return head_sweep_.touches(printed_, w.position_mm, realised_axis, 1.5 * bead);
  };
  if (!touches(choice.realised_axis)) return true;
  ++stats_.head_collisions;
  if (stats_.first_head_collisions.size() < kReportedHeadCollisions) {
    stats_.first_head_collisions.push_back({layer.index, w.source_line});
  }
  // Candidates: the requested axis, then rings around it out to the bound.
  const double bound = profile_.planning.max_normal_deviation_rad * (1.0 - 1e-6);
  const Vector3d n = w.normal;
  const Vector3d side =
      (std::abs(n.z()) < 0.9 ? Vector3d::UnitZ() : Vector3d::UnitX()).cross(n).normalized();
  const Vector3d other = n.cross(side);
  std::vector<Vector3d> axes{n};
  for (double ring : {bound / 3.0, 2.0 * bound / 3.0, bound}) {
    for (int k = 0; k < 12; ++k) {
      const double a = 2.0 * std::numbers::pi * k / 12.0;
      axes.push_back(std::cos(ring) * n +
                     std::sin(ring) * (std::cos(a) * side + std::sin(a) * other));
    }
  }
  double best_cost = std::numeric_limits<double>::infinity();
  RotaryChoice best = choice;
  for (const Vector3d& axis : axes) {
    const motion::RotaryInverse ik =
        motion::inverse_rotaries(g, axis, {0.0, choice.rotary.c_rad, choice.rotary.c_rad});
    for (const motion::RotaryJoints& branch : ik.branch) {
      if (!profile_.limits[Joint::tilt].contains(branch.tilt_rad)) continue;
      const motion::RotaryAngles candidate =
          motion::RotaryAngles::of(branch.tilt_rad, branch.c_rad);
      const Vector3d realised = motion::realised_axis(g, candidate);
      if (touches(realised)) continue;
      const double cost = std::abs(branch.tilt_rad - choice.rotary.tilt_rad) +
                          std::abs(branch.c_rad - choice.rotary.c_rad);
      if (cost < best_cost) {
        best_cost = cost;
        best.rotary = candidate;
        best.realised_axis = realised;
        best.cos_deviation = std::clamp(realised.dot(n), -1.0, 1.0);
        best.deviation_rad = std::acos(best.cos_deviation);
      }
    }
  }
  if (!std::isfinite(best_cost)) {
    ++stats_.head_collisions_unavoidable;
    return false;
  }
  ++stats_.head_collisions_avoided;
  choice = best;
  return true;
}

bool Planner::plan_layer(const Layer& layer, std::vector<Diagnostic>& errors) {
  const auto& g = profile_.geometry;
  const std::size_t error_count = errors.size();
  // Validate the whole layer first: nothing of it is planned if any waypoint is unprintable.
  const double table_plane = g.c_axis_point_mm.z();
  // Far beyond any build volume, and beyond where the planner's grids count cells in integers:
  // an error before any arithmetic on it (NaN fails the test too).
  constexpr double kFarMm = 1e9;
  for (const Waypoint& w : layer.waypoints) {
    const Vector3d& p = w.position_mm;
    if (!(std::abs(p.x()) < kFarMm && std::abs(p.y()) < kFarMm && std::abs(p.z()) < kFarMm)) {
      errors.push_back({layer.file.string(), w.source_line, 0,
                        fmt::format("waypoint at ({}, {}, {}) mm lies beyond 1e9 mm of the part "
                                    "origin; expected coordinates in mm within the build volume",
                                    p.x(), p.y(), p.z())});
      continue;
    }
    if (w.position_mm.z() + g.part_origin_mm.z() < table_plane - 1e-9) {
      errors.push_back(
          {layer.file.string(), w.source_line, 0,
           fmt::format("waypoint is {:.3f} mm below the platform, expected it on or above",
                       table_plane - w.position_mm.z() - g.part_origin_mm.z())});
    }
  }
  if (layer.tool == Tool::support && !profile_.support_extruder) {
    errors.push_back(
        {layer.file.string(), 0, 0,
         "support layer, but the profile has no support extruder (extruders.support)"});
  }
  if (errors.size() != error_count) return false;

  const std::uint32_t index = static_cast<std::uint32_t>(layer.index);
  sink_.layer_started(layer);
  ++stats_.layers;
  stats_.waypoints += layer.waypoints.size();
  stats_.repaired_normals += layer.repaired_normals;
  stats_.flipped_normals += layer.flipped_normals;

  layer_ = index;
  current_file_ = layer.file.string();
  if (!tool_selected_ || layer.tool != tool_) {
    // The old nozzle retracts and lifts clear before the change: parked at the safe height
    // while the temperatures change, the new one travels in and primes.
    if (tool_selected_) ++stats_.tool_changes;
    retract();
    lift_clear();
    tool_ = layer.tool;
    tool_selected_ = true;
    retracted_ = true;  // the new nozzle primes after its travel
    emit(Move{MoveKind::tool_change, tool_, at_.value_or(JointPosition{}), 0.0, 0.0, 0.0, index});
  }

  const profile::Extruder& extruder = extruder_of(profile_, tool_);
  const double filament_area =
      std::numbers::pi * 0.25 * extruder.filament_diameter_mm * extruder.filament_diameter_mm;
  const double feed = layer.index == 0         ? profile_.feeds.first_layer_mm_s
                      : tool_ == Tool::support ? profile_.feeds.support_mm_s
                                               : profile_.feeds.model_mm_s;
  feed_ = feed;
  RotaryPathOptions options;
  options.max_deviation_rad = profile_.planning.max_normal_deviation_rad;
  options.singular_cone_rad = profile_.planning.singular_cone_rad;
  options.feed_mm_s = feed;
  options.tilt = profile_.limits[Joint::tilt];
  options.c = profile_.limits[Joint::c];
  options.deviation_angles = move_deviations_;
  const bool rotary = g.type != motion::KinematicsType::cartesian;

  const auto& points = layer.waypoints;
  std::size_t start = 0;
  while (start < points.size()) {
    std::size_t end = start + 1;
    while (end < points.size() && !points[end].travel_before) ++end;
    const std::span<const Waypoint> section(points.data() + start, end - start);

    // A cartesian machine's choices are the defaults; the rotary path makes its own.
    std::vector<RotaryChoice> choices(rotary ? 0 : section.size());
    std::size_t usable = section.size();
    if (rotary) {
      RotaryPath path = choose_rotaries(g, section, at_ ? at_->c_rad : 0.0, options);
      if (path.choices.empty()) {
        errors.push_back({layer.file.string(), section.front().source_line, 0,
                          "no tilt within the joint limits realises this nozzle axis within the "
                          "deviation bound, expected an axis the machine can reach"});
        return false;
      }
      usable = path.choices.size();
      choices = std::move(path.choices);
    }
    // The bead under each waypoint: for the head's ignore band and for extrusion. All of the
    // section's first, in its order (the searches' walk carries from one to the next), while
    // the previous layer's grid is in cache: between waypoints the head check evicts it.
    beads_.resize(usable);
    for (std::size_t i = 0; i < usable; ++i) {
      const Waypoint& w = section[i];
      beads_[i] = w.height_mm > 0.0 ? w.height_mm
                  : rotary || i > 0 ? bead_height(w.position_mm)
                                    : 0.0;
    }
    const double width = extruder.line_width_mm;
    Pose previous;  // the last waypoint's: where the next print move starts (at_)
    for (std::size_t i = 0; i < usable; ++i) {
      const Waypoint& w = section[i];
      current_line_ = w.source_line;
      const double bead = beads_[i];
      if (rotary && !clear_head(layer, w, bead, choices[i]) &&
          profile_.planning.on_head_collision ==
              profile::PlanningTolerances::OnHeadCollision::fail) {
        head_errors_.push_back({layer.file.string(), w.source_line, 0,
                                "the print head would touch printed material here, and no nozzle "
                                "axis within the deviation bound clears it; expected a job whose "
                                "layers leave the head room (docs/collision.md)"});
      }
      // The deviation of the axis printed: clear_head's, where it chose another. A cartesian
      // nozzle is always vertical: its deviation is the requested tilt.
      if (rotary && !move_deviations_) {
        current_deviation_rad_ = std::numeric_limits<double>::quiet_NaN();  // binned below
      } else {
        current_deviation_rad_ =
            rotary ? choices[i].deviation_rad : std::acos(std::clamp(w.normal.z(), -1.0, 1.0));
        stats_.deviation.add(current_deviation_rad_);
      }
      if (choices[i].singular) ++stats_.singular_waypoints;
      current_singular_ = choices[i].singular;
      Pose pose;
      pose.tip_mm = w.position_mm;
      pose.rotary = choices[i].rotary;
      pose.joints = tip_joints(w.position_mm, pose.rotary);
      if (i == 0) {
        travel_to(pose);
      } else {
        const double bead_width = w.width_mm > 0.0 ? w.width_mm : width;
        const double flow = bead_width * bead * feed;  // mm³/s at the planned feed
        if (flow > extruder.max_volumetric_flow_mm3_s && limit_errors_.size() < 20) {
          limit_errors_.push_back(
              {layer.file.string(), w.source_line, 0,
               fmt::format("the bead here ({:.3f} mm wide, {:.3f} mm high at {:g} mm/s) "
                           "extrudes {:.1f} mm³/s, above the extruder's max_volumetric_flow "
                           "{:g} mm³/s; expected less extrusion (E) over this length",
                           bead_width, bead, feed, flow, extruder.max_volumetric_flow_mm3_s)});
        }
        print_segment(previous, pose, bead_width * bead / filament_area, feed, index, 0);
      }
      previous = pose;
    }
    // The section's deviations binned at once, after its head checks (which may choose
    // another axis), while the histogram's bins and their edges' cosines stay in cache
    // (between waypoints the head check evicts them). add_cosine gives add(acos)'s bins and
    // maximum whatever was added before, and counts and a maximum do not depend on the
    // order: the same histogram.
    if (rotary && !move_deviations_) {
      for (std::size_t i = 0; i < usable; ++i) {
        stats_.deviation.add_cosine(choices[i].cos_deviation);
      }
    }
    if (usable < section.size()) {
      ++stats_.breaks;  // the rest of the section starts again after a travel
      pending_break_ = true;
      start += usable;  // the break waypoint starts a new section after a travel
      continue;
    }
    start = end;
  }
  remember_printed(layer);
  if (!limit_errors_.empty() || !head_errors_.empty()) {
    errors.insert(errors.end(), limit_errors_.begin(), limit_errors_.end());
    const std::size_t shown = std::min<std::size_t>(head_errors_.size(), 20);
    errors.insert(errors.end(), head_errors_.begin(),
                  head_errors_.begin() + static_cast<std::ptrdiff_t>(shown));
    limit_errors_.clear();
    head_errors_.clear();
    return false;
  }
  return true;
}

std::size_t Planner::held_bytes() const {
  const Grid& grid = previous_layer_;
  return printed_.held_bytes() + head_sweep_.held_bytes() +
         grid.path.capacity() * sizeof(grid.path[0]) +
         grid.points.capacity() * sizeof(grid.points[0]) +
         grid.source_of.capacity() * sizeof(grid.source_of[0]) +
         grid.columns.capacity() * sizeof(grid.columns[0]) +
         grid.runs.capacity() * sizeof(Grid::Run) + grid.box.capacity() * sizeof(grid.box[0]) +
         beads_.capacity() * sizeof(beads_[0]);
}

void Planner::finish() {
  retract();
  lift_clear();
}

}  // namespace trunnion::planner
