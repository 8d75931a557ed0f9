// Normal clean-up shared by every job reader: renormalise, and repair an isolated bad normal
// from its neighbours instead of letting it reach the inverse kinematics.
#pragma once

#include <Eigen/Core>
#include <numbers>
#include <vector>

#include "machine_profiles/diagnostic.hpp"
#include "planner/job.hpp"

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

// The research tools' Y-up part frame to trunnion's Z-up one: y' = -z, z' = y.
inline Eigen::Vector3d y_up_to_z_up(const Eigen::Vector3d& v) {
  return {v.x(), -v.z(), v.y()};
}

}  // namespace trunnion::planner
