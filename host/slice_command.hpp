// `trunnion slice --profile P MODEL.tet --field FIELD.txt -o JOBDIR [--layers-obj DIR]`:
// curved layers and their toolpaths from a tetrahedral model and its governing field, written
// as a native job (docs/slicing.md, docs/job-format.md).
#pragma once

#include <filesystem>
#include <optional>
#include <ostream>

#include "machine_profiles/profile.hpp"
#include "slicer/layer_toolpaths.hpp"
#include "slicer/tet_mesh.hpp"

namespace trunnion::host {

struct SliceRequest {
  std::filesystem::path model;  // .tet, or TetGen .node/.ele
  std::filesystem::path field;  // one value per vertex
  std::filesystem::path job_out;
  std::optional<std::filesystem::path> layers_obj;  // one OBJ per layer
  planner::Placement placement;
  // Unset: the profile's layers.min_thickness / max_thickness, the first layer at t_min.
  std::optional<double> t_min_mm, t_max_mm, first_layer_mm;
  int contours = 2;
  bool infill = true;
  double infill_angle_rad = 0.0;  // turned by 90 degrees every other layer
  double step_mm = 1.0;
  std::optional<double> width_mm;  // unset: the profile's model line width
  // Write the job even when part of the first layer is more than t_max above the platform.
  bool allow_first_layer_in_air = false;
};

// What a slice came to.
struct SliceOutcome {
  double field_scale = 0.0;  // raw field units per mm (the median gradient)
  bool field_flipped = false;
  std::size_t layers = 0, partial_layers = 0, toolpaths = 0, waypoints = 0;
  double path_length_mm = 0.0;
  // The first layer: how far the model was raised so that its lowest waypoint is at the first
  // layer's height, the height of its lowest and highest waypoints above the platform, and
  // how many of its waypoints are more than t_max above it.
  double first_layer_lift_mm = 0.0, first_layer_low_mm = 0.0, first_layer_high_mm = 0.0;
  std::size_t first_layer_waypoints = 0, first_layer_in_air = 0;
};

// Reads, slices and writes the job; prints a summary to `out`, errors (file:line: ...) to
// `err`. Returns 0 on success, 1 otherwise; the job directory is complete only on success.
int slice_model(const profile::MachineProfile& profile, const SliceRequest& request,
                std::ostream& out, std::ostream& err, SliceOutcome* outcome = nullptr);

}  // namespace trunnion::host
