// The print head against what has been printed: a pure module, no I/O (docs/collision.md).
//
// Frame. Everything is in the PART frame. On a table-table machine the head is fixed and the
// part moves under it, so in the part frame the head is a solid of revolution about the
// realised nozzle axis with its apex at the tip (profile::HeadModel). Printed material never
// moves in this frame, so it is recorded once, as points.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "machine_profiles/profile.hpp"

namespace trunnion::planner {

// The head's radius at height h above the tip along its axis (h may be any value; the solid
// holds only ignore_below < h <= height_mm).
double head_radius_at(const profile::HeadModel& head, double h_mm);

// One waypoint where the head touched printed material, for the plan report.
struct HeadCollision {
  std::size_t layer_index = 0;  // Layer::index
  int source_line = 0;          // Waypoint::source_line
};
// How many of them the plan statistics keep (the count is always complete).
inline constexpr std::size_t kReportedHeadCollisions = 20;

// Printed points on a uniform grid of cells, grouped in blocks of kBlock³ cells.
//
// Storage: a dense index over the box of blocks that hold points (grown, with some slack,
// when a point falls outside it), each occupied block with a bit per cell that holds points
// and each occupied cell's points as float offsets from its corner (12 bytes; within a 2 mm
// cell to about 0.1 nm, wherever the cell is). A query walks the blocks of the head solid's
// bounding box by index, skips empty blocks and empty cells by their bits, and tests only the
// occupied cells near the solid (docs/collision.md). A hash of cells found a cell in O(1)
// too, but every block and cell in the box cost a hash probe and a sphere test; the bits
// make empty space free.
class PrintedVolume {
 public:
  explicit PrintedVolume(double cell_mm = 2.0);

  // False, with nothing added, for a point that is not finite or so far from the others that
  // the index over them would pass kMaxIndex blocks (about 1.3 m across with 2 mm cells).
  bool add(const Eigen::Vector3d& point);
  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  double cell_mm() const { return cell_; }
  // What the volume holds on the heap, in bytes (capacities, not sizes).
  std::size_t held_bytes() const;

  // True when a printed point lies inside the head solid with its apex at `tip` and its axis
  // along `axis` (normalised here), ignoring points within `ignore_below_mm` of the tip along
  // the axis: the bead being printed and the layer under it touch the nozzle by design.
  bool head_touches(const profile::HeadModel& head, const Eigen::Vector3d& tip,
                    const Eigen::Vector3d& axis, double ignore_below_mm) const;

  // The same query, returning a printed point inside the solid (the first found, not the
  // deepest), for messages and tests.
  std::optional<Eigen::Vector3d> touching_point(const profile::HeadModel& head,
                                                const Eigen::Vector3d& tip,
                                                const Eigen::Vector3d& axis,
                                                double ignore_below_mm) const;

 private:
  using CellIndex = std::array<std::int64_t, 3>;
  CellIndex cell_of(const Eigen::Vector3d& p) const;
  Eigen::Vector3d origin_of(const CellIndex& c) const;  // the cell's lowest corner
  static CellIndex block_of(const CellIndex& c);        // the block holding a cell
  // Index of block b in index_, or npos when b lies outside the indexed box.
  std::size_t slot_of(const CellIndex& b) const;
  bool cover(const CellIndex& b);  // grows the indexed box to hold block b

  static constexpr std::int64_t kBlock = 4;  // cells per block edge: 64 cells, one bit each
  static constexpr std::size_t npos = static_cast<std::size_t>(-1);
  static constexpr std::size_t kMaxIndex = std::size_t{1} << 22;  // 16 MB of index at most

  struct Block {
    std::uint64_t occupied = 0;             // bit (x·16 + y·4 + z) per cell with points
    std::array<std::uint32_t, 64> cell{};   // index into points_ of each occupied cell
  };

  double cell_;
  std::vector<Block> blocks_;
  std::vector<std::vector<Eigen::Vector3f>> points_;  // per occupied cell, offsets from its corner
  // The indexed box of blocks: index_ holds 1 + the block's position in blocks_, 0 for none.
  CellIndex box_lo_{0, 0, 0};
  CellIndex box_size_{0, 0, 0};
  std::vector<std::uint32_t> index_;
  std::size_t size_ = 0;
  // The occupied cells' bounds: a query never visits a cell outside them.
  CellIndex lo_{0, 0, 0};
  CellIndex hi_{-1, -1, -1};
};

}  // namespace trunnion::planner
