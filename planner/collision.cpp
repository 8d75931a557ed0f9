#include "planner/collision.hpp"

#include <algorithm>
#include <bit>
#include <cmath>

#include "motion/rounding.hpp"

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

// The cells of a block (bit x·16 + y·4 + z) whose coordinate along axis m is one of a 4-bit
// set (bit n for coordinate n): kCellsAlong[m][set].
constexpr std::array<std::array<std::uint64_t, 16>, 3> kCellsAlong = [] {
  std::array<std::array<std::uint64_t, 16>, 3> along{};
  for (unsigned set = 0; set < 16; ++set) {
    for (unsigned bit = 0; bit < 64; ++bit) {
      const std::array<unsigned, 3> coordinate{bit >> 4, (bit >> 2) & 3, bit & 3};
      for (std::size_t m = 0; m < 3; ++m) {
        if ((set >> coordinate[m]) & 1) along[m][set] |= std::uint64_t{1} << bit;
      }
    }
  }
  return along;
}();

using motion::floor_to_int;

// The 4-bit set of coordinates first..last (each 0..3; empty when first > last).
constexpr unsigned cells_in_range(std::int64_t first, std::int64_t last) {
  return first > last
             ? 0u
             : (0xFu >> static_cast<unsigned>(3 - last)) & (0xFu << static_cast<unsigned>(first));
}

}  // namespace

double head_radius_at(const profile::HeadModel& head, double h_mm) {
  return h_mm <= head.nozzle_length_mm ? head.nozzle_radius_mm
                                       : upper_radius(head, h_mm, radius_slope(head));
}

HeadSolid::HeadSolid(const profile::HeadModel& head)
    : model(head), slope(radius_slope(head)), cone_scale(1.0 / std::sqrt(1.0 + slope * slope)) {}

PrintedVolume::PrintedVolume(double cell_mm) : cell_(cell_mm > 0.0 ? cell_mm : 2.0) {
  // For a power of two (the planner's 2 mm) 1 / cell_ is exact, and v · (1 / cell_) and
  // v / cell_ are both the correctly rounded value of the same real number: the same bits.
  int exponent = 0;
  const double inverse = 1.0 / cell_;
  if (std::frexp(cell_, &exponent) == 0.5 && std::isnormal(inverse)) inverse_cell_ = inverse;
}

std::int64_t PrintedVolume::cell_coordinate(double v) const {
  return floor_to_int(inverse_cell_ != 0.0 ? v * inverse_cell_ : v / cell_);
}

PrintedVolume::CellIndex PrintedVolume::cell_of(const Vector3d& p) const {
  return {cell_coordinate(p.x()), cell_coordinate(p.y()), cell_coordinate(p.z())};
}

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

std::size_t PrintedVolume::slot_of(const CellIndex& b) const {
  std::size_t slot = 0;
  for (std::size_t k = 0; k < 3; ++k) {
    const std::int64_t v = b[k] - box_lo_[k];
    if (v < 0 || v >= box_size_[k]) return npos;
    slot = slot * static_cast<std::size_t>(box_size_[k]) + static_cast<std::size_t>(v);
  }
  return slot;
}

bool PrintedVolume::cover(const CellIndex& b) {
  // Slack on every side, so that a print growing a layer at a time re-lays the index rarely.
  constexpr std::int64_t kSlack = 4;
  CellIndex lo{}, size{};
  std::size_t count = 1;
  for (std::size_t k = 0; k < 3; ++k) {
    const bool empty = index_.empty();
    lo[k] = std::min(empty ? b[k] : box_lo_[k], b[k] - kSlack);
    const std::int64_t hi = std::max(empty ? b[k] : box_lo_[k] + box_size_[k] - 1, b[k] + kSlack);
    size[k] = hi - lo[k] + 1;
    if (size[k] > static_cast<std::int64_t>(kMaxIndex)) return false;
    count *= static_cast<std::size_t>(size[k]);
    if (count > kMaxIndex) return false;
  }
  std::vector<std::uint32_t> index(count, 0);
  const auto words = static_cast<std::size_t>((size[2] + 63) / 64);
  std::vector<std::uint64_t> columns(static_cast<std::size_t>(size[0] * size[1]) * words, 0);
  for (std::int64_t x = 0; x < box_size_[0]; ++x) {
    for (std::int64_t y = 0; y < box_size_[1]; ++y) {
      for (std::int64_t z = 0; z < box_size_[2]; ++z) {
        const std::uint32_t entry =
            index_[static_cast<std::size_t>((x * box_size_[1] + y) * box_size_[2] + z)];
        if (entry == 0) continue;
        const auto column =
            static_cast<std::size_t>((x + box_lo_[0] - lo[0]) * size[1] + (y + box_lo_[1] - lo[1]));
        const auto z_at = static_cast<std::size_t>(z + box_lo_[2] - lo[2]);
        index[column * static_cast<std::size_t>(size[2]) + z_at] = entry;
        columns[column * words + z_at / 64] |= std::uint64_t{1} << (z_at % 64);
      }
    }
  }
  index_ = std::move(index);
  column_bits_ = std::move(columns);
  column_words_ = words;
  box_lo_ = lo;
  box_size_ = size;
  return true;
}

bool PrintedVolume::add(const Vector3d& point) {
  const std::optional<SubcellBit> bit = place(point);
  if (bit) set(*bit);
  return bit.has_value();
}

// A layer's bits are found first and written after: finding them reads the index and the
// summaries (small, cached), writing them reads each point's subcell word, which the layer
// last touched a layer ago (a cache miss a point). Written in a loop of their own, the misses
// overlap, with the words prefetched a few points ahead. The order of the writes changes
// nothing (each ORs a bit); the blocks are allocated in the points' order, as add() would.
void PrintedVolume::add(std::span<const Vector3d> points, std::vector<std::size_t>& not_added) {
  std::vector<SubcellBit> bits;
  bits.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (const std::optional<SubcellBit> bit = place(points[i])) {
      bits.push_back(*bit);
    } else {
      not_added.push_back(i);
    }
  }
  constexpr std::size_t kAhead = 8;
  for (std::size_t i = 0; i < bits.size(); ++i) {
    if (i + kAhead < bits.size()) {
      const SubcellBit& next = bits[i + kAhead];
      __builtin_prefetch(&blocks_[next.block].sub[next.word / 8][next.word % 8], 1);
    }
    set(bits[i]);
  }
}

std::optional<PrintedVolume::SubcellBit> PrintedVolume::place(const Vector3d& point) {
  if (!point.allFinite()) return std::nullopt;
  const CellIndex c = cell_of(point);
  const CellIndex b = block_of(c);
  if (last_entry_ == 0 || b != last_block_) {
    std::size_t slot = slot_of(b);
    if (slot == npos) {
      if (!cover(b)) return std::nullopt;
      slot = slot_of(b);
    }
    if (index_[slot] == 0) {
      blocks_.emplace_back();
      summaries_.emplace_back();
      index_[slot] = static_cast<std::uint32_t>(blocks_.size());
      const auto column =
          static_cast<std::size_t>((b[0] - box_lo_[0]) * box_size_[1] + (b[1] - box_lo_[1]));
      const auto z_at = static_cast<std::size_t>(b[2] - box_lo_[2]);
      column_bits_[column * column_words_ + z_at / 64] |= std::uint64_t{1} << (z_at % 64);
    }
    last_block_ = b;
    last_entry_ = index_[slot];  // a block keeps its entry when cover() re-lays the index
  }
  const std::uint32_t entry = last_entry_;
  BlockSummary& summary = summaries_[entry - 1];
  const unsigned bit = static_cast<unsigned>(
      ((c[0] - b[0] * kBlock) * kBlock + (c[1] - b[1] * kBlock)) * kBlock + (c[2] - b[2] * kBlock));
  const Vector3d in_cell = (point - origin_of(c)) * (kSub / cell_);
  const auto sub_of = [](double v) {
    return std::clamp(floor_to_int(v), std::int64_t{0}, std::int64_t{kSub - 1});
  };
  const std::array<std::int64_t, 3> sub{sub_of(in_cell.x()), sub_of(in_cell.y()),
                                        sub_of(in_cell.z())};
  summary.occupied |= std::uint64_t{1} << bit;
  bool grown = false;
  for (std::size_t k = 0; k < 3; ++k) {
    const auto in_block = static_cast<std::uint8_t>((c[k] - b[k] * kBlock) * kSub + sub[k]);
    grown = grown || in_block < summary.lo[k] || in_block > summary.hi[k];
    summary.lo[k] = std::min(summary.lo[k], in_block);
    summary.hi[k] = std::max(summary.hi[k], in_block);
  }
  if (grown) {
    const double sub_mm = cell_ / kSub;
    const Vector3d first = origin_of({b[0] * kBlock, b[1] * kBlock, b[2] * kBlock});
    double norm2 = 0.0;
    for (std::size_t k = 0; k < 3; ++k) {
      summary.extent[k] = 0.5 * sub_mm * static_cast<double>(summary.hi[k] - summary.lo[k]);
      summary.centre[k] = first[static_cast<Eigen::Index>(k)] +
                          sub_mm * (static_cast<double>(summary.lo[k]) + 0.5) + summary.extent[k];
      norm2 += summary.extent[k] * summary.extent[k];
    }
    summary.extent_norm = std::sqrt(norm2);
  }
  if (size_ == 0) {
    lo_ = hi_ = c;
  } else {
    for (std::size_t k = 0; k < 3; ++k) {
      lo_[k] = std::min(lo_[k], c[k]);
      hi_[k] = std::max(hi_[k], c[k]);
    }
  }
  ++size_;
  return SubcellBit{entry - 1, static_cast<std::uint32_t>(bit * kSub + sub[0]),
                    std::uint64_t{1} << (sub[1] * kSub + sub[2])};
}

std::size_t PrintedVolume::held_bytes() const {
  return index_.capacity() * sizeof(std::uint32_t) +
         column_bits_.capacity() * sizeof(std::uint64_t) +
         hal::huge_page_rounded(blocks_.capacity() * sizeof(Block)) +
         summaries_.capacity() * sizeof(BlockSummary);
}

std::size_t PrintedVolume::max_held_bytes(const Vector3d& extent_mm) const {
  // Points within the extent occupy at most ceil(extent / block) + 1 blocks a side (a box
  // need not start on a block boundary); the index covers them with kSlack (4) more a side;
  // blocks_ may have up to twice its blocks' room reserved by its growth, in whole huge pages
  // from one up; the column bits take a word per 64 slots of a column, rounded up.
  std::size_t blocks = 1, slots = 1;
  for (int k = 0; k < 3; ++k) {
    const auto side = static_cast<std::size_t>(std::ceil(extent_mm[k] / (kBlock * cell_))) + 1;
    blocks *= side;
    slots *= side + 8;
  }
  const std::size_t column_height =
      static_cast<std::size_t>(std::ceil(extent_mm[2] / (kBlock * cell_))) + 1 + 8;
  const std::size_t column_words = slots / column_height * ((column_height + 63) / 64);
  return slots * sizeof(std::uint32_t) + column_words * sizeof(std::uint64_t) +
         hal::huge_page_rounded(2 * blocks * sizeof(Block)) + 2 * blocks * sizeof(BlockSummary);
}

bool PrintedVolume::head_touches(const profile::HeadModel& head, const Vector3d& tip,
                                 const Vector3d& axis, double ignore_below_mm) const {
  return touching_point(HeadSolid(head), tip, axis, ignore_below_mm).has_value();
}

std::optional<Vector3d> PrintedVolume::touching_point(const profile::HeadModel& head,
                                                      const Vector3d& tip, const Vector3d& axis,
                                                      double ignore_below_mm) const {
  return touching_point(HeadSolid(head), tip, axis, ignore_below_mm);
}

bool PrintedVolume::head_touches(const HeadSolid& head, const Vector3d& tip, const Vector3d& axis,
                                 double ignore_below_mm) const {
  return touching_point(head, tip, axis, ignore_below_mm).has_value();
}

std::optional<Vector3d> PrintedVolume::touching_point(const HeadSolid& solid, const Vector3d& tip,
                                                      const Vector3d& axis,
                                                      double ignore_below_mm) const {
  const profile::HeadModel& head = solid.model;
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
  const double slope = solid.slope;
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
  // Where the cells left reach less high along the axis than the head, the box of what may
  // touch there is smaller: a subcell the exact test below reports has its centre c at
  // h_lo - along <= h(c) <= top + along (top: the most h over those cells' extent; along, across:
  // its reach, as below) and at most max(nozzle_radius + across, R(h) + across / cone_scale)
  // from the axis. That radius is convex in h, so all such centres lie in the frustum between
  // the end disks, and its box keeps every cell (of those left) that one can lie in: the walk
  // below visits the same reported subcells in the same order, and skips only cells without.
  // (margin: far above the rounding of these figures.)
  {
    const double reach_along = 0.5 * (cell_ / kSub) * a.lpNorm<1>() * (1.0 + 1e-6);
    const double reach_across = 0.5 * std::sqrt(3.0) * (cell_ / kSub) * (1.0 + 1e-6);
    const double margin = 1e-6 * (1.0 + tip.cwiseAbs().maxCoeff() + h_hi);
    for (int pass = 0; pass < 2; ++pass) {
      double top = 0.0;
      for (std::size_t k = 0; k < 3; ++k) {
        const auto m = static_cast<Eigen::Index>(k);
        const double near = cell_ * static_cast<double>(from[k]) - tip[m];
        const double far = cell_ * static_cast<double>(to[k] + 1) - tip[m];
        top += std::max(a[m] * near, a[m] * far);
      }
      const double h_end = top + reach_along + margin;
      if (!(h_end < h_hi)) break;
      const auto radius_at = [&](double h) {
        return std::max(head.nozzle_radius_mm + reach_across,
                        upper_radius(head, h, slope) + reach_across / solid.cone_scale) +
               margin;
      };
      const double h_start = h_lo - reach_along - margin;
      const Vector3d start = tip + h_start * a, end = tip + h_end * a;
      const Vector3d low =
          (start - radius_at(h_start) * spread).cwiseMin(end - radius_at(h_end) * spread);
      const Vector3d high =
          (start + radius_at(h_start) * spread).cwiseMax(end + radius_at(h_end) * spread);
      const CellIndex low_cell = cell_of(low), high_cell = cell_of(high);
      for (std::size_t k = 0; k < 3; ++k) {
        from[k] = std::max(from[k], low_cell[k]);
        to[k] = std::min(to[k], high_cell[k]);
        if (from[k] > to[k]) return std::nullopt;
      }
    }
  }

  // In a point's meridian plane (h along the axis, r from it) the solid lies within the slab
  // h_lo < h <= h_hi and within the union of the upper part, r <= radius +
  // (h - nozzle_length)·slope with h >= nozzle_length, and the nozzle, r <= nozzle_radius with
  // h <= nozzle_length. The distance to that union (each part's bounded below by the larger
  // of the distances to its two half-planes) bounds the distance to the solid from below;
  // 3D distances are at least meridian ones.
  const double cone_scale = solid.cone_scale;
  // For a box about `centre`: `along` is how far it reaches along the axis (exactly, half
  // its edge times |a|₁) and `across` how far in any direction (half its diagonal). True
  // (nothing in the box is inside the solid) when the bound is positive; the slab at >= 0
  // decides alone.
  const double nozzle_length = head.nozzle_length_mm, nozzle_radius = head.nozzle_radius_mm;
  const auto box_clear = [&](const Vector3d& centre, double along, double across)
      __attribute__((always_inline)) {
    const Vector3d d = centre - tip;
    const double h = d.dot(a);
    const double slab = std::max(h_lo - (h + along), (h - along) - h_hi);
    if (slab >= 0.0) return slab > 0.0;
    const double q = std::max(0.0, d.squaredNorm() - h * h);
    const double radius = upper_radius(head, h, slope);
    const double r = std::sqrt(q);
    const double upper_bound = std::max((r - radius) * cone_scale, nozzle_length - h);
    const double nozzle_bound = std::max(r - nozzle_radius, h - nozzle_length);
    return std::min(upper_bound, nozzle_bound) - across > 0.0;
  };
  // Blocks, then their occupied cells, then the cells' occupied subcells.
  const double sub_mm = cell_ / kSub;
  const double slack = 1.0 + 1e-6;
  const double sub_across = 0.5 * std::sqrt(3.0) * sub_mm * slack;
  const double sub_along = 0.5 * sub_mm * a.lpNorm<1>() * slack;
  const double cell_across = kSub * sub_across, cell_along = kSub * sub_along;
  const Vector3d abs_a = a.cwiseAbs();
  const Vector3d half_sub = Vector3d::Constant(0.5 * sub_mm);
  const Vector3d half_cell = Vector3d::Constant(0.5 * cell_);
  // A subcell's h = (centre - tip)·a, the same sum term by term from a per-cell constant: only
  // to skip subcells clear of the slab by far more than the two sums can differ (1e-13 mm
  // here), the exact test decides everything else, so the result is that test's.
  constexpr double kSlabMargin = 1e-9;
  const Vector3d sub_step = sub_mm * a;
  const CellIndex block_from = block_of(from), block_to = block_of(to);
  // The occupied cells' bounds lie inside the indexed box: every slot is valid. A column's
  // slots from z_from to z_to are taken by its bits, occupied ones only, in order of z.
  const auto z_from = static_cast<std::size_t>(block_from[2] - box_lo_[2]);
  const auto z_to = static_cast<std::size_t>(block_to[2] - box_lo_[2]);
  const std::size_t word_from = z_from / 64, word_to = z_to / 64;
  const auto column_height = static_cast<std::size_t>(box_size_[2]);
  const std::uint64_t first_mask = ~std::uint64_t{0} << (z_from % 64);
  const std::uint64_t last_mask = ~std::uint64_t{0} >> (63 - z_to % 64);
  for (std::int64_t bx = block_from[0]; bx <= block_to[0]; ++bx) {
    std::size_t column =
        static_cast<std::size_t>((bx - box_lo_[0]) * box_size_[1] + (block_from[1] - box_lo_[1]));
    for (std::int64_t by = block_from[1]; by <= block_to[1]; ++by, ++column) {
      const std::uint64_t* column_bits = &column_bits_[column * column_words_];
      std::uint64_t occupied = column_bits[word_from] & first_mask;
      for (std::size_t word = word_from;; occupied = column_bits[++word]) {
        if (word == word_to) occupied &= last_mask;
        for (; occupied != 0; occupied &= occupied - 1) {
          const std::size_t z = word * 64 + static_cast<std::size_t>(std::countr_zero(occupied));
          const std::uint32_t entry = index_[column * column_height + z];
          const std::int64_t bz = box_lo_[2] + static_cast<std::int64_t>(z);
          const CellIndex first{bx * kBlock, by * kBlock, bz * kBlock};
          const BlockSummary& block = summaries_[entry - 1];
          // The box of the block's occupied subcell centres, half extent `extent`: a subcell
          // in it reaches at most extent·|a| + sub_along along the axis and |extent| +
          // sub_across from its centre, so when that box is clear each of them is.
          // (Rounding in that box's figures is far inside the slack.)
          const Vector3d extent(block.extent[0], block.extent[1], block.extent[2]);
          if (box_clear(Vector3d(block.centre[0], block.centre[1], block.centre[2]),
                        extent.dot(abs_a) * slack + sub_along,
                        block.extent_norm * slack + sub_across)) {
            continue;
          }
          // Its occupied cells within the bounding box, by a mask per coordinate rather than a
          // test per cell (a block at the box's edge often holds many cells outside it).
          std::uint64_t in_box = block.occupied;
          for (std::size_t k = 0; k < 3; ++k) {
            in_box &= kCellsAlong[k][cells_in_range(std::max(from[k] - first[k], std::int64_t{0}),
                                                    std::min(to[k] - first[k], kBlock - 1))];
          }
          // The cells' lowest corners, as origin_of gives them (cell_ · index, per coordinate).
          std::array<std::array<double, kBlock>, 3> corner;
          for (std::size_t k = 0; k < 3; ++k) {
            for (std::size_t i = 0; i < static_cast<std::size_t>(kBlock); ++i) {
              corner[k][i] = cell_ * static_cast<double>(first[k] + static_cast<std::int64_t>(i));
            }
          }
          for (std::uint64_t cells = in_box; cells != 0; cells &= cells - 1) {
            const unsigned bit = static_cast<unsigned>(std::countr_zero(cells));
            const Vector3d origin(corner[0][bit >> 4], corner[1][(bit >> 2) & 3],
                                  corner[2][bit & 3]);
            if (box_clear(origin + half_cell, cell_along, cell_across)) continue;
            const double h_first = (origin + half_sub - tip).dot(a);
            for (std::size_t x = 0; x < static_cast<std::size_t>(kSub); ++x) {
              const double h_x = h_first + static_cast<double>(x) * sub_step.x();
              for (std::uint64_t subs = blocks_[entry - 1].sub[bit][x]; subs != 0;
                   subs &= subs - 1) {
                const unsigned s = static_cast<unsigned>(std::countr_zero(subs));
                const double h = h_x + static_cast<double>(s / kSub) * sub_step.y() +
                                 static_cast<double>(s % kSub) * sub_step.z();
                if (h_lo - (h + sub_along) >= kSlabMargin ||
                    (h - sub_along) - h_hi >= kSlabMargin) {
                  continue;
                }
                const Vector3d centre =
                    origin + half_sub +
                    sub_mm * Vector3d(static_cast<double>(x), static_cast<double>(s / kSub),
                                      static_cast<double>(s % kSub));
                if (!box_clear(centre, sub_along, sub_across)) return centre;
              }
            }
          }
        }
        if (word == word_to) break;
      }
    }
  }
  return std::nullopt;
}

}  // namespace trunnion::planner
