// Planar G-code from ordinary slicers (PrusaSlicer, Cura) as a job: the extruding moves become
// waypoints with the nozzle axis held at +Z, so the same planner pipeline prints the file with
// the rotary axes still (docs/job-format.md, "Planar G-code").
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "io/diagnostic.hpp"
#include "jobs/job.hpp"

namespace trunnion::planner {

struct GcodeJobOptions {
  // The filament the slicer sliced for: E is millimetres of this filament.
  double filament_diameter_mm = 1.75;
  // Extra placement from the command line, added to every position.
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
};

// What the reader did with the lines it did not turn into waypoints.
struct GcodeStatistics {
  std::uint64_t lines = 0;
  std::uint64_t ignored_commands = 0;        // M104, M106, G4, ... and lines without a command
  std::uint64_t retractions = 0;             // E decreasing without XY motion
  std::uint64_t unknown_position_moves = 0;  // extruding moves skipped: position not known
  std::uint64_t arcs = 0;                    // G2/G3 moves, linearised
  double extruded_mm = 0.0;                  // filament of the moves that became waypoints
};

// True for a regular file whose name ends in .gcode, .gco or .g (any case).
bool is_gcode_file(const std::filesystem::path& path);

// True when the line is a slicer's layer marker (";LAYER_CHANGE", ";LAYER:<n>"). A file with
// any marker is split at markers only; one without is split where Z rises between extrusions.
bool is_layer_marker(std::string_view line);

// The G-code state machine: lines in, layers out, strictly in order. Holds one layer.
class GcodeReader {
 public:
  GcodeReader(const GcodeJobOptions& options, std::filesystem::path file, bool layer_markers);

  // Reads line `number` (1-based). Returns true when the line finished a layer, which is then
  // moved into `done`. Errors (file:line[:col]) are appended; reading can go on after them.
  bool feed(std::string_view line, int number, Layer& done, std::vector<Diagnostic>& errors);
  // The end of the input: returns true with the last layer, if it has waypoints.
  bool finish(Layer& done);

  const GcodeStatistics& statistics() const { return stats_; }

 private:
  struct Word {
    char letter = 0;
    std::optional<double> value;  // absent for a bare letter ("G28 X")
  };

  bool next_word(std::string_view line, std::size_t& position, Word& word, int number,
                 std::vector<Diagnostic>& errors) const;
  bool move(std::string_view line, std::size_t position, int number, bool arc, bool clockwise,
            Layer& done, std::vector<Diagnostic>& errors);
  bool extrude(const Eigen::Vector3d& from, const Eigen::Vector3d& to, double e_delta, int number,
               bool may_split, Layer& done, std::vector<Diagnostic>& errors);
  void start_piece();
  void marker(std::string_view comment, int number, std::vector<Diagnostic>& errors);

  GcodeJobOptions options_;
  std::filesystem::path file_;
  std::string file_name_;
  bool layer_markers_ = false;
  double filament_area_mm2_ = 0.0;

  // Machine state. Positions are unknown until set absolutely (or by G92).
  std::array<std::optional<double>, 3> position_;
  double e_ = 0.0;
  bool relative_ = false;    // G91
  bool e_relative_ = false;  // M83 (G91 makes E relative as well)
  Tool tool_ = Tool::model;

  // The slicer's layer the next extrusion belongs to.
  int slicer_layer_ = -1;                // -1: before the first marker ("start")
  std::uint64_t layer_serial_ = 0;       // bumped by every marker or Z rise
  std::optional<double> marker_z_;       // ;Z: of the current marked layer
  std::optional<double> marker_height_;  // ;HEIGHT:, until the next marker
  bool seen_extrusion_ = false;          // any extruding move at all (fallback splitting)

  // Geometry of the layer being built.
  std::uint64_t geometry_serial_ = ~std::uint64_t{0};
  double layer_z_ = 0.0;
  double previous_layer_z_ = 0.0;
  double step_height_ = 0.0;
  std::uint64_t height_error_serial_ = ~std::uint64_t{0};

  // The layer being built.
  Layer current_;
  std::uint64_t current_serial_ = ~std::uint64_t{0};
  int piece_ = 0;
  unsigned tools_in_layer_ = 0;  // bit per tool already given a piece of this slicer layer
  bool section_open_ = false;    // the last waypoint is where the nozzle is, still extruding
  std::size_t layers_out_ = 0;
  GcodeStatistics stats_;
};

struct GcodeParse {
  std::vector<Layer> layers;
  GcodeStatistics statistics;
  std::vector<Diagnostic> errors;  // layers is empty when there are any
};

// The whole text at once (tests, fuzzing); `file` names it in messages and layers.
GcodeParse parse_gcode(std::string_view text, const GcodeJobOptions& options,
                       const std::filesystem::path& file);

class GcodeJob final : public JobSource {
 public:
  // Reads the file through once to find every error and count the layers; keeps none of them.
  // Returns nullptr, with errors, when the file cannot be read or has any error.
  static std::unique_ptr<GcodeJob> open(const std::filesystem::path& path,
                                        const GcodeJobOptions& options,
                                        std::vector<Diagnostic>& errors);

  std::size_t layer_count() const override { return layer_count_; }
  // Parses on from where the previous layer ended: the machine state carries across layers.
  bool next(Layer& layer, std::vector<Diagnostic>& errors) override;
  const GcodeStatistics& statistics() const { return statistics_; }

 private:
  GcodeJob(const std::filesystem::path& path, const GcodeJobOptions& options, bool markers,
           std::size_t layer_count, const GcodeStatistics& statistics)
      : path_(path),
        reader_(options, path, markers),
        layer_count_(layer_count),
        statistics_(statistics) {}

  std::filesystem::path path_;
  GcodeReader reader_;
  std::size_t layer_count_ = 0;
  GcodeStatistics statistics_;
  std::ifstream in_;
  std::string line_;
  int line_number_ = 0;
  bool ended_ = false;
};

}  // namespace trunnion::planner
