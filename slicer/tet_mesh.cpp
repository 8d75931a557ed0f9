#include "slicer/tet_mesh.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <utility>

namespace trunnion::planner {

std::vector<double> tet_volumes(const TetMesh& mesh) {
  std::vector<double> out(mesh.tets.size());
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    const auto& v = mesh.tets[t];
    const Eigen::Vector3d& p0 = mesh.vertices[v[0]];
    out[t] =
        (mesh.vertices[v[1]] - p0).dot((mesh.vertices[v[2]] - p0).cross(mesh.vertices[v[3]] - p0)) /
        6.0;
  }
  return out;
}

std::vector<Eigen::Vector3d> tet_gradients(const TetMesh& mesh, const std::vector<double>& field) {
  std::vector<Eigen::Vector3d> out(mesh.tets.size(), Eigen::Vector3d::Zero());
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    const auto& v = mesh.tets[t];
    Eigen::Matrix3d edges;
    Eigen::Vector3d rise;
    for (int k = 0; k < 3; ++k) {
      edges.row(k) = (mesh.vertices[v[k + 1]] - mesh.vertices[v[0]]).transpose();
      rise[k] = field[v[k + 1]] - field[v[0]];
    }
    const double scale = edges.cwiseAbs().maxCoeff();
    if (!(scale > 0.0) || std::abs(edges.determinant()) < 1e-12 * scale * scale * scale) continue;
    out[t] = edges.partialPivLu().solve(rise);
  }
  return out;
}

double median_gradient_norm(const std::vector<Eigen::Vector3d>& gradients,
                            const std::vector<double>& volumes) {
  std::vector<std::pair<double, double>> norm_volume;
  double total = 0.0;
  for (std::size_t t = 0; t < gradients.size(); ++t) {
    const double v = std::abs(volumes[t]);
    const double n = gradients[t].norm();
    if (v > 0.0 && n > 0.0) {
      norm_volume.emplace_back(n, v);
      total += v;
    }
  }
  if (norm_volume.empty()) return 0.0;
  std::sort(norm_volume.begin(), norm_volume.end());
  double acc = 0.0;
  for (const auto& [n, v] : norm_volume) {
    acc += v;
    if (acc >= 0.5 * total) return n;
  }
  return norm_volume.back().first;
}

PlacementResult place_model(TetMesh& mesh, std::vector<double>& field, const Placement& placement) {
  PlacementResult result;
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  if (placement.y_up) r << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  const auto about = [](int axis, double angle) {
    return Eigen::AngleAxisd(angle, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
  };
  r = about(2, placement.rotation_rad.z()) * about(1, placement.rotation_rad.y()) *
      about(0, placement.rotation_rad.x()) * r;
  for (auto& p : mesh.vertices) p = r * p;

  bool flip = placement.flip_field == Placement::FieldFlip::yes;
  if (placement.flip_field == Placement::FieldFlip::automatic) {
    const auto gradients = tet_gradients(mesh, field);
    const auto volumes = tet_volumes(mesh);
    double rise = 0.0;
    for (std::size_t t = 0; t < gradients.size(); ++t) {
      rise += std::abs(volumes[t]) * gradients[t].z();
    }
    flip = rise < 0.0;
  }
  if (flip && !field.empty()) {
    const double top = *std::max_element(field.begin(), field.end());
    for (double& g : field) g = top - g;
  }
  result.field_flipped = flip;

  Eigen::Vector3d shift = placement.translation_mm;
  if (placement.on_platform && !mesh.vertices.empty()) {
    Eigen::Vector3d lo = mesh.vertices.front(), hi = lo;
    for (const auto& p : mesh.vertices) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    shift += Eigen::Vector3d(-0.5 * (lo.x() + hi.x()), -0.5 * (lo.y() + hi.y()), -lo.z());
  }
  for (auto& p : mesh.vertices) p += shift;
  result.shift_mm = shift;
  return result;
}

}  // namespace trunnion::planner
