#include "planner/collision.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>

#include "motion/rounding.hpp"

// The box tests' loops, compiled twice: for AVX2 (four doubles a vector) and for any x86-64
// (SSE2, two), the first taken where the processor has it. The same operations in the same
// order on each element, and neither may contract a product and a sum into one rounding (no
// FMA in either target; ISO C++ mode keeps -ffp-contract off), so both give the same bits.
// (Clang wants it on a function's definition before any use.)
#if defined(__x86_64__) && defined(__GNUC__)
#define TRUNNION_AVX2_CLONES [[gnu::target_clones("avx2", "default")]]
#else
#define TRUNNION_AVX2_CLONES
#endif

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

// A stamp for a volume's contents: never the same twice in a process.
std::uint64_t next_stamp() {
  static std::atomic<std::uint64_t> last{0};
  return ++last;
}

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

PrintedVolume::PrintedVolume(double cell_mm)
    : cell_(cell_mm > 0.0 ? cell_mm : 2.0), stamp_(next_stamp()) {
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
  // floor(v / 4): C++20's >> on a negative value is the arithmetic shift, which rounds down
  // (a division rounds toward zero and needed a branch on the sign).
  static_assert(kBlock == 4);
  return {c[0] >> 2, c[1] >> 2, c[2] >> 2};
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
  stamp_ = next_stamp();  // place() may have changed the index and summaries, even on refusal
  if (bit) set(*bit);
  return bit.has_value();
}

// A layer's bits are found first and written after: finding them reads the index and the
// summaries (small, cached), writing them reads each point's subcell word, which the layer
// last touched a layer ago (a cache miss a point). Written in a loop of their own, the misses
// overlap, with the words prefetched a few points ahead. The order of the writes changes
// nothing (each ORs a bit); the blocks are allocated in the points' order, as add() would.
void PrintedVolume::add(std::span<const Vector3d> points, std::vector<std::size_t>& not_added) {
  stamp_ = next_stamp();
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
         huge_page_rounded(blocks_.capacity() * sizeof(Block)) +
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
         huge_page_rounded(2 * blocks * sizeof(Block)) + 2 * blocks * sizeof(BlockSummary);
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

// In a point's meridian plane (h along the axis, r from it) the solid lies within the slab
// h_lo < h <= h_hi and within the union of the upper part, r <= radius +
// (h - nozzle_length)·slope with h >= nozzle_length, and the nozzle, r <= nozzle_radius with
// h <= nozzle_length. The distance to that union (each part's bounded below by the larger
// of the distances to its two half-planes) bounds the distance to the solid from below;
// 3D distances are at least meridian ones.
struct PrintedVolume::Query {
  Vector3d tip, a;
  double h_lo, h_hi;
  CellIndex from, to;  // the cells a touching subcell may lie in
  double radius, slope, cone_scale, nozzle_length, nozzle_radius;
  double sub_mm;
  // Reaches of a subcell and a cell about their centres: along the axis (exactly, half the
  // edge times |a|₁) and in any direction (half the diagonal), with a relative slack far
  // above the rounding of the figures they are compared with.
  static constexpr double kSlack = 1.0 + 1e-6;
  double sub_along, sub_across, cell_along, cell_across;
  Vector3d abs_a, half_sub, half_cell, sub_step;

  // For a box about (cx, cy, cz) reaching `along` along the axis and `across` in any
  // direction, a lower bound on its distance from the solid: it is clear when this is
  // positive. The greater of the slab's bound and the radius rule's (positive when either
  // is, for finite inputs), term by term without a branch: whether the slab clears a box is
  // a coin toss, and in a loop over many boxes (HeadSweep) this vectorises.
  [[gnu::always_inline]] double margin(double cx, double cy, double cz, double along,
                                       double across) const {
    const double dx = cx - tip.x(), dy = cy - tip.y(), dz = cz - tip.z();
    const double h = dx * a.x() + dy * a.y() + dz * a.z();
    const double slab = std::max(h_lo - (h + along), (h - along) - h_hi);
    const double q = std::max(0.0, (dx * dx + dy * dy + dz * dz) - h * h);
    const double r = std::sqrt(q);
    const double upper_bound = std::max((r - upper_radius(h)) * cone_scale, nozzle_length - h);
    const double nozzle_bound = std::max(r - nozzle_radius, h - nozzle_length);
    return std::max(slab, std::min(upper_bound, nozzle_bound) - across);
  }
  [[gnu::always_inline]] double clearance(const Vector3d& centre, double along,
                                          double across) const {
    return margin(centre.x(), centre.y(), centre.z(), along, across);
  }
  double upper_radius(double h) const { return radius + (h - nozzle_length) * slope; }
  // A block's occupied box: its subcell centres' box (centre, half extent) and a subcell's
  // reach about them; `across` is |extent| · kSlack + sub_across.
  [[gnu::always_inline]] double block_margin(double cx, double cy, double cz, double ex, double ey,
                                             double ez, double across) const {
    return margin(cx, cy, cz,
                  (ex * abs_a.x() + ey * abs_a.y() + ez * abs_a.z()) * kSlack + sub_along, across);
  }
  // A block's occupied box's reach in any direction about its centre.
  double block_across(const BlockSummary& block) const {
    return block.extent_norm * kSlack + sub_across;
  }
  bool block_clear(const BlockSummary& block) const {
    return block_margin(block.centre[0], block.centre[1], block.centre[2], block.extent[0],
                        block.extent[1], block.extent[2], block_across(block)) > 0.0;
  }
};

[[gnu::always_inline]] inline std::optional<PrintedVolume::Query> PrintedVolume::prepare(
    const HeadSolid& solid, const Vector3d& tip, const Vector3d& axis,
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

  Query q;
  q.tip = tip;
  q.a = a;
  q.h_lo = h_lo;
  q.h_hi = h_hi;
  q.from = from;
  q.to = to;
  q.radius = head.radius_mm;
  q.slope = slope;
  q.cone_scale = solid.cone_scale;
  q.nozzle_length = head.nozzle_length_mm;
  q.nozzle_radius = head.nozzle_radius_mm;
  q.sub_mm = cell_ / kSub;
  q.sub_across = 0.5 * std::sqrt(3.0) * q.sub_mm * Query::kSlack;
  q.sub_along = 0.5 * q.sub_mm * a.lpNorm<1>() * Query::kSlack;
  q.cell_across = kSub * q.sub_across;
  q.cell_along = kSub * q.sub_along;
  q.abs_a = a.cwiseAbs();
  q.half_sub = Vector3d::Constant(0.5 * q.sub_mm);
  q.half_cell = Vector3d::Constant(0.5 * cell_);
  q.sub_step = q.sub_mm * a;
  return q;
}

template <class Visit>
[[gnu::always_inline]] inline bool PrintedVolume::for_each_occupied_block(
    const CellIndex& block_from, const CellIndex& block_to, Visit&& visit) const {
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
          const CellIndex block{bx, by, box_lo_[2] + static_cast<std::int64_t>(z)};
          if (visit(index_[column * column_height + z], block)) return true;
        }
        if (word == word_to) break;
      }
    }
  }
  return false;
}

TRUNNION_AVX2_CLONES
void PrintedVolume::cell_margins(const Query& q, std::size_t count,
                                 const double* __restrict centre_x,
                                 const double* __restrict centre_y,
                                 const double* __restrict centre_z, double* __restrict margins) {
  for (std::size_t i = 0; i < count; ++i) {
    margins[i] = q.margin(centre_x[i], centre_y[i], centre_z[i], q.cell_along, q.cell_across);
  }
}

// A block is tested by the box of its occupied subcell centres: a subcell in it reaches at most
// extent·|a| + sub_along along the axis and |extent| + sub_across from its centre, so when
// that box is clear each of them is. (Rounding in that box's figures is far inside the
// slack.) Then its occupied cells, then their occupied subcells.
[[gnu::always_inline]] inline std::optional<Vector3d> PrintedVolume::touching_block(
    const Query& q, std::uint32_t entry, const CellIndex& block) const {
  if (q.block_clear(summaries_[entry - 1])) return std::nullopt;
  return touching_cells(q, entry, block);
}

// A block's occupied cells inside the query's cells (none for a block outside them), then
// their occupied subcells.
[[gnu::always_inline]] inline std::optional<Vector3d> PrintedVolume::touching_cells(
    const Query& q, std::uint32_t entry, const CellIndex& block) const {
  const BlockSummary& summary = summaries_[entry - 1];
  const CellIndex first{block[0] * kBlock, block[1] * kBlock, block[2] * kBlock};
  // Its occupied cells within the bounding box, by a mask per coordinate rather than a test
  // per cell (a block at the box's edge often holds many cells outside it).
  std::uint64_t in_box = summary.occupied;
  for (std::size_t k = 0; k < 3; ++k) {
    in_box &= kCellsAlong[k][cells_in_range(std::max(q.from[k] - first[k], std::int64_t{0}),
                                            std::min(q.to[k] - first[k], kBlock - 1))];
  }
  // The cells' lowest corners, as origin_of gives them (cell_ · index, per coordinate).
  std::array<std::array<double, kBlock>, 3> corner;
  for (std::size_t k = 0; k < 3; ++k) {
    for (std::size_t i = 0; i < static_cast<std::size_t>(kBlock); ++i) {
      corner[k][i] = cell_ * static_cast<double>(first[k] + static_cast<std::int64_t>(i));
    }
  }
  // A subcell's h = (centre - tip)·a, the same sum term by term from a per-cell constant: only
  // to skip subcells clear of the slab by far more than the two sums can differ (1e-13 mm
  // here), the exact test decides everything else, so the result is that test's.
  constexpr double kSlabMargin = 1e-9;
  // The cells' tests in one loop without branches (it vectorises; which cells clear is hard
  // to predict), on their centres gathered first; then the subcells of the cells not clear
  // (about one in twenty), in the same order as the cells.
  std::array<double, 64> centre_x, centre_y, centre_z, margins;
  std::array<std::uint8_t, 64> bits;
  std::size_t count = 0;
  for (std::uint64_t cells = in_box; cells != 0; cells &= cells - 1, ++count) {
    const unsigned bit = static_cast<unsigned>(std::countr_zero(cells));
    centre_x[count] = corner[0][bit >> 4] + q.half_cell.x();
    centre_y[count] = corner[1][(bit >> 2) & 3] + q.half_cell.y();
    centre_z[count] = corner[2][bit & 3] + q.half_cell.z();
    bits[count] = static_cast<std::uint8_t>(bit);
  }
  cell_margins(q, count, centre_x.data(), centre_y.data(), centre_z.data(), margins.data());
  std::uint64_t not_clear = 0;
  for (std::size_t i = 0; i < count; ++i) {
    not_clear |= static_cast<std::uint64_t>(!(margins[i] > 0.0)) << i;
  }
  for (; not_clear != 0; not_clear &= not_clear - 1) {
    const unsigned bit = bits[static_cast<std::size_t>(std::countr_zero(not_clear))];
    const Vector3d origin(corner[0][bit >> 4], corner[1][(bit >> 2) & 3], corner[2][bit & 3]);
    const double h_first = (origin + q.half_sub - q.tip).dot(q.a);
    // Its rows (subcell x) that hold anything, as bits: a cell holds a few subcells, and a
    // branch on each of its eight rows was hard to predict.
    const std::array<std::uint64_t, 8>& rows = blocks_[entry - 1].sub[bit];
    unsigned filled = 0;
    for (unsigned x = 0; x < static_cast<unsigned>(kSub); ++x) {
      filled |= static_cast<unsigned>(rows[x] != 0) << x;
    }
    for (; filled != 0; filled &= filled - 1) {
      const auto x = static_cast<std::size_t>(std::countr_zero(filled));
      const double h_x = h_first + static_cast<double>(x) * q.sub_step.x();
      for (std::uint64_t subs = rows[x]; subs != 0; subs &= subs - 1) {
        const unsigned s = static_cast<unsigned>(std::countr_zero(subs));
        const double h = h_x + static_cast<double>(s / kSub) * q.sub_step.y() +
                         static_cast<double>(s % kSub) * q.sub_step.z();
        if (q.h_lo - (h + q.sub_along) >= kSlabMargin ||
            (h - q.sub_along) - q.h_hi >= kSlabMargin) {
          continue;
        }
        const Vector3d centre =
            origin + q.half_sub +
            q.sub_mm * Vector3d(static_cast<double>(x), static_cast<double>(s / kSub),
                                static_cast<double>(s % kSub));
        if (!(q.clearance(centre, q.sub_along, q.sub_across) > 0.0)) return centre;
      }
    }
  }
  return std::nullopt;
}

std::optional<Vector3d> PrintedVolume::touching_point(const HeadSolid& solid, const Vector3d& tip,
                                                      const Vector3d& axis,
                                                      double ignore_below_mm) const {
  const std::optional<Query> prepared = prepare(solid, tip, axis, ignore_below_mm);
  if (!prepared) return std::nullopt;
  const Query& q = *prepared;
  // Blocks, then their occupied cells, then the cells' occupied subcells.
  std::optional<Vector3d> found;
  for_each_occupied_block(block_of(q.from), block_of(q.to),
                          [&](std::uint32_t entry, const CellIndex& block) {
                            found = touching_block(q, entry, block);
                            return found.has_value();
                          });
  return found;
}

HeadSweep::HeadSweep(const HeadSolid& head) : head_(head) {}

TRUNNION_AVX2_CLONES
void HeadSweep::block_margins(const PrintedVolume::Query& q) {
  const std::size_t n = listed_.size();
  const double* __restrict cx = centre_x_.data();
  const double* __restrict cy = centre_y_.data();
  const double* __restrict cz = centre_z_.data();
  const double* __restrict ex = extent_x_.data();
  const double* __restrict ey = extent_y_.data();
  const double* __restrict ez = extent_z_.data();
  const double* __restrict across = across_.data();
  double* __restrict margins = margins_.data();
  for (std::size_t i = 0; i < n; ++i) {
    margins[i] = q.block_margin(cx[i], cy[i], cz[i], ex[i], ey[i], ez[i], across[i]);
  }
}

bool HeadSweep::touches(const PrintedVolume& volume, const Vector3d& tip, const Vector3d& axis,
                        double ignore_below_mm) {
  using Query = PrintedVolume::Query;
  using CellIndex = PrintedVolume::CellIndex;
  const std::optional<Query> prepared = volume.prepare(head_, tip, axis, ignore_below_mm);
  if (!prepared) return false;
  const Query& q = *prepared;
  const CellIndex block_from = PrintedVolume::block_of(q.from);
  const CellIndex block_to = PrintedVolume::block_of(q.to);
  bool listed = volume.stamp() == stamp_;
  for (std::size_t k = 0; k < 3; ++k) {
    listed = listed && list_from_[k] <= block_from[k] && block_to[k] <= list_to_[k];
  }
  if (!listed) {
    stamp_ = volume.stamp();
    list_from_ = block_from;
    list_to_ = block_to;
    listed_.clear();
    volume.for_each_occupied_block(block_from, block_to,
                                   [this](std::uint32_t entry, const CellIndex& block) {
                                     listed_.push_back({block, entry});
                                     return false;
                                   });
    const std::size_t n = listed_.size();
    for (std::vector<double>* column : columns_of(*this)) column->resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      const PrintedVolume::BlockSummary& summary = volume.summaries_[listed_[i].entry - 1];
      centre_x_[i] = summary.centre[0];
      centre_y_[i] = summary.centre[1];
      centre_z_[i] = summary.centre[2];
      extent_x_[i] = summary.extent[0];
      extent_y_[i] = summary.extent[1];
      extent_z_[i] = summary.extent[2];
      across_[i] = q.block_across(summary);
    }
  }
  // The plain query's block test on every listed block at once (one loop without branches,
  // vectorised), then the cells of those that did not clear. A listed block outside this
  // query's box has no cells inside the query's cells, so it can never touch: the answer is
  // the plain query's, which tests only the blocks inside.
  const std::size_t n = listed_.size();
  margins_.resize(n);
  block_margins(q);
  const double* margins = margins_.data();
  for (std::size_t i = 0; i < n; ++i) {
    if (!(margins[i] > 0.0) && volume.touching_cells(q, listed_[i].entry, listed_[i].block)) {
      return true;
    }
  }
  return false;
}

std::size_t HeadSweep::held_bytes() const {
  std::size_t bytes =
      listed_.capacity() * sizeof(ListedBlock) + margins_.capacity() * sizeof(double);
  for (const std::vector<double>* column : columns_of(*this)) {
    bytes += column->capacity() * sizeof(double);
  }
  return bytes;
}

}  // namespace trunnion::planner
