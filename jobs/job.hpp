// A curved-layer job as the planner consumes it: layers of waypoints, read one layer at a
// time so that memory does not grow with the number of layers.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "io/diagnostic.hpp"

namespace trunnion::planner {

enum class Tool { model = 0, support = 1 };

struct Waypoint {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  // part frame
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();      // unit nozzle axis, part frame
  // True when the move into this waypoint is a travel (a new section starts here), not
  // extrusion. Always true for a layer's first waypoint.
  bool travel_before = false;
  // Bead size; 0 means "from the profile" (width) or "from the layer spacing" (height).
  double width_mm = 0.0;
  double height_mm = 0.0;
  int source_line = 0;  // 1-based line in the layer's file, for messages
};

struct Layer {
  std::string name;            // file stem, e.g. "10201" or "11200S"
  std::filesystem::path file;  // where it was read from
  std::size_t index = 0;       // 0-based position in print order
  Tool tool = Tool::model;
  // Where the layer sits in its source's own numbering: for the research tools' names,
  // layer*100+piece ("10201" = layer 102, piece 1) when any name of the set is 100 or more,
  // else the plain number and piece 0; for native jobs, the manifest position and piece 0.
  int source_layer = 0;
  int source_piece = 0;
  std::vector<Waypoint> waypoints;
  std::size_t repaired_normals = 0;  // isolated bad normals replaced from their neighbours
  std::size_t flipped_normals = 0;   // normals reversed by the whole-file flip rule
};

// Something that yields a job's layers in print order.
class JobSource {
 public:
  virtual ~JobSource() = default;
  virtual std::size_t layer_count() const = 0;
  // Reads the next layer into `layer`. Returns false at the end or on error; errors (with
  // file:line) are appended to `errors`, and a layer with errors is never returned.
  virtual bool next(Layer& layer, std::vector<Diagnostic>& errors) = 0;
};

}  // namespace trunnion::planner
