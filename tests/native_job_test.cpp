#include "jobs/native_job.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "job_test_support.hpp"

namespace trunnion::planner {
namespace {

using trunnion::testing::ScratchDirectory;

const std::string kDemo = std::string(TRUNNION_SOURCE_DIR) + "/examples/native_demo";

constexpr std::string_view kMinimalManifest =
    "format: trunnion-job\nversion: 1\nname: t\nlayers:\n  - file: a.txt\n";

std::string manifest_errors(std::string_view yaml) {
  const ManifestResult result = parse_job_manifest(yaml, "job.yaml");
  EXPECT_EQ(result.manifest.has_value(), result.errors.empty());
  return format_diagnostics(result.errors);
}

std::string parse_layer(std::string_view text, Layer& layer, const JobManifest& manifest = {},
                        const JobManifest::LayerEntry& entry = {}) {
  layer.file = "j/a.txt";
  std::vector<Diagnostic> errors;
  const bool ok = parse_native_layer(text, manifest, entry, layer, errors);
  EXPECT_EQ(ok, errors.empty());
  return format_diagnostics(errors);
}

TEST(NativeJob, ReadsTheShippedDemo) {
  std::vector<Diagnostic> errors;
  auto job = NativeJob::open(kDemo, errors);
  ASSERT_TRUE(job) << format_diagnostics(errors);
  EXPECT_EQ(job->manifest().name, "native demo ring");
  ASSERT_EQ(job->layer_count(), 4u);
  std::vector<Layer> layers;
  Layer layer;
  while (job->next(layer, errors)) layers.push_back(layer);
  ASSERT_TRUE(errors.empty()) << format_diagnostics(errors);
  ASSERT_EQ(layers.size(), 4u);
  EXPECT_EQ(layers[0].tool, Tool::support);
  EXPECT_EQ(layers[0].name, "support_0");
  EXPECT_EQ(layers[3].tool, Tool::model);
  std::size_t waypoints = 0, travels = 0;
  for (const Layer& l : layers) {
    waypoints += l.waypoints.size();
    for (const Waypoint& w : l.waypoints) travels += w.travel_before ? 1 : 0;
    EXPECT_EQ(l.repaired_normals, 0u);
  }
  EXPECT_EQ(waypoints, 203u);
  EXPECT_EQ(travels, 7u);  // each layer's start, and the inner loop of each ring layer
  // The top layer: outer wall 0.4 x 0.2 mm from its fields, inner loop from the defaults,
  // nozzle axis 20 degrees off vertical. Line 3 is the first waypoint, after two comments.
  const Layer& top = layers[3];
  EXPECT_EQ(top.waypoints[0].source_line, 3);
  EXPECT_DOUBLE_EQ(top.waypoints[0].width_mm, 0.4);
  EXPECT_DOUBLE_EQ(top.waypoints[0].height_mm, 0.2);
  EXPECT_TRUE(top.waypoints[37].travel_before);
  EXPECT_DOUBLE_EQ(top.waypoints[37].width_mm, 0.5);
  EXPECT_DOUBLE_EQ(top.waypoints[37].height_mm, 0.3);
  EXPECT_NEAR(std::acos(top.waypoints[10].normal.z()), 20.0 * std::numbers::pi / 180.0, 1e-5);
}

TEST(NativeJob, ManifestRejectsUnknownKeysWithLineAndColumn) {
  EXPECT_EQ(manifest_errors(std::string(kMinimalManifest) + "colour: red\n"),
            "job.yaml:6:1: unknown key 'colour', expected one of: format, version, name, frame, "
            "units, defaults, layers\n");
  EXPECT_EQ(manifest_errors("format: trunnion-job\nversion: 1\nname: t\nlayers:\n"
                            "  - file: a.txt\n    speed: 3\n"),
            "job.yaml:6:5: unknown key 'speed' in 'layers[0]', expected one of: file, tool, "
            "width, height\n");
}

TEST(NativeJob, ManifestChecksValues) {
  EXPECT_EQ(manifest_errors(std::string(kMinimalManifest)), "");
  EXPECT_EQ(manifest_errors("format: gcode\nversion: 2\nname: t\nframe: x-up\nunits: inch\n"
                            "defaults: {width: -1}\nlayers:\n  - {file: a.txt, tool: glue}\n"
                            "  - {file: ../b.txt}\n"),
            "job.yaml:1:9: 'format' is 'gcode', expected one of: trunnion-job\n"
            "job.yaml:2:10: 'version' is '2', expected one of: 1\n"
            "job.yaml:4:8: 'frame' is 'x-up', expected one of: z-up, y-up\n"
            "job.yaml:5:8: 'units' is 'inch', expected one of: mm\n"
            "job.yaml:6:19: 'defaults.width' is '-1', expected a number from 0 to 10 (exclusive "
            "of the low end)\n"
            "job.yaml:8:25: 'layers[0].tool' is 'glue', expected one of: model, support\n"
            "job.yaml:9:12: 'layers[1].file' is '../b.txt', expected a path inside the job "
            "directory\n");
  EXPECT_EQ(manifest_errors("format: trunnion-job\nversion: 1\nname: t\nlayers: []\n"),
            "job.yaml:4:9: 'layers' must be a non-empty list of {file, tool} entries\n");
  EXPECT_EQ(manifest_errors("- a\n"),
            "job.yaml:1:1: a job manifest must be a YAML mapping with at least format, version, "
            "name and layers\n");
}

TEST(NativeJob, ReportsAMissingLayerFileAtItsManifestEntry) {
  ScratchDirectory dir;
  dir.write("job.yaml", kMinimalManifest);
  std::vector<Diagnostic> errors;
  EXPECT_FALSE(NativeJob::open(dir.path(), errors));
  EXPECT_EQ(format_diagnostics(errors), (dir.path() / "job.yaml").string() +
                                            ":5:11: layer file 'a.txt' does not exist in " +
                                            dir.path().string() + ", expected a file there\n");
  errors.clear();
  EXPECT_FALSE(NativeJob::open(dir.path() / "nowhere", errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].file, (dir.path() / "nowhere").string());
}

TEST(NativeJob, LayerFieldsAndTravel) {
  Layer layer;
  JobManifest::LayerEntry entry;
  entry.width_mm = 0.45;
  EXPECT_EQ(
      parse_layer("0 0 0 0 0 1\n1 0 0 0 0 1 h=0.25\n9 0 0 0 0 1 travel w=0.6\n", layer, {}, entry),
      "");
  ASSERT_EQ(layer.waypoints.size(), 3u);
  EXPECT_TRUE(layer.waypoints[0].travel_before);  // always, without the flag
  EXPECT_FALSE(layer.waypoints[1].travel_before);
  EXPECT_DOUBLE_EQ(layer.waypoints[1].width_mm, 0.45);
  EXPECT_DOUBLE_EQ(layer.waypoints[1].height_mm, 0.25);
  EXPECT_TRUE(layer.waypoints[2].travel_before);
  EXPECT_DOUBLE_EQ(layer.waypoints[2].width_mm, 0.6);
}

TEST(NativeJob, LayerErrorsCarryTheColumn) {
  Layer layer;
  EXPECT_EQ(parse_layer("0 0 0 0 0 1 speed=3\n0 0 0 0 0 1 w=0\n0 0 x 0 0 1\n0 0 0\n", layer),
            "j/a.txt:1:13: unknown field 'speed=3', expected w=<mm>, h=<mm> or travel\n"
            "j/a.txt:2:13: 'w=0' is not a bead width in mm, expected a number above 0 and up to "
            "10\n"
            "j/a.txt:3:5: 'x' is not a finite number, expected 'x y z nx ny nz [w=<mm>] [h=<mm>] "
            "[travel]'\n"
            "j/a.txt:4: expected 6 numbers, found 3; expected 'x y z nx ny nz [w=<mm>] [h=<mm>] "
            "[travel]'\n");
}

TEST(NativeJob, SharesTheNormalRepairAndMapsYUp) {
  JobManifest y_up;
  y_up.y_up = true;
  Layer layer;
  EXPECT_EQ(parse_layer("0 0 0 0 1 0\n1 0 0 0 0 0\n2 0 0 0 1 0\n", layer, y_up), "");
  EXPECT_EQ(layer.repaired_normals, 1u);
  EXPECT_EQ(layer.waypoints[1].normal, Eigen::Vector3d::UnitZ());
  EXPECT_EQ(layer.waypoints[2].position_mm, Eigen::Vector3d(2.0, 0.0, 0.0));
  EXPECT_EQ(parse_layer("0 0 0 0 0 1\n1 0 0 nan 0 1\n2 0 0 0 0 0\n3 0 0 0 0 1\n", layer),
            "j/a.txt:2: 2 bad normals in a row (lines 2 to 3), the first: normal (nan, 0, 1) is "
            "not finite; expected at most one bad normal between good neighbours\n");
}

}  // namespace
}  // namespace trunnion::planner
