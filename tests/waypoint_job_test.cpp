#include "jobs/waypoint_job.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "job_test_support.hpp"

namespace trunnion::planner {
namespace {

using trunnion::testing::ScratchDirectory;

const std::string kModel1 = std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint";
const std::string kBunnyHead =
    std::string(TRUNNION_SOURCE_DIR) +
    "/../shared/data/reference/MultiAxis_3DP_MotionPlanning/DataSet/Sorce/bunnyHead/waypoint";

// Reads every layer, failing the test on any error.
std::vector<Layer> read_all(const std::filesystem::path& directory,
                            const WaypointJobOptions& options = {}) {
  std::vector<Diagnostic> errors;
  auto job = WaypointJob::open(directory, options, errors);
  EXPECT_TRUE(job) << format_diagnostics(errors);
  std::vector<Layer> layers;
  if (!job) return layers;
  Layer layer;
  while (job->next(layer, errors)) layers.push_back(layer);
  EXPECT_TRUE(errors.empty()) << format_diagnostics(errors);
  EXPECT_EQ(layers.size(), job->layer_count());
  return layers;
}

std::vector<Diagnostic> open_errors(const std::filesystem::path& directory) {
  std::vector<Diagnostic> errors;
  EXPECT_FALSE(WaypointJob::open(directory, {}, errors));
  return errors;
}

// Parses one layer's text as model layer "t/1.txt"; returns the errors as text.
std::string parse(std::string_view text, Layer& layer, const WaypointJobOptions& options = {}) {
  layer.file = "t/1.txt";
  layer.tool = Tool::model;
  std::vector<Diagnostic> errors;
  const bool ok = parse_waypoint_layer(text, options, layer, errors);
  EXPECT_EQ(ok, errors.empty());
  return format_diagnostics(errors);
}

// `count` waypoints 1 mm apart along x, normals straight up, with `line_of(i)` overriding.
template <typename Override>
std::string straight_layer(int count, Override line_of) {
  std::string text;
  for (int i = 0; i < count; ++i) {
    const std::string custom = line_of(i);
    text += custom.empty() ? std::to_string(i) + " 0 0 0 0 1\n" : custom + "\n";
  }
  return text;
}

TEST(WaypointJob, NaturalSortComparesDigitRunsAsNumbers) {
  std::vector<std::string> names = {"10",   "2",     "1",     "10000S", "9900",
                                    "100S", "10201", "10200", "1000S",  "9"};
  std::sort(names.begin(), names.end(), natural_less);
  EXPECT_EQ(names, (std::vector<std::string>{"1", "2", "9", "10", "100S", "1000S", "9900", "10000S",
                                             "10200", "10201"}));
  EXPECT_TRUE(natural_less("a2b", "a10b"));
  EXPECT_TRUE(natural_less("100", "100S"));
  EXPECT_FALSE(natural_less("100S", "100"));
  // Equal by value, still a strict order.
  EXPECT_NE(natural_less("010", "10"), natural_less("10", "010"));
  EXPECT_TRUE(natural_less("99999999999999999999", "100000000000000000000"));
}

TEST(WaypointJob, OpensInNaturalOrderDetectsSupportAndIgnoresOtherFiles) {
  ScratchDirectory dir;
  dir.write("10.txt", "0 0 0 0 0 1\n");
  dir.write("2.txt", "0 0 0 0 0 1\n");
  dir.write("1S.txt", "0 0 0 0 0 1\n");
  dir.write("notes.md", "not a layer");
  dir.write("2.obj", "v 0 0 0");
  const auto layers = read_all(dir.path());
  ASSERT_EQ(layers.size(), 3u);
  EXPECT_EQ(layers[0].name, "1S");
  EXPECT_EQ(layers[0].tool, Tool::support);
  EXPECT_EQ(layers[1].name, "2");
  EXPECT_EQ(layers[1].tool, Tool::model);
  EXPECT_EQ(layers[2].name, "10");
  EXPECT_EQ(layers[2].index, 2u);
  // All names below 100: plain layer numbers.
  EXPECT_EQ(layers[2].source_layer, 10);
  EXPECT_EQ(layers[2].source_piece, 0);
}

TEST(WaypointJob, Model1HasSeventeenLayersAndThirtyJumps) {
  const auto layers = read_all(kModel1);
  ASSERT_EQ(layers.size(), 17u);
  std::size_t waypoints = 0;
  std::size_t jumps = 0;
  for (const Layer& layer : layers) {
    ASSERT_FALSE(layer.waypoints.empty());
    EXPECT_TRUE(layer.waypoints.front().travel_before);
    EXPECT_EQ(layer.flipped_normals, 0u);
    EXPECT_EQ(layer.repaired_normals, 0u);
    waypoints += layer.waypoints.size();
    for (std::size_t i = 1; i < layer.waypoints.size(); ++i) {
      jumps += layer.waypoints[i].travel_before ? 1 : 0;
      EXPECT_NEAR(layer.waypoints[i].normal.norm(), 1.0, 1e-12);
    }
  }
  EXPECT_EQ(layers.front().name, "1");
  EXPECT_EQ(layers.back().name, "17");
  EXPECT_EQ(waypoints, 34114u);
  EXPECT_EQ(jumps, 30u);

  // The same count straight from the files, without the reader.
  std::size_t independent = 0;
  for (int k = 1; k <= 17; ++k) {
    std::ifstream in(kModel1 + "/" + std::to_string(k) + ".txt");
    double x, y, z, nx, ny, nz, px = 0, py = 0, pz = 0;
    bool first = true;
    while (in >> x >> y >> z >> nx >> ny >> nz) {
      if (!first && std::hypot(x - px, y - py, z - pz) > 5.0) ++independent;
      first = false;
      px = x, py = y, pz = z;
    }
  }
  EXPECT_EQ(independent, 30u);
}

TEST(WaypointJob, JumpThresholdDependsOnTheTool) {
  // Steps of 5.5 mm: a travel for the model (> 5 mm), extrusion for support (<= 6 mm).
  const std::string text = "0 0 0 0 0 1\n5.5 0 0 0 0 1\n11 0 0 0 0 1\n20 0 0 0 0 1\n";
  Layer layer;
  EXPECT_EQ(parse(text, layer), "");
  EXPECT_EQ(layer.waypoints[1].travel_before, true);
  EXPECT_EQ(layer.waypoints[3].travel_before, true);
  layer.tool = Tool::support;
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(parse_waypoint_layer(text, {}, layer, errors));
  EXPECT_TRUE(layer.waypoints[0].travel_before);
  EXPECT_FALSE(layer.waypoints[1].travel_before);
  EXPECT_FALSE(layer.waypoints[2].travel_before);
  EXPECT_TRUE(layer.waypoints[3].travel_before);  // 9 mm
}

TEST(WaypointJob, YUpMapsPositionAndNormalThenTranslates) {
  WaypointJobOptions options;
  options.y_up = true;
  options.translation_mm = {1.0, 2.0, 3.0};
  Layer layer;
  EXPECT_EQ(parse("4 5 6 0 2 0\n4 5 7 0 1 0\n", layer, options), "");
  ASSERT_EQ(layer.waypoints.size(), 2u);
  // y' = -z, z' = y, then + translation; the normal is renormalised.
  EXPECT_EQ(layer.waypoints[0].position_mm, Eigen::Vector3d(5.0, -4.0, 8.0));
  EXPECT_EQ(layer.waypoints[0].normal, Eigen::Vector3d(0.0, 0.0, 1.0));
  EXPECT_EQ(layer.waypoints[1].position_mm, Eigen::Vector3d(5.0, -5.0, 8.0));
  EXPECT_EQ(layer.waypoints[1].source_line, 2);
}

TEST(WaypointJob, FlipsAWholeFileWhenMoreThanTwentyPercentPointDown) {
  // Near-horizontal normals so that the slightly-down ones are no outliers.
  const auto layer_with_down = [](int down) {
    return straight_layer(10, [down](int i) {
      return std::to_string(i) + " 0 0 1 0 " + (i < down ? "-0.05" : "0.05");
    });
  };
  Layer layer;
  EXPECT_EQ(parse(layer_with_down(2), layer), "");  // exactly 20 %: kept
  EXPECT_EQ(layer.flipped_normals, 0u);
  EXPECT_GT(layer.waypoints[5].normal.x(), 0.9);
  EXPECT_EQ(parse(layer_with_down(3), layer), "");  // 30 %: every normal reversed
  EXPECT_EQ(layer.flipped_normals, 10u);
  EXPECT_EQ(layer.repaired_normals, 0u);
  for (const Waypoint& w : layer.waypoints) EXPECT_LT(w.normal.x(), -0.9);
  EXPECT_GT(layer.waypoints[0].normal.z(), 0.0);
}

TEST(WaypointJob, RepairsASingleFlippedNormal) {
  Layer layer;
  EXPECT_EQ(parse(straight_layer(10, [](int i) { return i == 4 ? "4 0 0 0 0 -1" : ""; }), layer),
            "");
  EXPECT_EQ(layer.repaired_normals, 1u);
  EXPECT_EQ(layer.flipped_normals, 0u);
  EXPECT_EQ(layer.waypoints.size(), 10u);
  EXPECT_NEAR((layer.waypoints[4].normal - Eigen::Vector3d::UnitZ()).norm(), 0.0, 1e-12);
}

TEST(WaypointJob, RepairsASidewaysNormalAtALayerEnd) {
  Layer layer;
  EXPECT_EQ(parse(straight_layer(5, [](int i) { return i == 0 ? "0 0 0 1 0 0" : ""; }), layer), "");
  EXPECT_EQ(layer.repaired_normals, 1u);
  EXPECT_NEAR((layer.waypoints[0].normal - Eigen::Vector3d::UnitZ()).norm(), 0.0, 1e-12);
}

TEST(WaypointJob, RepairsAZeroNormalFromItsNeighbours) {
  Layer layer;
  EXPECT_EQ(parse("0 0 0 0 0.6 0.8\n1 0 0 0 0 0\n2 0 0 0 -0.6 0.8\n", layer), "");
  EXPECT_EQ(layer.repaired_normals, 1u);
  EXPECT_NEAR((layer.waypoints[1].normal - Eigen::Vector3d::UnitZ()).norm(), 0.0, 1e-12);
}

TEST(WaypointJob, RepairsANanNormal) {
  Layer layer;
  EXPECT_EQ(parse(straight_layer(4, [](int i) { return i == 2 ? "2 0 0 nan 0 nan" : ""; }), layer),
            "");
  EXPECT_EQ(layer.repaired_normals, 1u);
  EXPECT_EQ(layer.waypoints[2].normal, Eigen::Vector3d::UnitZ());
}

TEST(WaypointJob, RejectsARunOfBadNormals) {
  Layer layer;
  EXPECT_EQ(
      parse(straight_layer(6, [](int i) { return i == 2 || i == 3 ? "5 0 0 0 0 0" : ""; }), layer),
      "t/1.txt:3: 2 bad normals in a row (lines 3 to 4), the first: normal (0, 0, 0) has zero "
      "length; expected at most one bad normal between good neighbours\n");
  EXPECT_EQ(parse("0 0 0 inf 0 1\n", layer),
            "t/1.txt:1: normal (inf, 0, 1) is not finite, and the layer has no other waypoint to "
            "repair it from; expected a unit normal\n");
}

TEST(WaypointJob, RejectsBadLinesWithFileAndLine) {
  Layer layer;
  EXPECT_EQ(parse("0 0 0 0 0 1\n\n# comment\n1 2 x 0 0 1\n1 2 3 0 0\ninf 0 0 0 0 1\n", layer),
            "t/1.txt:4: 'x' is not a number; a waypoint line is 'x y z nx ny nz' (mm, then the "
            "nozzle axis)\n"
            "t/1.txt:5: expected 6 numbers, found 5; a waypoint line is 'x y z nx ny nz' (mm, then "
            "the nozzle axis)\n"
            "t/1.txt:6: position (inf, 0, 0) is not finite, expected three finite numbers in mm\n");
  EXPECT_EQ(parse("", layer),
            "t/1.txt: the layer has no waypoints; a waypoint line is 'x y z nx ny nz' (mm, then "
            "the nozzle axis)\n");
}

TEST(WaypointJob, ExplainsUnusableDirectories) {
  ScratchDirectory dir;
  const std::string where = dir.path().string();
  EXPECT_EQ(format_diagnostics(open_errors(dir.path())),
            where +
                ": has no layer files, expected one .txt file per layer with lines 'x y z nx ny "
                "nz'\n");
  dir.write("readme.md", "");
  EXPECT_EQ(open_errors(dir.path()).size(), 1u);
  EXPECT_EQ(format_diagnostics(open_errors(dir.path() / "missing")),
            where + "/missing: no such directory, expected a directory of layer files\n");
  dir.write("layer one.txt", "");
  EXPECT_EQ(format_diagnostics(open_errors(dir.path())),
            where +
                "/layer one.txt: 'layer one.txt' is not a layer file name, expected up to 9 "
                "digits with an optional S for support, e.g. 17.txt or 11200S.txt\n");
}

TEST(WaypointJob, OpenReadsNoFileAndNextMovesOnAfterABadOne) {
  ScratchDirectory dir;
  dir.write("1.txt", "0 0 0 0 0 1\n");
  dir.write("2.txt", "");
  dir.write("3.txt", "0 0 0 0 0 1\n1 0 0 0 0 1 7\n");
  dir.write("4.txt", "0 0 0 0 0 1\n");
  std::vector<Diagnostic> errors;
  auto job = WaypointJob::open(dir.path(), {}, errors);
  ASSERT_TRUE(job) << format_diagnostics(errors);
  EXPECT_EQ(job->layer_count(), 4u);
  Layer layer;
  EXPECT_TRUE(job->next(layer, errors));
  EXPECT_FALSE(job->next(layer, errors));
  EXPECT_FALSE(job->next(layer, errors));
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0].file, (dir.path() / "2.txt").string());
  EXPECT_EQ(errors[1].line, 2);
  EXPECT_EQ(errors[1].message,
            "expected 6 numbers, found more; a waypoint line is 'x y z nx ny nz' (mm, then the "
            "nozzle axis)");
  EXPECT_TRUE(job->next(layer, errors));
  EXPECT_EQ(layer.name, "4");
  EXPECT_FALSE(job->next(layer, errors));
}

// The whole bunnyHead set when the shared reference data is present; otherwise a synthetic
// set with the same naming scheme, Y-up frame and inconsistent normal signs.
TEST(WaypointJob, BunnyHeadNamingYUpAndFlips) {
  WaypointJobOptions options;
  options.y_up = true;
  std::filesystem::path directory = kBunnyHead;
  std::size_t expected_layers = 250, expected_waypoints = 296168, expected_support = 113824;
  std::size_t expected_flipped_files = 113, expected_repaired = 1;
  ScratchDirectory scratch;
  if (!std::filesystem::is_directory(directory)) {
    directory = scratch.path();
    // Y-up: the nozzle axis is +y (up) or, in flipped files, -y.
    for (const char* name : {"100S", "10200", "10201", "10202", "9900", "11200S"}) {
      const bool flipped = std::string(name) == "10201" || std::string(name) == "11200S";
      std::string text;
      for (int i = 0; i < 20; ++i) {
        text += std::to_string(i) + " 0 0 0 " + (flipped ? "-1" : "1") + " 0\n";
      }
      scratch.write(std::string(name) + ".txt", text);
    }
    expected_layers = 6, expected_waypoints = 120, expected_support = 40;
    expected_flipped_files = 2, expected_repaired = 0;
  }
  const auto layers = read_all(directory, options);
  ASSERT_EQ(layers.size(), expected_layers);
  std::size_t waypoints = 0, support = 0, flipped_files = 0, repaired = 0, down = 0;
  for (const Layer& layer : layers) {
    waypoints += layer.waypoints.size();
    if (layer.tool == Tool::support) support += layer.waypoints.size();
    flipped_files += layer.flipped_normals > 0 ? 1 : 0;
    repaired += layer.repaired_normals;
    for (const Waypoint& w : layer.waypoints) down += w.normal.z() < 0.0 ? 1 : 0;
  }
  EXPECT_EQ(waypoints, expected_waypoints);
  EXPECT_EQ(support, expected_support);
  EXPECT_EQ(flipped_files, expected_flipped_files);
  EXPECT_EQ(repaired, expected_repaired);
  EXPECT_LT(down, waypoints / 5);
  EXPECT_EQ(layers.front().name, "100S");
  EXPECT_EQ(layers.front().source_layer, 1);
  const auto piece =
      std::find_if(layers.begin(), layers.end(), [](const Layer& l) { return l.name == "10201"; });
  ASSERT_NE(piece, layers.end());
  EXPECT_EQ(piece->source_layer, 102);
  EXPECT_EQ(piece->source_piece, 1);
  EXPECT_EQ(piece->tool, Tool::model);
}

// A finite normal whose squared length overflows (found by the waypoint_line fuzzer) is still
// a direction: it normalises to a unit vector, not to zero.
TEST(WaypointJob, AHugeFiniteNormalNormalisesToAUnitVector) {
  Layer layer;
  EXPECT_EQ(parse("-0.20 0 0 0  0.024E220  10\n", layer), "");
  ASSERT_EQ(layer.waypoints.size(), 1u);
  EXPECT_NEAR(layer.waypoints[0].normal.norm(), 1.0, 1e-12);
  EXPECT_NEAR(layer.waypoints[0].normal.y(), 1.0, 1e-12);
}

// The outlier test without acos gives the acos test's answer: random pairs of unit vectors,
// pairs within 1e-15 to 1e-6 rad of the threshold (where the dot product alone cannot
// decide), dot products just outside [-1, 1], and thresholds at and beyond the fast range.
TEST(WaypointJob, AngleAboveAgreesWithTheAcosOfTheDotProduct) {
  std::mt19937_64 random(7);
  std::normal_distribution<double> gaussian;
  const auto unit = [&] {
    return Eigen::Vector3d(gaussian(random), gaussian(random), gaussian(random)).normalized();
  };
  const double pi = std::numbers::pi;
  const std::vector<double> thresholds = {pi / 3, pi / 6, 1e-4, 0.001, 0.0011, 1.0, 3.1399,
                                          3.14,   pi,     4.0,  0.0,   -1.0,   1e-9};
  const std::vector<double> offsets = {0.0,    1e-15,  -1e-15,  1e-12, -1e-12, 1e-10, -1e-10, 9e-10,
                                       -9e-10, 1.1e-9, -1.1e-9, 1e-8,  -1e-8,  1e-6,  -1e-6};
  std::size_t cases = 0;
  for (const double threshold : thresholds) {
    const AngleAbove above(threshold);
    const auto plain = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
      return std::acos(std::clamp(a.dot(b), -1.0, 1.0)) > threshold;
    };
    for (int i = 0; i < 20000; ++i) {
      const Eigen::Vector3d a = unit(), b = unit();
      ASSERT_EQ(above(a, b), plain(a, b))
          << threshold << " " << a.transpose() << " " << b.transpose();
      // b turned from a by the threshold plus an offset, in the plane of a and b.
      const Eigen::Vector3d across = (b - a.dot(b) * a).normalized();
      for (const double offset : offsets) {
        const double angle = threshold + offset;
        const Eigen::Vector3d turned = std::cos(angle) * a + std::sin(angle) * across;
        ASSERT_EQ(above(a, turned), plain(a, turned)) << threshold << " " << offset;
        ++cases;
      }
    }
    // Dot products rounded just past 1 and -1, and longer than unit vectors.
    const Eigen::Vector3d x = Eigen::Vector3d::UnitX();
    for (const Eigen::Vector3d& b :
         {Eigen::Vector3d(1.0 + 1e-16, 0, 0), Eigen::Vector3d(-1.0 - 1e-15, 0, 0),
          Eigen::Vector3d(2, 0, 0), Eigen::Vector3d(-2, 0, 0), Eigen::Vector3d(0, 1, 0)}) {
      EXPECT_EQ(above(x, b), plain(x, b)) << threshold << " " << b.transpose();
    }
  }
  EXPECT_GT(cases, 1000000u);
}

}  // namespace
}  // namespace trunnion::planner
