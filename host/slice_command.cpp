#include "host/slice_command.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <numbers>
#include <system_error>

#include "slicer/iso_layers.hpp"

namespace trunnion::host {

int slice_model(const profile::MachineProfile& profile, const SliceRequest& request,
                std::ostream& out, std::ostream& err, SliceOutcome* outcome) {
  SliceOutcome result;
  std::vector<Diagnostic> errors;
  std::optional<planner::TetMesh> mesh = planner::read_tet_mesh(request.model, errors);
  std::optional<std::vector<double>> field;
  if (mesh) field = planner::read_scalar_field(request.field, mesh->vertices.size(), errors);
  if (!mesh || !field) {
    err << format_diagnostics(errors);
    return 1;
  }
  planner::LayerSpacing spacing;
  spacing.t_min_mm = request.t_min_mm.value_or(profile.layers.min_mm);
  spacing.t_max_mm = request.t_max_mm.value_or(profile.layers.max_mm);
  spacing.first_layer_mm = request.first_layer_mm.value_or(spacing.t_min_mm);
  if (!(spacing.t_min_mm > 0.0) || spacing.t_max_mm < 2.0 * spacing.t_min_mm) {
    err << fmt::format(
        "layer thickness {} to {} mm: expected t_min > 0 and t_max >= 2 t_min, "
        "so that partial layers can halve a gap\n",
        spacing.t_min_mm, spacing.t_max_mm);
    return 1;
  }
  planner::ToolpathOptions paths;
  paths.width_mm = request.width_mm.value_or(profile.model_extruder.line_width_mm);
  paths.contours = request.contours;
  paths.infill = request.infill;
  paths.step_mm = request.step_mm;

  const planner::PlacementResult placed = planner::place_model(*mesh, *field, request.placement);
  result.field_flipped = placed.field_flipped;
  auto gradients = planner::tet_gradients(*mesh, *field);
  result.field_scale = planner::median_gradient_norm(gradients, planner::tet_volumes(*mesh));
  if (!(result.field_scale > 0.0)) {
    err << fmt::format("{}: the field is constant, expected one that rises through the model\n",
                       request.field.string());
    return 1;
  }
  for (double& g : *field) g /= result.field_scale;
  for (auto& g : gradients) g /= result.field_scale;
  const auto levels = planner::choose_layer_levels(*mesh, *field, gradients, spacing);

  // The first layer on the platform: the model is raised until the first layer's lowest
  // waypoint, where the nozzle lays the first bead on the platform, is at the first layer's
  // height c (plus --translate's z); not with --keep-position. Elsewhere a curved first layer
  // rises above that; wherever it is more than t_max above the platform, the thickest bead the
  // profile prints cannot reach down to the platform from it and it would be printed in the
  // air: refused unless allowed. Nothing but the platform is under the first layer.
  std::size_t first = 0;
  std::vector<planner::Toolpath> first_paths;
  paths.infill_angle_rad = request.infill_angle_rad;
  for (; first < levels.size() && first_paths.empty(); ++first) {
    first_paths = planner::layer_toolpaths(
        planner::extract_iso_surface(*mesh, *field, gradients, levels[first].iso,
                                     levels[first].tet_mask),
        paths);
  }
  if (!first_paths.empty()) {
    double low = std::numeric_limits<double>::infinity(), high = -low;
    for (const auto& path : first_paths) {
      for (const auto& p : path.points) low = std::min(low, p.z()), high = std::max(high, p.z());
    }
    // Raised, never lowered: lowering would put the model's bottom, and the later layers that
    // reach down to it, under the platform.
    if (request.placement.on_platform) {
      result.first_layer_lift_mm =
          std::max(0.0, spacing.first_layer_mm + request.placement.translation_mm.z() - low);
      for (auto& v : mesh->vertices) v.z() += result.first_layer_lift_mm;
    }
    low += result.first_layer_lift_mm;
    high += result.first_layer_lift_mm;
    result.first_layer_low_mm = low;
    result.first_layer_high_mm = high;
    Eigen::Vector3d highest = Eigen::Vector3d::Zero();
    for (const auto& path : first_paths) {
      for (Eigen::Vector3d p : path.points) {
        p.z() += result.first_layer_lift_mm;
        if (p.z() > spacing.t_max_mm + 1e-9) ++result.first_layer_in_air;
        if (p.z() >= high) highest = p;
      }
      result.first_layer_waypoints += path.points.size();
    }
    if (low < -1e-9) {
      err << fmt::format(
          "{}: the first layer's lowest waypoint is {:.3f} mm below the platform, expected it on "
          "or above (place the model on the platform, without --keep-position)\n",
          request.model.string(), -low);
      return 1;
    }
    if (result.first_layer_in_air > 0) {
      const std::string what = fmt::format(
          "{}: {} of the first layer's {} waypoints are more than t_max ({} mm) above the "
          "platform, up to {:.3f} mm at ({:.2f}, {:.2f}): the first layer does not lie on the "
          "platform there and would print in the air; expected a field whose lowest iso-surface "
          "follows the platform where the model stands on it",
          request.model.string(), result.first_layer_in_air, result.first_layer_waypoints,
          spacing.t_max_mm, high, highest.x(), highest.y());
      if (!request.allow_first_layer_in_air) {
        err << what << " (--allow-first-layer-in-air prints it anyway)\n";
        return 1;
      }
      err << "warning: " << what << '\n';
    }
  }

  std::error_code ec;
  std::filesystem::create_directories(request.job_out, ec);
  if (request.layers_obj) std::filesystem::create_directories(*request.layers_obj, ec);
  if (ec) {
    err << fmt::format("cannot create the output directories: {}\n", ec.message());
    return 1;
  }
  std::string manifest = fmt::format(
      "format: trunnion-job\nversion: 1\nname: {}\nframe: z-up\nunits: mm\n"
      "# sliced by trunnion slice: {} layers from iso-values of the field (t_min {} mm, t_max {} "
      "mm, field scale {:.6g} per mm{})\ndefaults:\n  width: {}\nlayers:\n",
      request.model.stem().string(), levels.size(), spacing.t_min_mm, spacing.t_max_mm,
      result.field_scale, placed.field_flipped ? ", flipped" : "", paths.width_mm);
  std::size_t index = 0;
  for (std::size_t i = 0; i < levels.size(); ++i) {
    const auto& level = levels[i];
    const planner::LayerMesh layer =
        planner::extract_iso_surface(*mesh, *field, gradients, level.iso, level.tet_mask);
    paths.infill_angle_rad =
        request.infill_angle_rad + (index % 2 == 1 ? 0.5 * std::numbers::pi : 0.0);
    const auto toolpaths = planner::layer_toolpaths(layer, paths);
    if (toolpaths.empty()) continue;
    const std::string name = fmt::format("layer_{:04}.txt", index);
    if (request.layers_obj) {
      const auto obj_path = *request.layers_obj / fmt::format("layer_{:04}.obj", index);
      std::ofstream obj(obj_path);
      planner::write_obj(layer, obj);
      if (!obj) {
        err << fmt::format("{}: cannot write the layer mesh\n", obj_path.string());
        return 1;
      }
    }
    std::ofstream file(request.job_out / name);
    file << fmt::format("# layer {} of the slice, iso {:.4f} mm{}\n", index, level.iso,
                        level.partial ? ", partial" : "");
    for (const auto& path : toolpaths) {
      for (std::size_t k = 0; k < path.points.size(); ++k) {
        const auto& p = path.points[k];
        const auto& n = path.normals[k];
        file << fmt::format("{:.4f} {:.4f} {:.4f} {:.5f} {:.5f} {:.5f}{}\n", p.x(), p.y(), p.z(),
                            n.x(), n.y(), n.z(), k == 0 ? " travel" : "");
        if (k > 0) result.path_length_mm += (p - path.points[k - 1]).norm();
      }
      result.waypoints += path.points.size();
    }
    result.toolpaths += toolpaths.size();
    if (!file) {
      err << fmt::format("{}: cannot write the layer\n", (request.job_out / name).string());
      return 1;
    }
    manifest += fmt::format("  - file: {}\n", name);
    ++index;
    if (level.partial) ++result.partial_layers;
  }
  result.layers = index;
  if (index == 0) {
    err << fmt::format(
        "{}: no layer has a toolpath; expected a model wider than the bead ({} "
        "mm) and a field that rises through it\n",
        request.model.string(), paths.width_mm);
    return 1;
  }
  std::ofstream yaml(request.job_out / "job.yaml");
  yaml << manifest;
  if (!yaml) {
    err << fmt::format("{}: cannot write the manifest\n", (request.job_out / "job.yaml").string());
    return 1;
  }
  out << fmt::format(
      "sliced {}: {} layers ({} partial), {} toolpaths, {} waypoints, {:.0f} mm of path; field "
      "scale {:.6g} per mm{}; first layer {:.3f} to {:.3f} mm above the platform\n",
      request.model.string(), result.layers, result.partial_layers, result.toolpaths,
      result.waypoints, result.path_length_mm, result.field_scale,
      result.field_flipped ? ", flipped so that it rises from the platform" : "",
      result.first_layer_low_mm, result.first_layer_high_mm);
  if (outcome) *outcome = result;
  return 0;
}

}  // namespace trunnion::host
