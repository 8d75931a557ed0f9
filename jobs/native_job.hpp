// trunnion's own job format (docs/job-format.md): a directory with a job.yaml manifest and one
// text file per layer, "x y z nx ny nz [w=<mm>] [h=<mm>] [travel]" per line.
#pragma once

#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "io/diagnostic.hpp"
#include "jobs/job.hpp"
#include "jobs/layer_normals.hpp"

namespace trunnion::planner {

struct JobManifest {
  struct LayerEntry {
    std::string file;  // relative to the job directory
    Tool tool = Tool::model;
    double width_mm = 0.0;  // the layer's default bead size; 0 = from the profile
    double height_mm = 0.0;
    Diagnostic location;  // where the entry's file is named, for "no such file" messages
  };
  std::string name;
  bool y_up = false;  // frame: y-up; positions and normals are mapped to Z-up on reading
  double default_width_mm = 0.0;
  double default_height_mm = 0.0;
  std::vector<LayerEntry> layers;
};

struct ManifestResult {
  std::optional<JobManifest> manifest;  // set exactly when errors is empty
  std::vector<Diagnostic> errors;
};

// Checks every key of the manifest text; unknown keys, wrong types and out-of-range values
// are reported with file:line:col, all at once. Does not look at the layer files.
ManifestResult parse_job_manifest(std::string_view yaml_text, std::string_view source_name);

// Parses one layer file's text into `layer.waypoints` with the entry's bead defaults and the
// manifest's frame, then repairs normals as the waypoint reader does. `layer.file` must be set
// (for messages); waypoints and counters are reset. Returns false, with errors, on bad text.
bool parse_native_layer(std::string_view text, const JobManifest& manifest,
                        const JobManifest::LayerEntry& entry, Layer& layer,
                        std::vector<Diagnostic>& errors);

class NativeJob final : public JobSource {
 public:
  // `path` is the job directory or its job.yaml. Reads and checks the manifest and that every
  // layer file exists; reads no layer. Returns nullptr, with errors, when the job is unusable.
  static std::unique_ptr<NativeJob> open(const std::filesystem::path& path,
                                         std::vector<Diagnostic>& errors);

  const JobManifest& manifest() const { return manifest_; }
  std::size_t layer_count() const override { return manifest_.layers.size(); }
  // As WaypointJob::next: after an error the job moves on to the following layer.
  bool next(Layer& layer, std::vector<Diagnostic>& errors) override;

 private:
  NativeJob(JobManifest manifest, std::filesystem::path directory)
      : manifest_(std::move(manifest)), directory_(std::move(directory)) {}

  JobManifest manifest_;
  std::filesystem::path directory_;
  std::size_t next_index_ = 0;
  std::string text_;
};

}  // namespace trunnion::planner
