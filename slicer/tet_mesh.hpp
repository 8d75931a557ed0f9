// A tetrahedral model before slicing (docs/slicing.md): its placement on the platform, the
// field's gradients and the tets' volumes, and the field's rescaling to millimetres.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "jobs/tet_model.hpp"

namespace trunnion::planner {

// How the model is put on the platform before slicing, in this order: Y-up to Z-up
// (y' = -z, z' = y), rotations about X, then Y, then Z (rad, about the origin), the field
// flip, then (when on_platform) the translation that centres the model's XY bounding box on
// the origin and puts its lowest point at z = 0, then `translation_mm`.
struct Placement {
  bool y_up = false;
  Eigen::Vector3d rotation_rad = Eigen::Vector3d::Zero();
  enum class FieldFlip { automatic, yes, no } flip_field = FieldFlip::automatic;
  bool on_platform = true;
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
};

struct PlacementResult {
  bool field_flipped = false;                          // the field became max - g
  Eigen::Vector3d shift_mm = Eigen::Vector3d::Zero();  // the translation applied in total
};

// Moves the mesh and, with FieldFlip::automatic, flips the field when it falls with height
// (its volume-weighted mean gradient has a negative z), so that layers rise from the platform.
PlacementResult place_model(TetMesh& mesh, std::vector<double>& field, const Placement& placement);

// The field's gradient in every tet (constant per tet), in field units per mm; zero for a
// degenerate tet.
std::vector<Eigen::Vector3d> tet_gradients(const TetMesh& mesh, const std::vector<double>& field);

// Signed volumes, mm^3.
std::vector<double> tet_volumes(const TetMesh& mesh);

// The volume-weighted median of |gradient|: dividing the field by it gives a field whose
// iso-surfaces are, typically, its value apart in mm. Returns 0 for a constant field.
double median_gradient_norm(const std::vector<Eigen::Vector3d>& gradients,
                            const std::vector<double>& volumes);

}  // namespace trunnion::planner
