// Toolpaths on one curved layer (the Reinforced FDM paper's §5.4, docs/slicing.md):
// contour-parallel loops as iso-curves of the geodesic distance to the layer's boundary (heat
// method), then directional-parallel infill as iso-curves of a field whose gradient follows a
// smooth direction field, trimmed by the contours; fragments whose ends are close are joined.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "slicer/iso_layers.hpp"

namespace trunnion::planner {

// Splits edges longer than max_edge_mm, and interior edges whose both ends are on the boundary
// (where the distance to the boundary would be 0 across a whole triangle), at their middles,
// until none is left (at most 8 rounds). Conforming: shared edges are split once.
void refine_layer(LayerMesh& layer, double max_edge_mm);

// The geodesic distance from every vertex to the mesh's boundary edges by the heat method
// (Crane, Weischedel, Wardetzky 2013) with intrinsically mollified edge lengths, so that the
// slivers marching tetrahedra makes do not break the cotangent Laplacian. A component without
// a boundary gets zeros. Within exact_within_mm of the boundary the heat method's value is
// raised to the straight-line distance to the nearest boundary edge where that is larger (a
// geodesic is never shorter; on the slivers of marching tetrahedra the heat method falls short
// by up to 0.7 mm near the boundary, docs/slicing.md).
Eigen::VectorXd boundary_distance(const LayerMesh& layer, double exact_within_mm = 0.0);

// The least-squares field whose gradient follows `directions` (one tangent vector per
// triangle, zero where there is none): minimises sum area |grad P - d|^2; P is 0 on average.
Eigen::VectorXd integrate_directions(const LayerMesh& layer,
                                     const std::vector<Eigen::Vector3d>& directions);

// A polyline on the layer, with the layer normal at each point.
struct Polyline {
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector3d> normals;
  bool closed = false;  // the last point connects back to the first (not repeated)
};

// The iso-curves f = level for every level, chained across shared edges; with `clip`, only
// the parts where clip >= clip_min.
std::vector<Polyline> iso_curves(const LayerMesh& layer, const Eigen::VectorXd& f,
                                 const std::vector<double>& levels,
                                 const Eigen::VectorXd* clip = nullptr, double clip_min = 0.0);

struct ToolpathOptions {
  double width_mm = 0.45;         // w: the bead width and the spacing of paths
  int contours = 2;               // loops at (k + 0.5) w from the boundary, k = 0..contours-1
  bool infill = true;             // directional-parallel lines inside the contours
  double infill_angle_rad = 0.0;  // the direction field: this XY direction projected on the layer
  double step_mm = 1.0;           // uniform resampling
  double join_factor = 1.5;       // fragments join (no travel) when ends are within this * w
  double max_edge_factor = 3.0;   // the layer mesh is refined to edges of at most this * w
};

// One continuous extrusion: reached by a travel, then printed point to point.
struct Toolpath {
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector3d> normals;
  bool contour = false;
  bool gap_fill = false;  // a short bead where the contours and infill left a gap
};

// Contours, infill, then gap fill: every point of the layer at least w/2 from its edge (by
// straight-line distance to its boundary edges) that the paths leave farther than w from all
// of them gets a short bead (docs/slicing.md).
std::vector<Toolpath> layer_toolpaths(const LayerMesh& layer, const ToolpathOptions& options);

}  // namespace trunnion::planner
