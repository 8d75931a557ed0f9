// Geometry the slicing tests measure with: nearest distances to triangles and segments through
// a uniform grid, and a tetrahedralised box.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <unordered_map>
#include <vector>

#include "slicer/grid_cells.hpp"
#include "slicer/iso_layers.hpp"
#include "slicer/layer_toolpaths.hpp"
#include "slicer/tet_mesh.hpp"

namespace trunnion::testing {

inline Eigen::Vector3d closest_on_segment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                          const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double l2 = ab.squaredNorm();
  const double t = l2 > 0.0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
  return a + t * ab;
}

// Ericson, Real-Time Collision Detection, 5.1.5.
inline Eigen::Vector3d closest_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                           const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
  }
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

// Items with bounding boxes in a uniform grid; `nearest` visits those near a point.
class Grid {
 public:
  explicit Grid(double cell) : cells_of_{cell} {}

  void insert(int item, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
    const auto a = cell_of(lo), b = cell_of(hi);
    for (long x = a[0]; x <= b[0]; ++x)
      for (long y = a[1]; y <= b[1]; ++y)
        for (long z = a[2]; z <= b[2]; ++z) cells_[key(x, y, z)].push_back(item);
  }

  // The smallest distance(item) over items in cells within `radius` of p; infinity if none.
  double nearest(const Eigen::Vector3d& p, double radius,
                 const std::function<double(int)>& distance) const {
    const auto a = cell_of(p - Eigen::Vector3d::Constant(radius));
    const auto b = cell_of(p + Eigen::Vector3d::Constant(radius));
    double best = std::numeric_limits<double>::infinity();
    for (long x = a[0]; x <= b[0]; ++x)
      for (long y = a[1]; y <= b[1]; ++y)
        for (long z = a[2]; z <= b[2]; ++z) {
          const auto it = cells_.find(key(x, y, z));
          if (it == cells_.end()) continue;
          for (int item : it->second) best = std::min(best, distance(item));
        }
    return best;
  }

 private:
  std::array<long, 3> cell_of(const Eigen::Vector3d& p) const { return cells_of_.of(p); }
  static std::uint64_t key(long x, long y, long z) { return planner::GridCells::key(x, y, z); }
  planner::GridCells cells_of_;
  std::unordered_map<std::uint64_t, std::vector<int>> cells_;
};

// Triangles of several layer meshes, for the distance from a point to their union.
class TriangleSet {
 public:
  explicit TriangleSet(double cell) : grid_(cell) {}
  void add(const planner::LayerMesh& layer) {
    for (const auto& t : layer.triangles) {
      const std::array<Eigen::Vector3d, 3> tri{layer.vertices[t[0]], layer.vertices[t[1]],
                                               layer.vertices[t[2]]};
      grid_.insert(static_cast<int>(triangles_.size()), tri[0].cwiseMin(tri[1]).cwiseMin(tri[2]),
                   tri[0].cwiseMax(tri[1]).cwiseMax(tri[2]));
      triangles_.push_back(tri);
    }
  }
  // With `closest`, the nearest point too (unchanged when nothing is within radius).
  double distance(const Eigen::Vector3d& p, double radius,
                  Eigen::Vector3d* closest = nullptr) const {
    double best = std::numeric_limits<double>::infinity();
    return grid_.nearest(p, radius, [&](int i) {
      const auto& t = triangles_[i];
      const Eigen::Vector3d q = closest_on_triangle(p, t[0], t[1], t[2]);
      const double d = (q - p).norm();
      if (closest && d < best) {
        best = d;
        *closest = q;
      }
      return d;
    });
  }

 private:
  Grid grid_;
  std::vector<std::array<Eigen::Vector3d, 3>> triangles_;
};

// Segments of a layer's toolpaths, each tagged with its path and arc length.
class SegmentSet {
 public:
  explicit SegmentSet(double cell) : grid_(cell) {}
  void add(const std::vector<planner::Toolpath>& paths) {
    for (std::size_t p = 0; p < paths.size(); ++p) {
      const auto& q = paths[p].points;
      double total = 0.0;
      for (std::size_t k = 1; k < q.size(); ++k) total += (q[k] - q[k - 1]).norm();
      // A closed loop ends where it starts: arc lengths wrap around.
      loop_length_.push_back(q.size() > 2 && (q.front() - q.back()).norm() < 1e-9 ? total : 0.0);
      double s = 0.0;
      for (std::size_t k = 1; k < paths[p].points.size(); ++k) {
        const Eigen::Vector3d& a = paths[p].points[k - 1];
        const Eigen::Vector3d& b = paths[p].points[k];
        grid_.insert(static_cast<int>(segments_.size()), a.cwiseMin(b), a.cwiseMax(b));
        segments_.push_back({a, b, static_cast<int>(p), s, s + (b - a).norm()});
        s += (b - a).norm();
      }
    }
  }
  // Nearest segment, leaving out those of path `path` within `window` of arc length `s`.
  double distance(const Eigen::Vector3d& q, double radius, int path = -1, double s = 0.0,
                  double window = 0.0) const {
    return grid_.nearest(q, radius, [&](int i) {
      const Segment& g = segments_[i];
      if (g.path == path) {
        const double loop = loop_length_[path];
        for (const double shift : {0.0, loop, -loop}) {
          if ((shift == 0.0 || loop > 0.0) && g.s1 + shift > s - window &&
              g.s0 + shift < s + window) {
            return std::numeric_limits<double>::infinity();
          }
        }
      }
      return (closest_on_segment(q, g.a, g.b) - q).norm();
    });
  }

 private:
  struct Segment {
    Eigen::Vector3d a, b;
    int path;
    double s0, s1;
  };
  Grid grid_;
  std::vector<Segment> segments_;
  std::vector<double> loop_length_;  // per path; 0 for an open one
};

// A box [0, nx*h] x [0, ny*h] x [0, nz*h] of cubes, each split into 6 tets around its
// diagonal (conforming across cubes).
inline planner::TetMesh tet_box(int nx, int ny, int nz, double h) {
  planner::TetMesh mesh;
  const auto index = [&](int i, int j, int k) { return (k * (ny + 1) + j) * (nx + 1) + i; };
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i) mesh.vertices.emplace_back(i * h, j * h, k * h);
  const std::array<std::array<int, 3>, 6> orders{
      {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        for (const auto& order : orders) {
          std::array<int, 3> c{i, j, k};
          std::array<int, 4> tet{};
          tet[0] = index(c[0], c[1], c[2]);
          for (int s = 0; s < 3; ++s) {
            ++c[order[s]];
            tet[s + 1] = index(c[0], c[1], c[2]);
          }
          mesh.tets.push_back(tet);
        }
      }
  return mesh;
}

}  // namespace trunnion::testing
