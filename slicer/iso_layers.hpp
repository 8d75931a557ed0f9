// Curved layers of a sliced model: iso-surfaces of the governing field by marching tetrahedra,
// at iso-values chosen as the Reinforced FDM paper's §5.3 does (docs/slicing.md).
#pragma once

#include <Eigen/Core>
#include <array>
#include <ostream>
#include <vector>

#include "slicer/tet_mesh.hpp"

namespace trunnion::planner {

// A triangle mesh; vertices on the same tet edge are shared, so it is watertight wherever the
// iso-surface is inside the model.
struct LayerMesh {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<Eigen::Vector3d> normals;  // unit, along the field's gradient (away from printed)
  std::vector<std::array<int, 3>> triangles;  // counter-clockwise seen from the normal side
  double iso = 0.0;
  bool partial = false;
};

// The iso-surface G = iso over the tets whose `mask` entry is non-zero (all of them when
// `mask` is empty). `gradients` are tet_gradients(mesh, G). Vertices closer than weld_mm are
// merged and the triangles this collapses are dropped.
LayerMesh extract_iso_surface(const TetMesh& mesh, const std::vector<double>& field,
                              const std::vector<Eigen::Vector3d>& gradients, double iso,
                              const std::vector<char>& mask = {}, double weld_mm = 1e-3);

struct LayerSpacing {
  double t_min_mm = 0.3;        // every layer at least this far above the one below
  double t_max_mm = 0.8;        // nowhere farther than this: partial layers fill in
  double first_layer_mm = 0.3;  // c: the first layer is at g_min + c/2
};

struct LayerLevel {
  double iso = 0.0;
  bool partial = false;
  std::vector<char> tet_mask;  // for a partial layer: the tets it covers
};

// Iso-values in print order for a field in mm (divided by median_gradient_norm). Each step
// from one full layer to the next is the smallest whose distance, bounded below by step /
// max |gradient| over the tets it spans, is at least t_min; wherever step / |gradient| of a tet
// exceeds t_max, partial layers halve the gap (recursively) over just those tets. Requires
// t_max >= 2 t_min, so halving never goes below t_min.
std::vector<LayerLevel> choose_layer_levels(const TetMesh& mesh, const std::vector<double>& field,
                                            const std::vector<Eigen::Vector3d>& gradients,
                                            const LayerSpacing& spacing);

// Wavefront OBJ: "v x y z", "vn nx ny nz", "f a//a b//b c//c" (1-based).
void write_obj(const LayerMesh& layer, std::ostream& out);

}  // namespace trunnion::planner
