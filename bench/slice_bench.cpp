// On-device slicing end to end on the bridge fixture (tests/data/bridge, 47,520 tets): read
// the model and field, place it as its tool prints it, choose the layers, extract them, lay the
// toolpaths and write the native job to a scratch directory. One core; the target is 10 s.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <numbers>
#include <sstream>

#include "host/slice_command.hpp"
#include "machine_profiles/profile.hpp"
#include "slicer/iso_layers.hpp"

namespace {

using namespace trunnion;

const std::filesystem::path kBridge =
    std::filesystem::path(TRUNNION_SOURCE_DIR) / "tests/data/bridge";

host::SliceRequest bridge_request(const std::filesystem::path& out) {
  host::SliceRequest request;
  request.model = kBridge / "bridge.tet";
  request.field = kBridge / "bridge_scalarField.txt";
  request.job_out = out;
  request.placement.y_up = true;
  request.placement.rotation_rad.x() = std::numbers::pi;
  request.t_min_mm = 0.4;
  request.t_max_mm = 0.8;
  return request;
}

void BM_SliceBridge(benchmark::State& state) {
  const auto loaded = profile::load_profile(std::string(TRUNNION_SOURCE_DIR) +
                                            "/machine_profiles/bc-table-reference.yaml");
  if (!loaded.profile) {
    state.SkipWithError("no profile");
    return;
  }
  const auto out = std::filesystem::temp_directory_path() /
                   ("trunnion-slice-bench-" + std::to_string(::getpid()));
  host::SliceOutcome outcome;
  for (auto _ : state) {
    std::ostringstream log, err;
    if (host::slice_model(*loaded.profile, bridge_request(out), log, err, &outcome) != 0) {
      state.SkipWithError(err.str().c_str());
      break;
    }
  }
  std::filesystem::remove_all(out);
  state.counters["layers"] = static_cast<double>(outcome.layers);
  state.counters["waypoints"] = static_cast<double>(outcome.waypoints);
  state.counters["path_m"] = outcome.path_length_mm / 1000.0;
}

// The layers alone: read, place, choose the iso-values and extract every layer mesh.
void BM_BridgeLayersOnly(benchmark::State& state) {
  std::size_t triangles = 0, layers = 0;
  for (auto _ : state) {
    std::vector<Diagnostic> errors;
    auto mesh = planner::read_tet_mesh(kBridge / "bridge.tet", errors);
    auto field = planner::read_scalar_field(kBridge / "bridge_scalarField.txt",
                                            mesh ? mesh->vertices.size() : 0, errors);
    if (!mesh || !field) {
      state.SkipWithError("cannot read the bridge");
      break;
    }
    planner::Placement placement;
    placement.y_up = true;
    placement.rotation_rad.x() = std::numbers::pi;
    planner::place_model(*mesh, *field, placement);
    auto gradients = planner::tet_gradients(*mesh, *field);
    const double scale = planner::median_gradient_norm(gradients, planner::tet_volumes(*mesh));
    for (double& g : *field) g /= scale;
    for (auto& g : gradients) g /= scale;
    const auto levels = planner::choose_layer_levels(*mesh, *field, gradients, {0.4, 0.8, 0.4});
    triangles = 0;
    for (const auto& level : levels) {
      triangles += planner::extract_iso_surface(*mesh, *field, gradients, level.iso, level.tet_mask)
                       .triangles.size();
    }
    layers = levels.size();
  }
  state.counters["layers"] = static_cast<double>(layers);
  state.counters["triangles"] = static_cast<double>(triangles);
}

}  // namespace

BENCHMARK(BM_SliceBridge)->Unit(benchmark::kSecond)->Iterations(1);
BENCHMARK(BM_BridgeLayersOnly)->Unit(benchmark::kMillisecond)->Iterations(3);
