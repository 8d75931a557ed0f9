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
#include <unordered_map>
#include <unordered_set>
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

// Printed points hashed on a uniform grid.
//
// Storage: an unordered_map from a packed cell key to the cell's points, as floats. The
// planner adds every printed waypoint, one at a time and interleaved with queries, so a
// sorted vector would need a merge of the whole job per layer (O(points × layers) moves:
// 75 M for a 300,000-point, 250-layer job) and a binary search per cell looked up; a hash of
// cells appends in O(1) and finds a cell in O(1). A point is kept as a float offset from its
// cell's corner (12 bytes; within a 2 mm cell to about 0.1 nm, wherever the cell is). With the
// default 2 mm cells a printed shell puts tens of points in a cell, so the per-cell overhead (node,
// key, vector header, about 80 bytes) stays below the points' own size: 300,000 points take
// about 4–6 MB.
class PrintedVolume {
 public:
  explicit PrintedVolume(double cell_mm = 2.0);

  void add(const Eigen::Vector3d& point);
  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  double cell_mm() const { return cell_; }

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
  static std::uint64_t key_of(const CellIndex& c);

  // Blocks of kBlock³ cells that hold any point: a query tests a block before its cells, so
  // empty space (above the part, where most of the head is) costs one test per block.
  static constexpr std::int64_t kBlock = 4;

  double cell_;
  // Each point as its offset from its cell's origin: exact cell, float error ~1e-7 mm.
  std::unordered_map<std::uint64_t, std::vector<Eigen::Vector3f>> cells_;
  std::unordered_set<std::uint64_t> blocks_;
  std::size_t size_ = 0;
  // The occupied cells' bounds: a query never visits a cell outside them.
  CellIndex lo_{0, 0, 0};
  CellIndex hi_{-1, -1, -1};
};

}  // namespace trunnion::planner
