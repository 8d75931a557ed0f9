// The print head against what has been printed: a pure module, no I/O (docs/collision.md).
//
// Frame. Everything is in the PART frame. On a table-table machine the head is fixed and the
// part moves under it, so in the part frame the head is a solid of revolution about the
// realised nozzle axis with its apex at the tip (profile::HeadModel). Printed material never
// moves in this frame, so it is recorded once, as points.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "machine_profiles/profile.hpp"
#include "planner/huge_pages.hpp"

namespace trunnion::planner {

// The head's radius at height h above the tip along its axis (h may be any value; the solid
// holds only ignore_below < h <= height_mm).
double head_radius_at(const profile::HeadModel& head, double h_mm);

// The head model with what every query needs from it computed once: tan of the half angle
// and the cone's distance scale (tan alone was about a thirtieth of a bunnyHead query).
struct HeadSolid {
  explicit HeadSolid(const profile::HeadModel& head);
  profile::HeadModel model;
  double slope;       // how fast the radius grows above the nozzle: tan(half_angle), 0 cylinder
  double cone_scale;  // 1 / sqrt(1 + slope²): the cone's half-plane distance per unit of radius
};

// One waypoint where the head touched printed material, for the plan report.
struct HeadCollision {
  std::size_t layer_index = 0;  // Layer::index
  int source_line = 0;          // Waypoint::source_line
};
// How many of them the plan statistics keep (the count is always complete).
inline constexpr std::size_t kReportedHeadCollisions = 20;

// What has been printed, as occupancy on a uniform grid: cells of `cell_mm`, each split into
// 8 × 8 × 8 subcells of cell_mm / 8 (0.25 mm in the planner) with one bit each, cells grouped
// in blocks of 4 × 4 × 4.
//
// Bounded memory: a point only sets a bit, so what the volume holds is bounded by the space
// the print occupies (at most the build volume), not by how many points or layers went into
// it: a block takes 4 kB (64 cells of 64 bytes, and 72 bytes of summary) and the dense index over
// the box of occupied blocks 4 bytes a block, and a bit a block for its columns' masks
// (docs/collision.md). Points were kept one by one
// before (12 bytes each, about 9 MB a million waypoints, growing with every layer).
//
// Conservative: a subcell counts as touching when it may meet the head solid (along the axis
// by its exact extent, across it by the ball through its corners), so every printed point
// inside the solid is found, and a touch means a printed point within `resolution_mm()` (the
// subcell's diagonal) of the solid.
//
// A query walks the blocks of the head solid's bounding box by index (the occupied ones, by
// their columns' masks), skips empty blocks,
// cells and subcells by their bits, and tests what is left by a lower bound on its distance
// from the solid, coarse to fine. A hash of cells, as before, cost a probe per block and cell
// in the box; the bits make empty space free.
class PrintedVolume {
 public:
  explicit PrintedVolume(double cell_mm = 2.0);

  // False, with nothing recorded, for a point that is not finite or so far from the others
  // that the index over them would pass kMaxIndex blocks (about 1.3 m across with 2 mm cells).
  bool add(const Eigen::Vector3d& point);
  // The same for many points (a layer's): the same volume as adding them one by one in this
  // order, cheaper. Appends to `not_added` the index of each point add() would refuse, in order.
  void add(std::span<const Eigen::Vector3d> points, std::vector<std::size_t>& not_added);
  std::size_t size() const { return size_; }  // points added
  bool empty() const { return size_ == 0; }
  double cell_mm() const { return cell_; }
  // How far outside the head solid a printed point may be and still count as touching.
  double resolution_mm() const { return std::sqrt(3.0) * cell_ / kSub; }
  // What the volume holds on the heap, in bytes (capacities, not sizes).
  std::size_t held_bytes() const;
  // The most it can hold for points within a box of this size (mm), whatever their number.
  std::size_t max_held_bytes(const Eigen::Vector3d& extent_mm) const;

  // True when printed material lies inside the head solid with its apex at `tip` and its axis
  // along `axis` (normalised here), ignoring what lies within `ignore_below_mm` of the tip
  // along the axis: the bead being printed and the layer under it touch the nozzle by design.
  // Conservative to resolution_mm(), see above.
  bool head_touches(const profile::HeadModel& head, const Eigen::Vector3d& tip,
                    const Eigen::Vector3d& axis, double ignore_below_mm) const;

  // The same query, returning the centre of an occupied subcell that touches (the first
  // found, not the deepest), for messages and tests.
  std::optional<Eigen::Vector3d> touching_point(const profile::HeadModel& head,
                                                const Eigen::Vector3d& tip,
                                                const Eigen::Vector3d& axis,
                                                double ignore_below_mm) const;
  // The same two for a head prepared once (the planner's: the same answers, less per query).
  bool head_touches(const HeadSolid& head, const Eigen::Vector3d& tip, const Eigen::Vector3d& axis,
                    double ignore_below_mm) const;
  std::optional<Eigen::Vector3d> touching_point(const HeadSolid& head, const Eigen::Vector3d& tip,
                                                const Eigen::Vector3d& axis,
                                                double ignore_below_mm) const;

  // Changes whenever a point is added, to a value no volume has had before: what a HeadSweep
  // keeps about a volume is current while the volume's stamp is the one it saw.
  std::uint64_t stamp() const { return stamp_; }

 private:
  friend class HeadSweep;
  using CellIndex = std::array<std::int64_t, 3>;
  struct Query;  // what one query needs, prepared once (collision.cpp)
  std::optional<Query> prepare(const HeadSolid& head, const Eigen::Vector3d& tip,
                               const Eigen::Vector3d& axis, double ignore_below_mm) const;
  // Calls visit(entry, block) for each occupied block from block_from to block_to, in order of
  // x, y, z, until it returns true; true when one did.
  template <class Visit>
  bool for_each_occupied_block(const CellIndex& block_from, const CellIndex& block_to,
                               Visit&& visit) const;
  // The first subcell of a block (blocks_[entry - 1], at `block`) that touches: its box
  // test, then touching_cells.
  std::optional<Eigen::Vector3d> touching_block(const Query& query, std::uint32_t entry,
                                                const CellIndex& block) const;
  // The same without the block's box test (nothing when the block lies outside the query's
  // cells).
  std::optional<Eigen::Vector3d> touching_cells(const Query& query, std::uint32_t entry,
                                                const CellIndex& block) const;
  // Query::margin of `count` cells about these centres into `margins` (a cell's reach).
  static void cell_margins(const Query& query, std::size_t count, const double* __restrict centre_x,
                           const double* __restrict centre_y, const double* __restrict centre_z,
                           double* __restrict margins);
  CellIndex cell_of(const Eigen::Vector3d& p) const;
  Eigen::Vector3d origin_of(const CellIndex& c) const;  // the cell's lowest corner
  static CellIndex block_of(const CellIndex& c);        // the block holding a cell
  // Index of block b in index_, or npos when b lies outside the indexed box.
  std::size_t slot_of(const CellIndex& b) const;
  bool cover(const CellIndex& b);  // grows the indexed box to hold block b
  // floor(v / cell_) as an integer, exactly that (by a product where 1 / cell_ is exact).
  std::int64_t cell_coordinate(double v) const;

  static constexpr std::int64_t kBlock = 4;  // cells per block edge: 64 cells, one bit each
  static constexpr int kSub = 8;             // subcells per cell edge: 512, one bit each
  static constexpr std::size_t npos = static_cast<std::size_t>(-1);
  static constexpr std::size_t kMaxIndex = std::size_t{1} << 22;  // 16 MB of index at most

  // A block's subcell bits, and apart from them (a query reads the summaries of many blocks
  // and the bits of few) what a query tests first.
  struct Block {
    // Per cell, its subcells' bits: word x, bit (y·8 + z).
    std::array<std::array<std::uint64_t, 8>, 64> sub{};
  };
  struct BlockSummary {
    // The box of its occupied subcell centres, kept up to date by add(): its centre (mm,
    // part frame), half extent and the half extent's length.
    std::array<double, 3> centre{};
    std::array<double, 3> extent{};
    double extent_norm = 0.0;
    std::uint64_t occupied = 0;  // bit (x·16 + y·4 + z) per cell with anything in it
    // The same box in subcells from the block's lowest corner (0..31 a side; lo > hi while
    // empty).
    std::array<std::uint8_t, 3> lo{255, 255, 255};
    std::array<std::uint8_t, 3> hi{0, 0, 0};
  };

  // A point's bit, found and its block's summary and the bounds updated, not yet written.
  struct SubcellBit {
    std::uint32_t block;  // in blocks_
    std::uint32_t word;   // cell · 8 + subcell x, in the block's sub
    std::uint64_t bit;
  };
  std::optional<SubcellBit> place(const Eigen::Vector3d& point);
  void set(const SubcellBit& s) { blocks_[s.block].sub[s.word / 8][s.word % 8] |= s.bit; }

  double cell_;
  // 1 / cell_ when that is exact (cell_ a power of two): v · it is then v / cell_ to the bit.
  double inverse_cell_ = 0.0;
  // 4 kB each, a few cache lines of each read per query: on huge pages (planner/huge_pages.hpp).
  std::vector<Block, HugePageAllocator<Block>> blocks_;
  std::vector<BlockSummary> summaries_;  // one per block, in the same order
  // The indexed box of blocks: index_ holds 1 + the block's position in blocks_, 0 for none.
  CellIndex box_lo_{0, 0, 0};
  CellIndex box_size_{0, 0, 0};
  std::vector<std::uint32_t> index_;
  // Per column of the indexed box (block x, y), which of its slots hold a block: bit z % 64 of
  // its word z / 64, column_words_ words a column, so a query reads only occupied slots.
  std::vector<std::uint64_t> column_bits_;
  std::size_t column_words_ = 0;
  // The block the last point fell in (consecutive points mostly share one) and its entry.
  CellIndex last_block_{0, 0, 0};
  std::uint32_t last_entry_ = 0;
  std::size_t size_ = 0;
  std::uint64_t stamp_;
  // The occupied cells' bounds: a query never visits a cell outside them.
  CellIndex lo_{0, 0, 0};
  CellIndex hi_{-1, -1, -1};
};

// Head queries along a toolpath: PrintedVolume::head_touches's answers, for a sequence of
// queries each near the last on a volume that changes seldom (the planner adds a layer's
// points after planning it). It keeps the occupied blocks of the last box it walked the index
// for, and a query whose box lies inside that one tests those without walking the index again
// (on bunnyHead four queries in five): the block test over the whole list in one vectorised
// loop, then the cells of the few blocks not clear.
// Holds state between queries: one sweep a sequence of queries, not shared between threads.
class HeadSweep {
 public:
  explicit HeadSweep(const HeadSolid& head);
  bool touches(const PrintedVolume& volume, const Eigen::Vector3d& tip, const Eigen::Vector3d& axis,
               double ignore_below_mm);
  std::size_t held_bytes() const;  // on the heap, capacities

 private:
  using CellIndex = std::array<std::int64_t, 3>;
  struct ListedBlock {
    CellIndex block;
    std::uint32_t entry;  // its place in the volume's blocks, from 1
  };
  // margins_ for the listed blocks: Query::block_margin of each.
  void block_margins(const PrintedVolume::Query& query);
  HeadSolid head_;
  // The stamp of the volume the list was made for (a copy of that volume has the same stamp
  // and the same blocks), the box of blocks it covers and the occupied blocks in it, in the
  // order the index walk gives them.
  std::uint64_t stamp_ = 0;
  CellIndex list_from_{0, 0, 0}, list_to_{-1, -1, -1};
  std::vector<ListedBlock> listed_;
  // Their summaries' box figures, a column each (the block test's inputs), and per block the
  // last query's block test figure (Query::block_margin: clear when positive).
  std::vector<double> centre_x_, centre_y_, centre_z_, extent_x_, extent_y_, extent_z_, across_;
  // Those columns, of a sweep or a const one.
  template <class Sweep>
  static auto columns_of(Sweep& sweep) {
    return std::array{&sweep.centre_x_, &sweep.centre_y_, &sweep.centre_z_, &sweep.extent_x_,
                      &sweep.extent_y_, &sweep.extent_z_, &sweep.across_};
  }
  std::vector<double> margins_;
};

}  // namespace trunnion::planner
