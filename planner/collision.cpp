#include "planner/collision.hpp"

#include <algorithm>
#include <cmath>

namespace trunnion::planner {
namespace {

using Eigen::Vector3d;

// How fast the radius grows with height above the bare nozzle: tan(half_angle) for a cone.
// Computed once per query, not per point (tan was a sixth of planning time).
double radius_slope(const profile::HeadModel& head) {
  return head.shape == profile::HeadShape::cylinder ? 0.0 : std::tan(head.half_angle_rad);
}

// The radius of the part above the bare nozzle, at h >= nozzle_length.
double upper_radius(const profile::HeadModel& head, double h_mm, double slope) {
  return head.radius_mm + (h_mm - head.nozzle_length_mm) * slope;
}

// The largest radius of the solid at any height up to h: the radius never shrinks upwards
// except where the bare nozzle is wider than the part above it (a profile forbids that, code
// may not), hence the max.
double max_radius_up_to(const profile::HeadModel& head, double h_mm, double slope) {
  if (h_mm <= head.nozzle_length_mm) return head.nozzle_radius_mm;
  return std::max(head.nozzle_radius_mm, upper_radius(head, std::min(h_mm, head.height_mm), slope));
}

}  // namespace

double head_radius_at(const profile::HeadModel& head, double h_mm) {
  return h_mm <= head.nozzle_length_mm ? head.nozzle_radius_mm
                                       : upper_radius(head, h_mm, radius_slope(head));
}

PrintedVolume::PrintedVolume(double cell_mm) : cell_(cell_mm > 0.0 ? cell_mm : 2.0) {}

PrintedVolume::CellIndex PrintedVolume::cell_of(const Vector3d& p) const {
  return {static_cast<std::int64_t>(std::floor(p.x() / cell_)),
          static_cast<std::int64_t>(std::floor(p.y() / cell_)),
          static_cast<std::int64_t>(std::floor(p.z() / cell_))};
}

// 21 bits a coordinate, ±2^20 cells (±2 km with 2 mm cells). Cells farther out share keys
// with others; that only puts more points in front of the exact test, never hides one.
Vector3d PrintedVolume::origin_of(const CellIndex& c) const {
  return cell_ *
         Vector3d(static_cast<double>(c[0]), static_cast<double>(c[1]), static_cast<double>(c[2]));
}

PrintedVolume::CellIndex PrintedVolume::block_of(const CellIndex& c) {
  const auto down = [](std::int64_t v) {
    return v >= 0 ? v / kBlock : -((-v + kBlock - 1) / kBlock);
  };
  return {down(c[0]), down(c[1]), down(c[2])};
}

std::uint64_t PrintedVolume::key_of(const CellIndex& c) {
  const auto q = [](std::int64_t v) {
    return static_cast<std::uint64_t>(v + (std::int64_t{1} << 20)) & 0x1FFFFF;
  };
  return (q(c[0]) << 42) | (q(c[1]) << 21) | q(c[2]);
}

void PrintedVolume::add(const Vector3d& point) {
  const CellIndex c = cell_of(point);
  cells_[key_of(c)].push_back((point - origin_of(c)).cast<float>());
  blocks_.insert(key_of(block_of(c)));
  if (size_ == 0) {
    lo_ = hi_ = c;
  } else {
    for (std::size_t k = 0; k < 3; ++k) {
      lo_[k] = std::min(lo_[k], c[k]);
      hi_[k] = std::max(hi_[k], c[k]);
    }
  }
  ++size_;
}

bool PrintedVolume::head_touches(const profile::HeadModel& head, const Vector3d& tip,
                                 const Vector3d& axis, double ignore_below_mm) const {
  return touching_point(head, tip, axis, ignore_below_mm).has_value();
}

std::optional<Vector3d> PrintedVolume::touching_point(const profile::HeadModel& head,
                                                      const Vector3d& tip, const Vector3d& axis,
                                                      double ignore_below_mm) const {
  const double axis_norm = axis.norm();
  if (size_ == 0 || !(axis_norm > 0.0) || !std::isfinite(axis_norm)) return std::nullopt;
  const Vector3d a = axis / axis_norm;
  // Nothing of the head is below its tip, whatever band the caller asks to ignore.
  const double h_lo = std::max(ignore_below_mm, 0.0);
  const double h_hi = head.height_mm;
  if (!(h_lo < h_hi)) return std::nullopt;

  // Bounding box: the solid lies within the frustum between the disks at h_lo and h_hi with
  // the radii below (its radius is linear in h above the nozzle and at most r_lo below it),
  // and a frustum lies within the box of its two end disks. A disk of radius r about a
  // unit normal a spans r·sqrt(1 - a_k²) along axis k.
  // (Just above nozzle_length the radius is the upper part's, not the nozzle's.)
  const double slope = radius_slope(head);
  const double r_lo = std::max(head.nozzle_radius_mm,
                               upper_radius(head, std::max(h_lo, head.nozzle_length_mm), slope));
  const double r_hi = std::max(r_lo, upper_radius(head, h_hi, slope));
  const Vector3d spread = (Vector3d::Ones() - a.cwiseAbs2()).cwiseMax(0.0).cwiseSqrt();
  const Vector3d c_lo = tip + h_lo * a, c_hi = tip + h_hi * a;
  const Vector3d box_lo = (c_lo - r_lo * spread).cwiseMin(c_hi - r_hi * spread);
  const Vector3d box_hi = (c_lo + r_lo * spread).cwiseMax(c_hi + r_hi * spread);
  CellIndex from = cell_of(box_lo), to = cell_of(box_hi);
  for (std::size_t k = 0; k < 3; ++k) {
    from[k] = std::max(from[k], lo_[k]);
    to[k] = std::min(to[k], hi_[k]);
    if (from[k] > to[k]) return std::nullopt;
  }

  // A box lies within half its diagonal of its centre, and h and r (the distance from the
  // axis line) change by at most the distance moved, so a box whose centre is farther than
  // that outside the solid holds no point inside it. Blocks of kBlock³ cells are tested so
  // first (and skipped when nothing was printed in them), then their cells.
  const auto may_hold_inside = [&](const Vector3d& centre, double reach) {
    const Vector3d d = centre - tip;
    const double h = d.dot(a);
    if (h + reach <= h_lo || h - reach > h_hi) return false;
    const double r = std::sqrt(std::max(0.0, d.squaredNorm() - h * h));
    return r - reach < max_radius_up_to(head, h + reach, slope);
  };
  const double cell_reach = 0.5 * std::sqrt(3.0) * cell_ * (1.0 + 1e-6);
  const double block_reach = kBlock * cell_reach;
  const Vector3d half_cell = Vector3d::Constant(0.5 * cell_);
  const Vector3d half_block = Vector3d::Constant(0.5 * kBlock * cell_);
  const CellIndex block_from = block_of(from), block_to = block_of(to);
  for (std::int64_t bx = block_from[0]; bx <= block_to[0]; ++bx) {
    for (std::int64_t by = block_from[1]; by <= block_to[1]; ++by) {
      for (std::int64_t bz = block_from[2]; bz <= block_to[2]; ++bz) {
        const CellIndex first{bx * kBlock, by * kBlock, bz * kBlock};
        if (!may_hold_inside(origin_of(first) + half_block, block_reach)) continue;
        if (!blocks_.contains(key_of({bx, by, bz}))) continue;
        const CellIndex start{std::max(first[0], from[0]), std::max(first[1], from[1]),
                              std::max(first[2], from[2])};
        const CellIndex stop{std::min(first[0] + kBlock - 1, to[0]),
                             std::min(first[1] + kBlock - 1, to[1]),
                             std::min(first[2] + kBlock - 1, to[2])};
        for (std::int64_t ix = start[0]; ix <= stop[0]; ++ix) {
          for (std::int64_t iy = start[1]; iy <= stop[1]; ++iy) {
            for (std::int64_t iz = start[2]; iz <= stop[2]; ++iz) {
              const Vector3d origin = origin_of({ix, iy, iz});
              if (!may_hold_inside(origin + half_cell, cell_reach)) continue;
              const auto cell = cells_.find(key_of({ix, iy, iz}));
              if (cell == cells_.end()) continue;
              const Vector3d origin_from_tip = origin - tip;
              for (const Eigen::Vector3f& offset : cell->second) {
                const Vector3d dq = origin_from_tip + offset.cast<double>();
                const double hq = dq.dot(a);
                if (hq <= h_lo || hq > h_hi) continue;
                const double rq2 = std::max(0.0, dq.squaredNorm() - hq * hq);
                const double radius = hq <= head.nozzle_length_mm ? head.nozzle_radius_mm
                                                                  : upper_radius(head, hq, slope);
                if (rq2 < radius * radius) return tip + dq;
              }
            }
          }
        }
      }
    }
  }
  return std::nullopt;
}

}  // namespace trunnion::planner
