// Normal clean-up shared by every job reader: renormalise, and repair an isolated bad normal
// from its neighbours instead of letting it reach the inverse kinematics.
#pragma once

#include <Eigen/Core>
#include <numbers>
#include <vector>

#include "io/diagnostic.hpp"
#include "jobs/job.hpp"

namespace trunnion::planner {

struct NormalRepairOptions {
  // A normal this far from both of its neighbours, while they agree with each other within
  // `neighbour_agreement_rad`, is an outlier (a flipped or sideways normal), not a real turn.
  double outlier_angle_rad = 60.0 * std::numbers::pi / 180.0;
  double neighbour_agreement_rad = 30.0 * std::numbers::pi / 180.0;
  // Shorter than this is "zero length": there is no direction to renormalise.
  double min_length = 1e-9;
};

// Renormalises every normal of `layer` and replaces each isolated bad one (zero length, not
// finite, or an outlier) by the normalised average of its neighbours (at a layer end, by its
// one neighbour), counting them in layer.repaired_normals. A bad normal that cannot be
// repaired (a run of two or more, no neighbour, neighbours pointing opposite ways) is
// reported against layer.file and the waypoint's source_line. Returns false when any was.
bool repair_normals(Layer& layer, std::vector<Diagnostic>& errors,
                    const NormalRepairOptions& options = {});

// Whether the angle between two unit vectors, acos(clamp(a·b, -1, 1)), exceeds `angle_rad`:
// the same answer as computing it, decided on the dot product against cos(angle_rad) where the
// two are more than 1e-9 apart (|acos x - acos y| >= |x - y|, so the angle is then over 1e-9
// from the threshold, far beyond acos's and cos's rounding), computed only in between.
class AngleAbove {
 public:
  explicit AngleAbove(double angle_rad);
  bool operator()(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const;

 private:
  double angle_rad_;
  // a·b above `not_above_` is an angle below the threshold, below `above_` one above it;
  // both NaN (always compute) for a threshold outside (0.001, 3.14) rad.
  double not_above_;
  double above_;
};

// The research tools' Y-up part frame to trunnion's Z-up one: y' = -z, z' = y.
inline Eigen::Vector3d y_up_to_z_up(const Eigen::Vector3d& v) {
  return {v.x(), -v.z(), v.y()};
}

}  // namespace trunnion::planner
