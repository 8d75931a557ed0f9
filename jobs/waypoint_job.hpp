// The research tools' waypoint directories (MultiAxis_3DP_MotionPlanning and its data sets):
// one text file per curved layer, one "x y z nx ny nz" waypoint per line, no travel flags.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "io/diagnostic.hpp"
#include "jobs/job.hpp"
#include "jobs/layer_normals.hpp"

namespace trunnion::planner {

struct WaypointJobOptions {
  // A step longer than this between consecutive waypoints is a travel (a new section).
  double model_jump_mm = 5.0;
  double support_jump_mm = 6.0;
  // The files are Y-up (bunnyHead): map y' = -z, z' = y for positions and normals.
  bool y_up = false;
  // Extra placement from the command line, added to every position after the frame mapping;
  // the profile's part_origin is separate and applied by the kinematics.
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
  // The research data's normal sign is not consistent per file: when more than this share
  // of a file's normals point down (nz < 0), every normal of the file is reversed.
  double flip_fraction = 0.2;
  NormalRepairOptions normals;
};

// True when `a` sorts before `b` with runs of digits compared as numbers ("2" < "10",
// "9900" < "10000S"); ties in value are broken by the plain text, so the order is total.
bool natural_less(std::string_view a, std::string_view b);

// Parses one layer file's text into `layer.waypoints`: applies the frame mapping, placement,
// flip rule, travel rule and normal repair. `layer.file` (for messages) and `layer.tool` must
// be set already; waypoints and counters are reset. Returns false, with errors, when the
// text is not a valid layer; the layer must not be used then.
bool parse_waypoint_layer(std::string_view text, const WaypointJobOptions& options, Layer& layer,
                          std::vector<Diagnostic>& errors);

class WaypointJob final : public JobSource {
 public:
  // Lists and sorts the .txt layer files of `directory` and checks their names; reads none of
  // them. Returns nullptr, with errors, when it is not a usable waypoint directory.
  static std::unique_ptr<WaypointJob> open(const std::filesystem::path& directory,
                                           const WaypointJobOptions& options,
                                           std::vector<Diagnostic>& errors);

  std::size_t layer_count() const override { return files_.size(); }
  // Reads the next file. After an error the job moves on, so calling again reads the
  // following layer and a caller can report every bad file in one pass.
  bool next(Layer& layer, std::vector<Diagnostic>& errors) override;

 private:
  struct LayerFile {
    std::filesystem::path path;
    std::string name;  // stem
    Tool tool = Tool::model;
    int source_layer = 0;
    int source_piece = 0;
  };

  WaypointJob(std::vector<LayerFile> files, const WaypointJobOptions& options)
      : files_(std::move(files)), options_(options) {}

  std::vector<LayerFile> files_;
  WaypointJobOptions options_;
  std::size_t next_index_ = 0;
  std::string text_;  // the current file, reused so reading allocates once per job
};

}  // namespace trunnion::planner
