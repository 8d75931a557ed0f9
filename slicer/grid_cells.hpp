// The cells of a uniform grid in space, keyed for a hash map: the slicer's nearest-segment
// searches (layer_toolpaths.cpp) and the slicing tests' measurements use the same cells.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>

namespace trunnion::planner {

struct GridCells {
  double size = 1.0;  // mm, the edge of a cell

  std::array<long, 3> of(const Eigen::Vector3d& p) const {
    return {static_cast<long>(std::floor(p.x() / size)),
            static_cast<long>(std::floor(p.y() / size)),
            static_cast<long>(std::floor(p.z() / size))};
  }
  // 21 bits a coordinate: cells within +-2^20 of the origin (over 1 km at 1 mm cells).
  static std::uint64_t key(long x, long y, long z) {
    return (static_cast<std::uint64_t>(x + (1 << 20)) << 42) |
           (static_cast<std::uint64_t>(y + (1 << 20)) << 21) |
           static_cast<std::uint64_t>(z + (1 << 20));
  }
};

}  // namespace trunnion::planner
