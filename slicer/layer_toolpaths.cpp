#include "slicer/layer_toolpaths.hpp"

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <unordered_map>

#include "slicer/grid_cells.hpp"

namespace trunnion::planner {
namespace {

using SparseMatrix = Eigen::SparseMatrix<double>;
using Triplet = Eigen::Triplet<double>;

// Per triangle: the cotangents of its angles (at vertex 0, 1, 2) and its area, from edge
// lengths made to satisfy the triangle inequality by a margin (intrinsic mollification,
// Sharp & Crane 2020).
struct Geometry {
  std::vector<std::array<double, 3>> cot;
  std::vector<double> area;
  std::vector<double> mass;    // lumped, per vertex
  std::vector<char> boundary;  // per vertex
  std::vector<std::array<int, 2>> boundary_edges;
  double mean_edge = 0.0;
};

std::uint64_t edge_key(int a, int b) {
  if (a > b) std::swap(a, b);
  return (static_cast<std::uint64_t>(a) << 32) | static_cast<std::uint32_t>(b);
}

Geometry geometry_of(const LayerMesh& layer) {
  Geometry g;
  const std::size_t m = layer.triangles.size();
  std::vector<std::array<double, 3>> lengths(m);
  double sum = 0.0, worst = std::numeric_limits<double>::infinity();
  for (std::size_t f = 0; f < m; ++f) {
    const auto& t = layer.triangles[f];
    for (int k = 0; k < 3; ++k) {
      lengths[f][k] = (layer.vertices[t[(k + 1) % 3]] - layer.vertices[t[(k + 2) % 3]]).norm();
      sum += lengths[f][k];
    }
    const auto& l = lengths[f];
    worst = std::min({worst, l[0] + l[1] - l[2], l[1] + l[2] - l[0], l[2] + l[0] - l[1]});
  }
  g.mean_edge = m ? sum / (3.0 * static_cast<double>(m)) : 1.0;
  const double margin = 1e-4 * g.mean_edge;
  const double delta = std::max(0.0, margin - worst);
  g.cot.resize(m);
  g.area.resize(m);
  g.mass.assign(layer.vertices.size(), 0.0);
  for (std::size_t f = 0; f < m; ++f) {
    std::array<double, 3> l = lengths[f];
    for (double& x : l) x += delta;
    const double s = 0.5 * (l[0] + l[1] + l[2]);
    const double area = std::sqrt(std::max(0.0, s * (s - l[0]) * (s - l[1]) * (s - l[2])));
    g.area[f] = area;
    for (int k = 0; k < 3; ++k) {
      const double a = l[(k + 1) % 3], b = l[(k + 2) % 3], c = l[k];
      g.cot[f][k] = area > 0.0 ? (a * a + b * b - c * c) / (4.0 * area) : 0.0;
    }
    for (int k = 0; k < 3; ++k) g.mass[layer.triangles[f][k]] += area / 3.0;
  }
  std::unordered_map<std::uint64_t, int> uses;
  uses.reserve(3 * m);
  for (const auto& t : layer.triangles) {
    for (int k = 0; k < 3; ++k) ++uses[edge_key(t[k], t[(k + 1) % 3])];
  }
  g.boundary.assign(layer.vertices.size(), 0);
  for (const auto& t : layer.triangles) {
    for (int k = 0; k < 3; ++k) {
      if (uses[edge_key(t[k], t[(k + 1) % 3])] == 1) {
        g.boundary[t[k]] = 1;
        g.boundary[t[(k + 1) % 3]] = 1;
        g.boundary_edges.push_back({t[k], t[(k + 1) % 3]});
      }
    }
  }
  for (double& x : g.mass) x = std::max(x, 1e-12);
  return g;
}

// The cotangent stiffness matrix (positive semi-definite, -Laplacian in weak form).
SparseMatrix stiffness(const LayerMesh& layer, const Geometry& g) {
  std::vector<Triplet> entries;
  entries.reserve(12 * layer.triangles.size());
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    const auto& t = layer.triangles[f];
    for (int k = 0; k < 3; ++k) {
      const int i = t[(k + 1) % 3], j = t[(k + 2) % 3];
      const double w = 0.5 * g.cot[f][k];
      entries.emplace_back(i, j, -w);
      entries.emplace_back(j, i, -w);
      entries.emplace_back(i, i, w);
      entries.emplace_back(j, j, w);
    }
  }
  SparseMatrix l(static_cast<Eigen::Index>(layer.vertices.size()),
                 static_cast<Eigen::Index>(layer.vertices.size()));
  l.setFromTriplets(entries.begin(), entries.end());
  return l;
}

// The integrated divergence of a per-triangle vector field at every vertex.
Eigen::VectorXd divergence(const LayerMesh& layer, const Geometry& g,
                           const std::vector<Eigen::Vector3d>& x) {
  Eigen::VectorXd div = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(layer.vertices.size()));
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    const auto& t = layer.triangles[f];
    for (int k = 0; k < 3; ++k) {
      const int i = t[k], j = t[(k + 1) % 3], h = t[(k + 2) % 3];
      const Eigen::Vector3d& p = layer.vertices[i];
      // cot at h is opposite edge i-j; cot at j is opposite edge i-h.
      div[i] += 0.5 * (g.cot[f][(k + 2) % 3] * (layer.vertices[j] - p).dot(x[f]) +
                       g.cot[f][(k + 1) % 3] * (layer.vertices[h] - p).dot(x[f]));
    }
  }
  return div;
}

// The gradient of a vertex field in each triangle (zero in a degenerate one).
std::vector<Eigen::Vector3d> gradient(const LayerMesh& layer, const Eigen::VectorXd& u) {
  std::vector<Eigen::Vector3d> out(layer.triangles.size(), Eigen::Vector3d::Zero());
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    const auto& t = layer.triangles[f];
    const Eigen::Vector3d& p0 = layer.vertices[t[0]];
    const Eigen::Vector3d& p1 = layer.vertices[t[1]];
    const Eigen::Vector3d& p2 = layer.vertices[t[2]];
    const Eigen::Vector3d n = (p1 - p0).cross(p2 - p0);
    const double twice_area = n.norm();
    if (!(twice_area > 1e-14)) continue;
    const Eigen::Vector3d unit = n / twice_area;
    out[f] = (u[t[0]] * unit.cross(p2 - p1) + u[t[1]] * unit.cross(p0 - p2) +
              u[t[2]] * unit.cross(p1 - p0)) /
             twice_area;
  }
  return out;
}

// Segments hashed on a uniform grid, for the nearest of them to a point.
class SegmentGrid {
 public:
  explicit SegmentGrid(double cell) : cells_of_{cell} {}

  void add(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    const int index = static_cast<int>(segments_.size());
    segments_.push_back({a, b});
    const double l2 = (b - a).squaredNorm();
    along_.push_back({a, b - a, l2 > 0.0 ? 1.0 / l2 : 0.0});
    stamp_.push_back(0);
    const auto lo = cell_of(a.cwiseMin(b)), hi = cell_of(a.cwiseMax(b));
    for (long x = lo[0]; x <= hi[0]; ++x)
      for (long y = lo[1]; y <= hi[1]; ++y)
        for (long z = lo[2]; z <= hi[2]; ++z) cells_[key(x, y, z)].push_back(index);
  }
  bool empty() const { return segments_.empty(); }

  // The segments in the cells that meet the box [lo, hi], each once.
  void near(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, std::vector<int>& out) {
    out.clear();
    ++visit_;
    const auto a = cell_of(lo), b = cell_of(hi);
    for (long x = a[0]; x <= b[0]; ++x)
      for (long y = a[1]; y <= b[1]; ++y)
        for (long z = a[2]; z <= b[2]; ++z) {
          const auto it = cells_.find(key(x, y, z));

          if (it == cells_.end()) continue;
          for (const int s : it->second) {
            if (stamp_[s] != visit_) stamp_[s] = visit_, out.push_back(s);
          }
        }
  }

  double squared_distance_to(int s, const Eigen::Vector3d& p) const {
    const Along& g = along_[static_cast<std::size_t>(s)];
    const double t = std::clamp((p - g.a).dot(g.ab) * g.inverse, 0.0, 1.0);
    return (g.a + t * g.ab - p).squaredNorm();
  }
  double distance_to(int s, const Eigen::Vector3d& p) const {
    return std::sqrt(squared_distance_to(s, p));
  }
  const std::array<Eigen::Vector3d, 2>& segment(int s) const { return segments_[s]; }

  // The distance from p to the nearest segment, or `reach` if none is closer.
  double distance(const Eigen::Vector3d& p, double reach) {
    const Eigen::Vector3d r = Eigen::Vector3d::Constant(reach);
    near(p - r, p + r, scratch_);
    double best = reach;
    for (const int s : scratch_) best = std::min(best, distance_to(s, p));
    return best;
  }

 private:
  std::array<long, 3> cell_of(const Eigen::Vector3d& p) const { return cells_of_.of(p); }
  static std::uint64_t key(long x, long y, long z) { return planner::GridCells::key(x, y, z); }
  struct Along {  // what the distance needs, together
    Eigen::Vector3d a;
    Eigen::Vector3d ab;  // b - a
    double inverse;      // 1 / |ab|^2, 0 for a point
  };
  planner::GridCells cells_of_;
  std::vector<std::array<Eigen::Vector3d, 2>> segments_;
  std::vector<Along> along_;
  std::vector<unsigned> stamp_;
  unsigned visit_ = 0;
  std::vector<int> scratch_;
  std::unordered_map<std::uint64_t, std::vector<int>> cells_;
};

// The straight-line distance from every vertex to the nearest boundary edge, where it is under
// `reach` (reach elsewhere).
Eigen::VectorXd straight_distance(const LayerMesh& layer, const Geometry& g, double reach) {
  const Eigen::Index n = static_cast<Eigen::Index>(layer.vertices.size());
  Eigen::VectorXd out = Eigen::VectorXd::Constant(n, reach);
  if (!(reach > 0.0) || g.boundary_edges.empty()) return out;
  SegmentGrid edges(2.0 * reach);  // a query spans at most two cells a side
  for (const auto& e : g.boundary_edges) edges.add(layer.vertices[e[0]], layer.vertices[e[1]]);
  for (Eigen::Index i = 0; i < n; ++i)
    out[i] = edges.distance(layer.vertices[static_cast<std::size_t>(i)], reach);
  return out;
}

}  // namespace

void refine_layer(LayerMesh& layer, double max_edge_mm) {
  for (int pass = 0; pass < 8; ++pass) {
    std::unordered_map<std::uint64_t, int> uses;
    uses.reserve(3 * layer.triangles.size());
    for (const auto& t : layer.triangles) {
      for (int k = 0; k < 3; ++k) ++uses[edge_key(t[k], t[(k + 1) % 3])];
    }
    std::vector<char> boundary(layer.vertices.size(), 0);
    for (const auto& [key, count] : uses) {
      if (count == 1) boundary[key >> 32] = boundary[key & 0xffffffffu] = 1;
    }
    // The new vertex of every edge to split.
    std::unordered_map<std::uint64_t, int> middle;
    for (const auto& [key, count] : uses) {
      const int a = static_cast<int>(key >> 32), b = static_cast<int>(key & 0xffffffffu);
      const bool long_edge = (layer.vertices[a] - layer.vertices[b]).norm() > max_edge_mm;
      const bool spans = count >= 2 && boundary[a] && boundary[b];
      if (!long_edge && !spans) continue;
      middle[key] = static_cast<int>(layer.vertices.size());
      layer.vertices.push_back(0.5 * (layer.vertices[a] + layer.vertices[b]));
      const Eigen::Vector3d n = layer.normals[a] + layer.normals[b];
      layer.normals.push_back(n.norm() > 0.0 ? Eigen::Vector3d(n.normalized()) : layer.normals[a]);
    }
    if (middle.empty()) return;
    std::vector<std::array<int, 3>> out;
    out.reserve(2 * layer.triangles.size());
    for (const auto& t : layer.triangles) {
      std::array<int, 3> m{};
      int splits = 0;
      for (int k = 0; k < 3; ++k) {
        const auto it = middle.find(edge_key(t[k], t[(k + 1) % 3]));
        m[k] = it == middle.end() ? -1 : it->second;  // on edge t[k] - t[k+1]
        splits += m[k] >= 0;
      }
      if (splits == 0) {
        out.push_back(t);
      } else if (splits == 3) {
        out.push_back({t[0], m[0], m[2]});
        out.push_back({t[1], m[1], m[0]});
        out.push_back({t[2], m[2], m[1]});
        out.push_back({m[0], m[1], m[2]});
      } else if (splits == 1) {
        const int k = m[0] >= 0 ? 0 : m[1] >= 0 ? 1 : 2;
        const int a = t[k], b = t[(k + 1) % 3], c = t[(k + 2) % 3];
        out.push_back({a, m[k], c});
        out.push_back({m[k], b, c});
      } else {
        // The edge that stays whole is t[k+2] - t[k]; t[k+1] is between the two split ones.
        const int k = m[0] < 0 ? 1 : m[1] < 0 ? 2 : 0;
        const int a = t[k], b = t[(k + 1) % 3], c = t[(k + 2) % 3];
        const int mab = m[k], mbc = m[(k + 1) % 3];
        out.push_back({mab, b, mbc});
        out.push_back({a, mab, mbc});
        out.push_back({a, mbc, c});
      }
    }
    layer.triangles = std::move(out);
  }
}

namespace {

// The layer's operators and one symbolic factorisation of their common sparsity pattern, so
// that the three solves of a layer (heat, distance, infill field) order the matrix once.
class LayerSolver {
 public:
  explicit LayerSolver(const LayerMesh& layer)
      : layer_(layer), g_(geometry_of(layer)), l_(stiffness(layer, g_)) {
    solver_.analyzePattern(l_);
  }
  const Geometry& geometry() const { return g_; }

  // (L + diag(d)) x = b.
  std::optional<Eigen::VectorXd> solve(const Eigen::VectorXd& diagonal, const Eigen::VectorXd& b,
                                       double l_scale = 1.0) {
    SparseMatrix a = l_ * l_scale;
    for (Eigen::Index i = 0; i < a.rows(); ++i) a.coeffRef(i, i) += diagonal[i];
    solver_.factorize(a);
    if (solver_.info() != Eigen::Success) return std::nullopt;
    Eigen::VectorXd x = solver_.solve(b);
    if (!x.allFinite()) return std::nullopt;
    return x;
  }

  // The heat-method distance, raised to the straight-line distance to the nearest boundary
  // edge where that is larger and under `exact_within` (a geodesic is never shorter).
  Eigen::VectorXd distance(double exact_within = 0.0) {
    const Eigen::Index n = l_.rows();
    Eigen::VectorXd phi = Eigen::VectorXd::Zero(n);
    Eigen::VectorXd mass(n), source = Eigen::VectorXd::Zero(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      mass[i] = g_.mass[i];
      if (g_.boundary[i]) source[i] = g_.mass[i];
    }
    const auto u = solve(mass, source, g_.mean_edge * g_.mean_edge);
    if (!u) return phi;
    std::vector<Eigen::Vector3d> x = gradient(layer_, *u);
    for (auto& v : x) {
      const double norm = v.norm();
      v = norm > 1e-300 ? Eigen::Vector3d(-v / norm) : Eigen::Vector3d::Zero();
    }
    // L phi = -div X, phi = 0 on the boundary by a penalty far above L's entries; a tiny mass
    // term keeps a component without boundary solvable (it gets ~0).
    double largest = 0.0;
    for (int k = 0; k < l_.outerSize(); ++k) {
      for (SparseMatrix::InnerIterator it(l_, k); it; ++it)
        largest = std::max(largest, std::abs(it.value()));
    }
    Eigen::VectorXd diagonal(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      diagonal[i] = g_.boundary[i] ? 1e8 * largest : 1e-9 * g_.mass[i];
    }
    const auto solution = solve(diagonal, -divergence(layer_, g_, x));
    if (!solution) return phi;
    for (Eigen::Index i = 0; i < n; ++i)
      phi[i] = g_.boundary[i] ? 0.0 : std::max(0.0, (*solution)[i]);
    if (exact_within > 0.0) phi = phi.cwiseMax(straight_distance(layer_, g_, exact_within));
    return phi;
  }

  Eigen::VectorXd integrate(const std::vector<Eigen::Vector3d>& directions) {
    const Eigen::Index n = l_.rows();
    Eigen::VectorXd diagonal(n);
    const double regular = 1e-8 / (g_.mean_edge * g_.mean_edge);
    for (Eigen::Index i = 0; i < n; ++i) diagonal[i] = regular * g_.mass[i];
    return solve(diagonal, -divergence(layer_, g_, directions)).value_or(Eigen::VectorXd::Zero(n));
  }

 private:
  const LayerMesh& layer_;
  Geometry g_;
  SparseMatrix l_;
  Eigen::SimplicialLDLT<SparseMatrix> solver_;
};

}  // namespace

Eigen::VectorXd boundary_distance(const LayerMesh& layer, double exact_within_mm) {
  if (layer.triangles.empty())
    return Eigen::VectorXd::Zero(static_cast<Eigen::Index>(layer.vertices.size()));
  return LayerSolver(layer).distance(exact_within_mm);
}

Eigen::VectorXd integrate_directions(const LayerMesh& layer,
                                     const std::vector<Eigen::Vector3d>& directions) {
  if (layer.triangles.empty())
    return Eigen::VectorXd::Zero(static_cast<Eigen::Index>(layer.vertices.size()));
  return LayerSolver(layer).integrate(directions);
}

std::vector<Polyline> iso_curves(const LayerMesh& layer, const Eigen::VectorXd& f,
                                 const std::vector<double>& levels, const Eigen::VectorXd* clip,
                                 double clip_min) {
  struct End {
    Eigen::Vector3d point, normal;
    std::uint64_t key;  // 0: an open end (clipped)
  };
  struct Segment {
    End a, b;
  };
  std::vector<Segment> segments;
  std::vector<double> sorted = levels;
  std::sort(sorted.begin(), sorted.end());
  for (const auto& t : layer.triangles) {
    const double lo = std::min({f[t[0]], f[t[1]], f[t[2]]});
    const double hi = std::max({f[t[0]], f[t[1]], f[t[2]]});
    auto first = std::lower_bound(sorted.begin(), sorted.end(), lo);
    for (auto it = first; it != sorted.end() && *it <= hi; ++it) {
      const double level = *it;
      const std::uint64_t level_index = static_cast<std::uint64_t>(it - sorted.begin());
      End ends[2];
      double clip_value[2] = {0.0, 0.0};
      int count = 0;
      for (int k = 0; k < 3 && count < 2; ++k) {
        const int i = t[k], j = t[(k + 1) % 3];
        const bool ai = f[i] >= level, aj = f[j] >= level;
        if (ai == aj) continue;
        const double s = (level - f[i]) / (f[j] - f[i]);
        End& e = ends[count];
        e.point = layer.vertices[i] + s * (layer.vertices[j] - layer.vertices[i]);
        e.normal = (layer.normals[i] + s * (layer.normals[j] - layer.normals[i])).normalized();
        const int a = std::min(i, j), b = std::max(i, j);
        e.key = (level_index + 1) << 44 | static_cast<std::uint64_t>(a) << 22 |
                static_cast<std::uint64_t>(b);
        if (clip) clip_value[count] = (*clip)[i] + s * ((*clip)[j] - (*clip)[i]);
        ++count;
      }
      if (count != 2) continue;
      if (clip) {
        const bool in0 = clip_value[0] >= clip_min, in1 = clip_value[1] >= clip_min;
        if (!in0 && !in1) continue;
        if (in0 != in1) {
          const double s = (clip_min - clip_value[0]) / (clip_value[1] - clip_value[0]);
          End cut;
          cut.point = ends[0].point + s * (ends[1].point - ends[0].point);
          cut.normal = (ends[0].normal + s * (ends[1].normal - ends[0].normal)).normalized();
          cut.key = 0;
          ends[in0 ? 1 : 0] = cut;
        }
      }
      segments.push_back({ends[0], ends[1]});
    }
  }
  std::unordered_map<std::uint64_t, std::vector<int>> at;
  at.reserve(2 * segments.size());
  for (std::size_t s = 0; s < segments.size(); ++s) {
    if (segments[s].a.key) at[segments[s].a.key].push_back(static_cast<int>(s));
    if (segments[s].b.key) at[segments[s].b.key].push_back(static_cast<int>(s));
  }
  std::vector<char> used(segments.size(), 0);
  // The unused segment other than `self` at `key`, or -1.
  const auto next_at = [&](std::uint64_t key, int self) {
    if (!key) return -1;
    for (int s : at[key]) {
      if (s != self && !used[s]) return s;
    }
    return -1;
  };
  std::vector<Polyline> out;
  for (std::size_t s0 = 0; s0 < segments.size(); ++s0) {
    if (used[s0]) continue;
    used[s0] = 1;
    std::vector<End> forward{segments[s0].a, segments[s0].b};
    // Forward from b.
    int current = static_cast<int>(s0);
    while (true) {
      const std::uint64_t key = forward.back().key;
      const int s = next_at(key, current);
      if (s < 0) break;
      used[s] = 1;
      forward.push_back(segments[s].a.key == key ? segments[s].b : segments[s].a);
      current = s;
    }
    Polyline line;
    line.closed =
        forward.size() > 2 && forward.back().key != 0 && forward.back().key == forward.front().key;
    std::vector<End> backward;
    if (!line.closed) {
      current = static_cast<int>(s0);
      while (true) {
        const std::uint64_t key = backward.empty() ? forward.front().key : backward.back().key;
        const int s = next_at(key, current);
        if (s < 0) break;
        used[s] = 1;
        backward.push_back(segments[s].a.key == key ? segments[s].b : segments[s].a);
        current = s;
      }
    } else {
      forward.pop_back();  // the first point again
    }
    for (auto it = backward.rbegin(); it != backward.rend(); ++it) {
      line.points.push_back(it->point);
      line.normals.push_back(it->normal);
    }
    for (const End& e : forward) {
      line.points.push_back(e.point);
      line.normals.push_back(e.normal);
    }
    out.push_back(std::move(line));
  }
  return out;
}

namespace {

// Paths shorter than this times w are specks, not beads, and are not printed.
constexpr double kShortest = 0.1;

double length_of(const Polyline& line) {
  double sum = 0.0;
  for (std::size_t i = 1; i < line.points.size(); ++i) {
    sum += (line.points[i] - line.points[i - 1]).norm();
  }
  if (line.closed && line.points.size() > 1)
    sum += (line.points.front() - line.points.back()).norm();
  return sum;
}

// Points every `step` (or a little less, evenly) along the line, keeping its corners (turns of
// more than 20 degrees) so that resampling does not cut them; a closed line ends at its start
// again.
Toolpath resample(const Polyline& line, double step, bool contour) {
  Toolpath path;
  path.contour = contour;
  std::vector<Eigen::Vector3d> p = line.points, n = line.normals;
  if (line.closed) {
    p.push_back(p.front());
    n.push_back(n.front());
  }
  const double cos_corner = std::cos(20.0 * std::numbers::pi / 180.0);
  std::vector<std::size_t> keep{0};
  for (std::size_t i = 1; i + 1 < p.size(); ++i) {
    const Eigen::Vector3d in = p[i] - p[i - 1], out = p[i + 1] - p[i];
    if (in.norm() > 0.0 && out.norm() > 0.0 && in.normalized().dot(out.normalized()) < cos_corner) {
      keep.push_back(i);
    }
  }
  keep.push_back(p.size() - 1);
  path.points.push_back(p.front());
  path.normals.push_back(n.front());
  for (std::size_t r = 1; r < keep.size(); ++r) {
    const std::size_t first = keep[r - 1], last = keep[r];
    double total = 0.0;
    for (std::size_t i = first; i < last; ++i) total += (p[i + 1] - p[i]).norm();
    const int pieces = std::max(1, static_cast<int>(std::ceil(total / step - 1e-9)));
    const double spacing = total / pieces;
    std::size_t segment = first;
    double segment_start = 0.0;
    for (int i = 1; i <= pieces; ++i) {
      if (i == pieces) {
        path.points.push_back(p[last]);
        path.normals.push_back(n[last]);
        break;
      }
      const double s = i * spacing;
      while (segment + 1 < last && segment_start + (p[segment + 1] - p[segment]).norm() < s) {
        segment_start += (p[segment + 1] - p[segment]).norm();
        ++segment;
      }
      const double length = (p[segment + 1] - p[segment]).norm();
      const double u = length > 0.0 ? std::clamp((s - segment_start) / length, 0.0, 1.0) : 0.0;
      path.points.push_back(p[segment] + u * (p[segment + 1] - p[segment]));
      const Eigen::Vector3d normal = n[segment] + u * (n[segment + 1] - n[segment]);
      path.normals.push_back(normal.norm() > 0.0 ? Eigen::Vector3d(normal.normalized())
                                                 : n[segment]);
    }
  }
  return path;
}

// A closed loop too short to print as a loop (it encloses a spot narrower than a bead) as the
// line a bead lays along its middle: the loop is cut at its two mutually farthest points and
// its two sides, each parametrised by relative arc length, are averaged.
Polyline medial_line(const Polyline& loop) {
  const std::size_t n = loop.points.size();
  std::size_t a = 0, b = 0;
  double farthest = -1.0;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = i + 1; j < n; ++j) {
      const double d = (loop.points[i] - loop.points[j]).squaredNorm();
      if (d > farthest) farthest = d, a = i, b = j;
    }
  }
  Polyline out;
  if (n < 2 || a == b) return out;
  // The two sides from a to b: forward (a, a+1, .., b) and backward (a, a-1, .., b).
  std::array<Polyline, 2> side;
  for (std::size_t i = a;; i = (i + 1) % n) {
    side[0].points.push_back(loop.points[i]);
    side[0].normals.push_back(loop.normals[i]);
    if (i == b) break;
  }
  for (std::size_t i = a;; i = (i + n - 1) % n) {
    side[1].points.push_back(loop.points[i]);
    side[1].normals.push_back(loop.normals[i]);
    if (i == b) break;
  }
  // The point at relative arc length t of a side.
  const auto at = [](const Polyline& line, double t, Eigen::Vector3d& point,
                     Eigen::Vector3d& normal) {
    double total = 0.0;
    for (std::size_t i = 1; i < line.points.size(); ++i)
      total += (line.points[i] - line.points[i - 1]).norm();
    double target = t * total, s = 0.0;
    for (std::size_t i = 1; i < line.points.size(); ++i) {
      const double l = (line.points[i] - line.points[i - 1]).norm();
      if (s + l >= target || i + 1 == line.points.size()) {
        const double u = l > 0.0 ? std::clamp((target - s) / l, 0.0, 1.0) : 0.0;
        point = line.points[i - 1] + u * (line.points[i] - line.points[i - 1]);
        normal = line.normals[i - 1] + u * (line.normals[i] - line.normals[i - 1]);
        return;
      }
      s += l;
    }
    point = line.points.front();
    normal = line.normals.front();
  };
  const std::size_t samples = std::max(side[0].points.size(), side[1].points.size());
  for (std::size_t k = 0; k < samples; ++k) {
    const double t = samples > 1 ? static_cast<double>(k) / static_cast<double>(samples - 1) : 0;
    Eigen::Vector3d p0, n0, p1, n1;
    at(side[0], t, p0, n0);
    at(side[1], t, p1, n1);
    const Eigen::Vector3d normal = n0 + n1;
    out.points.push_back(0.5 * (p0 + p1));
    out.normals.push_back(normal.norm() > 0.0 ? Eigen::Vector3d(normal.normalized()) : n0);
  }
  return out;
}

// A closed loop rotated to start at its point nearest `from`.
Polyline start_near(const Polyline& loop, const Eigen::Vector3d& from) {
  std::size_t best = 0;
  for (std::size_t i = 1; i < loop.points.size(); ++i) {
    if ((loop.points[i] - from).squaredNorm() < (loop.points[best] - from).squaredNorm()) best = i;
  }
  Polyline out = loop;
  std::rotate(out.points.begin(), out.points.begin() + static_cast<std::ptrdiff_t>(best),
              out.points.end());
  std::rotate(out.normals.begin(), out.normals.begin() + static_cast<std::ptrdiff_t>(best),
              out.normals.end());
  return out;
}

// Of the paths not yet taken, the one with an end nearest `at`, marked taken and turned to
// start at that end; `squared` is that end's squared distance from `at`.
std::size_t take_nearest(std::vector<Toolpath>& paths, std::vector<char>& taken,
                         const Eigen::Vector3d& at, double& squared) {
  std::size_t best = 0;
  bool reverse = false;
  squared = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < paths.size(); ++i) {
    if (taken[i]) continue;
    const double d0 = (paths[i].points.front() - at).squaredNorm();
    const double d1 = (paths[i].points.back() - at).squaredNorm();
    if (d0 < squared) squared = d0, best = i, reverse = false;
    if (d1 < squared) squared = d1, best = i, reverse = true;
  }
  taken[best] = 1;
  if (reverse) {
    std::reverse(paths[best].points.begin(), paths[best].points.end());
    std::reverse(paths[best].normals.begin(), paths[best].normals.end());
  }
  return best;
}

// Gap fill, as a slicer does it after laying its paths: the points of the layer that are at
// least w/2 from its edge (a bead centred closer would stick out of the model) and farther
// than w from every path get short beads. They are found on the refined triangles, each
// subdivided into four until it is within w of a single path segment at its three corners (the
// distance to a segment is convex, so then it is everywhere) or its edges are under w/4, when
// its uncovered corners are gap points. A bead joins a gap point to the farthest uncovered one
// within 2 w (or is w/2 long along the nearest path, alone), and covers those within 3 w/4 of
// it (every point of a leaf is within w/4 of a corner, so then within w of the bead).
class GapFill {
 public:
  // Triangles whose `regular` entry is non-zero are not searched (none when it is empty).
  GapFill(const LayerMesh& layer, const Geometry& g, double w, const std::vector<Toolpath>& paths,
          const std::vector<char>& regular)
      : layer_(layer), w_(w), paths_(6.0 * w), edges_(w), regular_(regular) {
    for (const auto& p : paths) {
      for (std::size_t k = 1; k < p.points.size(); ++k) paths_.add(p.points[k - 1], p.points[k]);
      if (p.points.size() == 1) paths_.add(p.points[0], p.points[0]);
    }
    for (const auto& e : g.boundary_edges) edges_.add(layer.vertices[e[0]], layer.vertices[e[1]]);
  }

  std::vector<Toolpath> beads() {
    std::vector<int> candidates;
    for (std::size_t f = 0; f < layer_.triangles.size(); ++f) {
      if (!regular_.empty() && regular_[f]) continue;
      const auto& t = layer_.triangles[f];
      const Tri tri{{{layer_.vertices[t[0]], layer_.normals[t[0]]},
                     {layer_.vertices[t[1]], layer_.normals[t[1]]},
                     {layer_.vertices[t[2]], layer_.normals[t[2]]}}};
      const Eigen::Vector3d centre = (tri[0].p + tri[1].p + tri[2].p) / 3.0;
      const double radius = std::max(
          {(tri[0].p - centre).norm(), (tri[1].p - centre).norm(), (tri[2].p - centre).norm()});
      const Eigen::Vector3d reach = Eigen::Vector3d::Constant(w_ + radius);
      paths_.near(centre - reach, centre + reach, candidates);
      visit(tri, longest_edge(tri), radius, candidates, 0);
    }
    return cover();
  }

 private:
  struct Corner {
    Eigen::Vector3d p, n;
  };
  using Tri = std::array<Corner, 3>;

  static double longest_edge(const Tri& t) {
    return std::max({(t[0].p - t[1].p).norm(), (t[1].p - t[2].p).norm(), (t[2].p - t[0].p).norm()});
  }
  // The normals are normalised when a corner becomes a gap point.
  static Corner middle(const Corner& a, const Corner& b) {
    return {0.5 * (a.p + b.p), 0.5 * (a.n + b.n)};
  }

  // t's longest edge is e and its corners are within `radius` of its centre; its four
  // children are t halved, so their e and radius are half of these.
  void visit(const Tri& t, double e, double radius, const std::vector<int>& parent, int depth) {
    const Eigen::Vector3d centre = (t[0].p + t[1].p + t[2].p) / 3.0;
    // The segments that may be within w of a point of t (their distance to its centre is at
    // most w + radius). One within w - radius of the centre is within w of all of t; so is
    // one within w of its three corners (the distance to a segment is convex), which only
    // a segment within w of the centre can be.
    std::vector<int>& near = near_[static_cast<std::size_t>(depth)];
    std::vector<std::pair<double, int>>& by_distance = sorted_[static_cast<std::size_t>(depth)];
    by_distance.clear();
    const double reach2 = (w_ + radius) * (w_ + radius), w2 = w_ * w_;
    const double inside2 = radius < w_ ? (w_ - radius) * (w_ - radius) : -1.0;
    // In the parent's order (nearest its centre first), so that a covered triangle usually
    // finds its segment among the first.
    for (const int s : parent) {
      const double d2 = paths_.squared_distance_to(s, centre);
      if (d2 <= inside2) return;
      if (d2 <= w2 && paths_.squared_distance_to(s, t[0].p) <= w2 &&
          paths_.squared_distance_to(s, t[1].p) <= w2 &&
          paths_.squared_distance_to(s, t[2].p) <= w2)
        return;
      if (d2 <= reach2) by_distance.emplace_back(d2, s);
    }
    std::sort(by_distance.begin(), by_distance.end());
    near.clear();
    for (const auto& entry : by_distance) near.push_back(entry.second);
    if (e > 0.25 * w_ && depth + 1 < kDepths) {
      const Corner m01 = middle(t[0], t[1]), m12 = middle(t[1], t[2]), m20 = middle(t[2], t[0]);
      const double e2 = 0.5 * e, r2 = 0.5 * radius;
      visit({t[0], m01, m20}, e2, r2, near, depth + 1);
      visit({m01, t[1], m12}, e2, r2, near, depth + 1);
      visit({m20, m12, t[2]}, e2, r2, near, depth + 1);
      visit({m01, m12, m20}, e2, r2, near, depth + 1);
      return;
    }
    for (const Corner& c : t) {
      bool covered = false;
      for (const int s : near) covered = covered || paths_.squared_distance_to(s, c.p) <= w2;
      if (!covered && edges_.distance(c.p, 0.5 * w_) >= 0.5 * w_)
        gaps_.push_back({c.p, c.n.norm() > 0.0 ? Eigen::Vector3d(c.n.normalized()) : c.n});
    }
  }

  std::vector<Toolpath> cover() {
    std::vector<Toolpath> out;
    if (gaps_.empty()) return out;
    SegmentGrid points(2.0 * w_);
    for (const Corner& c : gaps_) points.add(c.p, c.p);
    std::vector<char> covered(gaps_.size(), 0);
    std::vector<int> near;
    const Eigen::Vector3d reach = Eigen::Vector3d::Constant(2.0 * w_);
    for (std::size_t i = 0; i < gaps_.size(); ++i) {
      if (covered[i]) continue;
      const Corner& a = gaps_[i];
      points.near(a.p - reach, a.p + reach, near);
      std::size_t j = i;
      double farthest = 0.0;
      for (const int k : near) {
        const double d = (gaps_[k].p - a.p).norm();
        if (!covered[k] && d <= 2.0 * w_ && d > farthest)
          farthest = d, j = static_cast<std::size_t>(k);
      }
      Toolpath bead;
      bead.gap_fill = true;
      if (farthest > 0.25 * w_) {
        bead.points = {a.p, gaps_[j].p};
        bead.normals = {a.n, gaps_[j].n};
      } else {
        // Alone: w/2 along the nearest path (projected on the layer), or across the normal.
        Eigen::Vector3d along = a.n.unitOrthogonal();
        std::vector<int> segments;
        const Eigen::Vector3d r = Eigen::Vector3d::Constant(2.0 * w_);
        paths_.near(a.p - r, a.p + r, segments);
        double nearest = std::numeric_limits<double>::infinity();
        for (const int s : segments) {
          const double d = paths_.distance_to(s, a.p);
          Eigen::Vector3d dir = paths_.segment(s)[1] - paths_.segment(s)[0];
          dir -= dir.dot(a.n) * a.n;
          if (d < nearest && dir.norm() > 1e-9) nearest = d, along = dir.normalized();
        }
        bead.points = {a.p - 0.25 * w_ * along, a.p + 0.25 * w_ * along};
        bead.normals = {a.n, a.n};
      }
      SegmentGrid one(4.0 * w_);
      one.add(bead.points[0], bead.points[1]);
      const Eigen::Vector3d lo = bead.points[0].cwiseMin(bead.points[1]) - reach;
      const Eigen::Vector3d hi = bead.points[0].cwiseMax(bead.points[1]) + reach;
      points.near(lo, hi, near);
      covered[i] = 1;
      for (const int k : near)
        covered[k] = covered[k] || one.distance_to(0, gaps_[k].p) <= 0.75 * w_;
      out.push_back(std::move(bead));
    }
    return out;
  }

  static constexpr int kDepths = 12;  // enough to reach w/4 from any refined triangle

  const LayerMesh& layer_;
  double w_;
  SegmentGrid paths_, edges_;
  const std::vector<char>& regular_;
  std::vector<Corner> gaps_;
  std::array<std::vector<int>, kDepths> near_;  // the candidates at each depth, reused
  std::array<std::vector<std::pair<double, int>>, kDepths> sorted_;
};

// Appends the gap-fill beads to `paths`, nearest first from the last path's end.
void fill_gaps(const LayerMesh& layer, const Geometry& g, double w, std::vector<Toolpath>& paths,
               const std::vector<char>& regular = {}) {
  std::vector<Toolpath> beads = GapFill(layer, g, w, paths, regular).beads();
  Eigen::Vector3d at = paths.empty() ? layer.vertices.front() : paths.back().points.back();
  std::vector<char> taken(beads.size(), 0);
  for (std::size_t n = 0; n < beads.size(); ++n) {
    double squared = 0.0;
    Toolpath& b = beads[take_nearest(beads, taken, at, squared)];
    at = b.points.back();
    paths.push_back(std::move(b));
  }
}

}  // namespace

std::vector<Toolpath> layer_toolpaths(const LayerMesh& sliced, const ToolpathOptions& options) {
  std::vector<Toolpath> paths;
  if (sliced.triangles.empty() || options.contours < 1) return paths;
  const double w = options.width_mm;
  LayerMesh layer = sliced;
  refine_layer(layer, options.max_edge_factor * w);
  LayerSolver solver(layer);
  const Eigen::VectorXd phi = solver.distance((options.contours + 1) * w);
  std::vector<double> contour_levels;
  for (int k = 0; k < options.contours; ++k) contour_levels.push_back((k + 0.5) * w);
  std::vector<Polyline> loops = iso_curves(layer, phi, contour_levels);
  // A loop shorter than 2 w goes round a spot narrower than a bead: printed as a loop it would
  // lay the bead on itself, dropped it would leave the spot empty, so a bead is laid along its
  // middle instead (as a slicer's gap fill does). Only specks are dropped.
  for (Polyline& l : loops) {
    if (l.closed && length_of(l) < 2.0 * w) l = medial_line(l);
  }
  std::erase_if(loops, [&](const Polyline& l) { return length_of(l) < kShortest * w; });

  Eigen::Vector3d at = layer.vertices.front();
  // Contours: nearest loop next, each from its point nearest the nozzle.
  std::vector<char> done(loops.size(), 0);
  for (std::size_t n = 0; n < loops.size(); ++n) {
    std::size_t best = 0;
    double best_d = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < loops.size(); ++i) {
      if (done[i]) continue;
      for (const auto& p : loops[i].points) {
        const double d = (p - at).squaredNorm();
        if (d < best_d) {
          best_d = d;
          best = i;
        }
      }
    }
    done[best] = 1;
    const Polyline line = loops[best].closed ? start_near(loops[best], at) : loops[best];
    paths.push_back(resample(line, options.step_mm, true));
    at = paths.back().points.back();
  }
  if (!options.infill) {
    fill_gaps(layer, solver.geometry(), w, paths);
    return paths;
  }

  // Infill: iso-curves of P, grad P following an XY direction projected on the layer, spaced w
  // apart. Where the layer faces that direction the projection vanishes, so of the requested
  // angle and three more 45 degrees apart the first that leaves (almost) no such area is used.
  std::vector<Eigen::Vector3d> face_normal(layer.triangles.size(), Eigen::Vector3d::Zero());
  std::vector<double> face_area(layer.triangles.size(), 0.0);
  double total_area = 0.0;
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    const auto& t = layer.triangles[f];
    const Eigen::Vector3d n = (layer.vertices[t[1]] - layer.vertices[t[0]])
                                  .cross(layer.vertices[t[2]] - layer.vertices[t[0]]);
    face_area[f] = 0.5 * n.norm();
    total_area += face_area[f];
    if (n.norm() > 0.0) face_normal[f] = n.normalized();
  }
  constexpr double kLeast = 0.2;  // |projection| below this: no direction there
  const auto direction_at = [&](const Eigen::Vector3d& u, std::size_t f) {
    const Eigen::Vector3d d = u - u.dot(face_normal[f]) * face_normal[f];
    return d.norm() > kLeast ? Eigen::Vector3d(d.normalized()) : Eigen::Vector3d::Zero();
  };
  Eigen::Vector3d u = Eigen::Vector3d::Zero();
  double least_missing = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 4; ++k) {
    const double angle = options.infill_angle_rad + k * 0.25 * std::numbers::pi;
    const Eigen::Vector3d candidate(std::cos(angle), std::sin(angle), 0.0);
    double missing = 0.0;
    for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
      if (direction_at(candidate, f).isZero()) missing += face_area[f];
    }
    if (missing < least_missing) {
      least_missing = missing;
      u = candidate;
    }
    if (missing <= 1e-3 * total_area) break;
  }
  std::vector<Eigen::Vector3d> directions(layer.triangles.size());
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) directions[f] = direction_at(u, f);
  const Eigen::VectorXd p = solver.integrate(directions);
  const double lo = p.minCoeff(), hi = p.maxCoeff();
  std::vector<double> levels;
  for (double level = (std::floor(lo / w) + 0.5) * w; level <= hi; level += w)
    levels.push_back(level);
  std::vector<Polyline> lines = iso_curves(layer, p, levels, &phi, (options.contours + 0.25) * w);
  // Short fragments (where a line just reaches into the region inside the contours) are short
  // extrusions, not dropped: the spot they are in is farther than w from every other path.
  std::erase_if(lines, [&](const Polyline& l) { return length_of(l) < kShortest * w; });
  std::vector<Toolpath> fragments;
  for (const auto& l : lines) fragments.push_back(resample(l, options.step_mm, false));

  std::vector<char> taken(fragments.size(), 0);
  const double join2 = options.join_factor * w * options.join_factor * w;
  Toolpath* open = nullptr;
  for (std::size_t n = 0; n < fragments.size(); ++n) {
    double best_d = 0.0;
    Toolpath& f = fragments[take_nearest(fragments, taken, at, best_d)];
    if (open && best_d <= join2) {
      open->points.insert(open->points.end(), f.points.begin(), f.points.end());
      open->normals.insert(open->normals.end(), f.normals.begin(), f.normals.end());
    } else {
      paths.push_back(std::move(f));
      open = &paths.back();
    }
    at = open->points.back();
  }
  // Deep in the infill (every corner 2 w or more beyond where the lines are clipped) the lines
  // are the iso-curves of P, w / |grad P| apart: where |grad P| >= 0.6 on every triangle
  // around the corners they are at most 1.67 w apart, so no point there is farther than w from
  // one and the gap search skips those triangles (48 % of the bridge's refined triangles; the
  // bridge test's samples there are all covered).
  const std::vector<Eigen::Vector3d> grad_p = gradient(layer, p);
  std::vector<double> least(layer.vertices.size(), std::numeric_limits<double>::infinity());
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    for (const int v : layer.triangles[f]) least[v] = std::min(least[v], grad_p[f].norm());
  }
  const double deep = (options.contours + 0.25) * w + 2.0 * w;
  std::vector<char> regular(layer.triangles.size(), 0);
  for (std::size_t f = 0; f < layer.triangles.size(); ++f) {
    regular[f] = 1;
    for (const int v : layer.triangles[f])
      regular[f] = regular[f] && phi[v] >= deep && least[v] >= 0.6;
  }
  fill_gaps(layer, solver.geometry(), w, paths, regular);
  return paths;
}

}  // namespace trunnion::planner
