#include "slicer/iso_layers.hpp"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <unordered_map>

namespace trunnion::planner {
namespace {

int find_root(std::vector<int>& parent, int i) {
  while (parent[i] != i) {
    parent[i] = parent[parent[i]];
    i = parent[i];
  }
  return i;
}

// Merges vertices joined by an edge shorter than `weld_mm`; drops the triangles this collapses
// and the vertices nothing uses.
void weld(LayerMesh& layer, double weld_mm) {
  const int n = static_cast<int>(layer.vertices.size());
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  const double limit2 = weld_mm * weld_mm;
  for (const auto& t : layer.triangles) {
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      if ((layer.vertices[a] - layer.vertices[b]).squaredNorm() < limit2) {
        const int ra = find_root(parent, a), rb = find_root(parent, b);
        if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
      }
    }
  }
  std::vector<int> remap(n, -1);
  LayerMesh out;
  out.iso = layer.iso;
  out.partial = layer.partial;
  std::vector<Eigen::Vector3d> normal_sum;
  for (const auto& t : layer.triangles) {
    std::array<int, 3> r{};
    for (int k = 0; k < 3; ++k) r[k] = find_root(parent, t[k]);
    if (r[0] == r[1] || r[1] == r[2] || r[0] == r[2]) continue;
    for (int k = 0; k < 3; ++k) {
      if (remap[r[k]] < 0) {
        remap[r[k]] = static_cast<int>(out.vertices.size());
        out.vertices.push_back(layer.vertices[r[k]]);
        normal_sum.push_back(Eigen::Vector3d::Zero());
      }
      normal_sum[remap[r[k]]] += layer.normals[t[k]];
      r[k] = remap[r[k]];
    }
    out.triangles.push_back(r);
  }
  out.normals.resize(out.vertices.size());
  for (std::size_t i = 0; i < out.vertices.size(); ++i) {
    const double norm = normal_sum[i].norm();
    out.normals[i] = norm > 0.0 ? Eigen::Vector3d(normal_sum[i] / norm) : Eigen::Vector3d::UnitZ();
  }
  layer = std::move(out);
}

}  // namespace

LayerMesh extract_iso_surface(const TetMesh& mesh, const std::vector<double>& field,
                              const std::vector<Eigen::Vector3d>& gradients, double iso,
                              const std::vector<char>& mask, double weld_mm) {
  LayerMesh layer;
  layer.iso = iso;
  layer.partial = !mask.empty();
  std::unordered_map<std::uint64_t, int> edge_vertex;
  std::vector<Eigen::Vector3d> normal_sum;
  const std::uint64_t n = mesh.vertices.size();
  const auto vertex_on = [&](int a, int b) {
    if (a > b) std::swap(a, b);
    const std::uint64_t key = static_cast<std::uint64_t>(a) * n + static_cast<std::uint64_t>(b);
    const auto [it, inserted] =
        edge_vertex.try_emplace(key, static_cast<int>(layer.vertices.size()));
    if (inserted) {
      // One of a, b is at or above iso and the other below, so the division is safe.
      const double t = (iso - field[a]) / (field[b] - field[a]);
      layer.vertices.push_back(mesh.vertices[a] + t * (mesh.vertices[b] - mesh.vertices[a]));
      normal_sum.push_back(Eigen::Vector3d::Zero());
    }
    return it->second;
  };
  const auto add_triangle = [&](int p, int q, int r, const Eigen::Vector3d& gradient) {
    const Eigen::Vector3d normal =
        (layer.vertices[q] - layer.vertices[p]).cross(layer.vertices[r] - layer.vertices[p]);
    if (normal.dot(gradient) < 0.0) std::swap(q, r);
    layer.triangles.push_back({p, q, r});
    const double g = gradient.norm();
    const Eigen::Vector3d direction =
        g > 0.0 ? Eigen::Vector3d(gradient / g) : Eigen::Vector3d::Zero();
    // Weighted by area, with a floor so that a vertex of only tiny triangles still gets one.
    const double weight = 0.5 * normal.norm() + 1e-12;
    for (int v : {p, q, r}) normal_sum[v] += weight * direction;
  };
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    if (!mask.empty() && !mask[t]) continue;
    const auto& v = mesh.tets[t];
    std::array<int, 4> above{}, below{};
    int na = 0, nb = 0;
    for (int k = 0; k < 4; ++k) {
      if (field[v[k]] >= iso) {
        above[na++] = v[k];
      } else {
        below[nb++] = v[k];
      }
    }
    if (na == 0 || nb == 0) continue;
    const Eigen::Vector3d& g = gradients[t];
    if (na == 1 || nb == 1) {
      const int lone = na == 1 ? above[0] : below[0];
      const auto& others = na == 1 ? below : above;
      add_triangle(vertex_on(lone, others[0]), vertex_on(lone, others[1]),
                   vertex_on(lone, others[2]), g);
    } else {
      const int ac = vertex_on(above[0], below[0]), ad = vertex_on(above[0], below[1]);
      const int bd = vertex_on(above[1], below[1]), bc = vertex_on(above[1], below[0]);
      add_triangle(ac, ad, bd, g);
      add_triangle(ac, bd, bc, g);
    }
  }
  layer.normals = std::move(normal_sum);
  weld(layer, weld_mm);
  return layer;
}

std::vector<LayerLevel> choose_layer_levels(const TetMesh& mesh, const std::vector<double>& field,
                                            const std::vector<Eigen::Vector3d>& gradients,
                                            const LayerSpacing& spacing) {
  std::vector<LayerLevel> levels;
  if (field.empty() || mesh.tets.empty() || !(spacing.t_min_mm > 0.0) ||
      spacing.t_max_mm < 2.0 * spacing.t_min_mm) {
    return levels;
  }
  const std::size_t count = mesh.tets.size();
  std::vector<double> lo(count), hi(count), slope(count);
  for (std::size_t t = 0; t < count; ++t) {
    const auto& v = mesh.tets[t];
    lo[t] = std::min({field[v[0]], field[v[1]], field[v[2]], field[v[3]]});
    hi[t] = std::max({field[v[0]], field[v[1]], field[v[2]], field[v[3]]});
    slope[t] = gradients[t].norm();
  }
  const double g_min = *std::min_element(field.begin(), field.end());
  const double g_max = *std::max_element(field.begin(), field.end());
  const auto steepest = [&](double a, double b) {
    double s = 0.0;
    for (std::size_t t = 0; t < count; ++t) {
      if (hi[t] >= a && lo[t] <= b) s = std::max(s, slope[t]);
    }
    return s;
  };

  // Partial layers over the tets where (b - a) / slope > t_max, halving the gap.
  // At most 8 halvings (a gap of 256 t_max); a tet without gradient (flat or degenerate) is
  // never filled, it has no thickness to speak of.
  std::function<void(double, double, const std::vector<char>*, int)> fill =
      [&](double a, double b, const std::vector<char>* within, int depth) {
        if (depth > 8) return;
        std::vector<char> mask(count, 0);
        bool any = false;
        for (std::size_t t = 0; t < count; ++t) {
          if (within && !(*within)[t]) continue;
          if (slope[t] > 1e-9 && hi[t] >= a && lo[t] <= b &&
              (b - a) > spacing.t_max_mm * slope[t]) {
            mask[t] = 1;
            any = true;
          }
        }
        if (!any) return;
        const double m = 0.5 * (a + b);
        fill(a, m, &mask, depth + 1);
        levels.push_back({m, true, mask});
        fill(m, b, &mask, depth + 1);
      };

  double a = g_min + 0.5 * spacing.first_layer_mm;
  if (a >= g_max) a = 0.5 * (g_min + g_max);
  levels.push_back({a, false, {}});
  while (true) {
    // Slopes under 1e-3 (the field is in median millimetres) would make steps of microns;
    // partial layers fill such flat stretches instead.
    const double here = steepest(a, a);
    double step = spacing.t_min_mm * (here > 0.0 ? std::max(here, 1e-3) : 1.0);
    for (int i = 0; i < 100; ++i) {
      const double next = spacing.t_min_mm * steepest(a, a + step);
      if (next <= step * (1.0 + 1e-12)) break;
      step = next;
    }
    const double b = a + step;
    if (b >= g_max) break;
    fill(a, b, nullptr, 0);
    levels.push_back({b, false, {}});
    a = b;
  }
  return levels;
}

void write_obj(const LayerMesh& layer, std::ostream& out) {
  out << fmt::format("# trunnion layer, iso {:.6f}{}\n", layer.iso,
                     layer.partial ? ", partial" : "");
  for (const auto& v : layer.vertices)
    out << fmt::format("v {:.5f} {:.5f} {:.5f}\n", v.x(), v.y(), v.z());
  for (const auto& v : layer.normals)
    out << fmt::format("vn {:.5f} {:.5f} {:.5f}\n", v.x(), v.y(), v.z());
  for (const auto& t : layer.triangles) {
    out << fmt::format("f {0}//{0} {1}//{1} {2}//{2}\n", t[0] + 1, t[1] + 1, t[2] + 1);
  }
}

}  // namespace trunnion::planner
