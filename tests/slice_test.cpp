// On-device slicing: the model readers, the layers of a field, the toolpaths on them, the job.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <unordered_map>

#include "host/plan_command.hpp"
#include "host/slice_command.hpp"
#include "job_test_support.hpp"
#include "jobs/native_job.hpp"
#include "shipped_profile.hpp"
#include "slice_test_support.hpp"
#include "slicer/iso_layers.hpp"
#include "slicer/layer_toolpaths.hpp"
#include "slicer/tet_mesh.hpp"

namespace trunnion::planner {
namespace {

using trunnion::testing::ScratchDirectory;
using trunnion::testing::SegmentSet;
using trunnion::testing::tet_box;
using trunnion::testing::TriangleSet;

const std::string kBridge = std::string(TRUNNION_SOURCE_DIR) + "/tests/data/bridge";

std::string tet_errors(std::string_view text) {
  TetMesh mesh;
  std::vector<Diagnostic> errors;
  const bool ok = parse_tet(text, "m.tet", mesh, errors);
  EXPECT_EQ(ok, errors.empty());
  return format_diagnostics(errors);
}

constexpr std::string_view kOneTet = "4 vertices\n4 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 3\n";

TEST(TetReader, ReadsTheFormat) {
  TetMesh mesh;
  std::vector<Diagnostic> errors;
  ASSERT_TRUE(
      parse_tet("4 vertices\r\n1 tets\n# a comment\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n\n"
                "4 0 1 2 3\n",
                "m.tet", mesh, errors))
      << format_diagnostics(errors);
  ASSERT_EQ(mesh.vertices.size(), 4u);
  ASSERT_EQ(mesh.tets.size(), 1u);
  EXPECT_EQ(mesh.vertices[1], Eigen::Vector3d(1, 0, 0));
  EXPECT_EQ(mesh.tets[0], (std::array<int, 4>{0, 1, 2, 3}));
}

TEST(TetReader, ReportsBadLinesWithTheirNumbers) {
  EXPECT_EQ(tet_errors("four vertices\n"),
            "m.tet:1: 'four vertices' is not a count line, expected '<number> vertices'\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tet\n"),
            "m.tet:2: '1 tet' is not a count line, expected '<number> tets'\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tets\n0 0 0\n1 0 x\n0 1 0\n0 0 1\n4 0 1 2 3\n"),
            "m.tet:4: vertex 1: 'x' is not a finite number, expected 'x y z'\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 4\n"),
            "m.tet:7: vertex 4 does not exist, expected 0 to 3\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n"),
            "m.tet:7: tet 0: expected 5 numbers, found 4, expected '4 i j k l'\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 1 2\n"),
            "m.tet:7: vertex 1 appears twice, expected 4 different vertices\n");
  EXPECT_EQ(tet_errors(kOneTet), "m.tet:7: the file ends after 4 of 4 vertices and 1 of 4 tets\n");
  EXPECT_EQ(tet_errors("4 vertices\n1 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 3\n1 2 3\n"),
            "m.tet:8: unexpected line after 4 vertices and 1 tets, expected the end of the "
            "file\n");
  EXPECT_EQ(tet_errors(""),
            "m.tet: the file ends before its header, expected '<N> vertices' "
            "and '<M> tets'\n");
}

TEST(TetReader, ReportsEveryBadLineAtOnce) {
  const std::string errors = tet_errors("3 vertices\n1 tets\n0 0\n1 0 0 0\nnan 1 0\n4 0 1 2 0.5\n");
  EXPECT_NE(errors.find("m.tet:3:"), std::string::npos) << errors;
  EXPECT_NE(errors.find("m.tet:4:"), std::string::npos) << errors;
  EXPECT_NE(errors.find("m.tet:5:"), std::string::npos) << errors;
  EXPECT_NE(errors.find("m.tet:6: tet 0: an index is not a whole number"), std::string::npos)
      << errors;
}

TEST(TetGenReader, ReadsNodeAndEleCountingFromOne) {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<int, 4>> tets;
  std::vector<Diagnostic> errors;
  int first = -1;
  ASSERT_TRUE(
      parse_tetgen_node("# tetgen\n4 3 1 1\n1 0 0 0 7.5 1\n2 1 0 0 7.5 1\n"
                        "3 0 1 0 7.5 0  # a comment\n4 0 0 1 7.5 1\n",
                        "m.node", vertices, first, errors))
      << format_diagnostics(errors);
  EXPECT_EQ(first, 1);
  ASSERT_EQ(vertices.size(), 4u);
  EXPECT_EQ(vertices[3], Eigen::Vector3d(0, 0, 1));
  ASSERT_TRUE(parse_tetgen_ele("1 4 0\n1 1 2 3 4\n", "m.ele", vertices.size(), first, tets, errors))
      << format_diagnostics(errors);
  EXPECT_EQ(tets[0], (std::array<int, 4>{0, 1, 2, 3}));
}

TEST(TetGenReader, ReportsBadLines) {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<int, 4>> tets;
  std::vector<Diagnostic> errors;
  int first = 0;
  EXPECT_FALSE(parse_tetgen_node("4 2 0 0\n", "m.node", vertices, first, errors));
  EXPECT_FALSE(parse_tetgen_node("2 3 0 0\n0 0 0 0\n2 1 0 0\n", "m.node", vertices, first, errors));
  EXPECT_FALSE(parse_tetgen_ele("1 4 0\n0 0 1 2 9\n", "m.ele", 4, 0, tets, errors));
  EXPECT_FALSE(parse_tetgen_ele("2 4 0\n0 0 1 2 3\n", "m.ele", 4, 0, tets, errors));
  EXPECT_EQ(format_diagnostics(errors),
            "m.node:1: '4 2 0 0' is not a .node header, expected '<points> 3 <attributes> <0|1 "
            "boundary markers>'\n"
            "m.node:3: point numbered 2, expected 1\n"
            "m.ele:2: vertex 9 does not exist, expected 0 to 3\n"
            "m.ele:2: the file ends after 1 of 2 tets\n");
}

TEST(FieldReader, WantsOneValuePerVertex) {
  std::vector<double> field;
  std::vector<Diagnostic> errors;
  EXPECT_TRUE(parse_scalar_field("0.5\n1e-3\n\n2\n", "f.txt", 3, field, errors));
  EXPECT_EQ(field, (std::vector<double>{0.5, 1e-3, 2}));
  EXPECT_FALSE(parse_scalar_field("0.5\n1 2\n", "f.txt", 3, field, errors));
  EXPECT_FALSE(parse_scalar_field("0.5\n1\n", "f.txt", 3, field, errors));
  EXPECT_FALSE(parse_scalar_field("0.5\n1\n2\n3\n", "f.txt", 3, field, errors));
  EXPECT_EQ(format_diagnostics(errors),
            "f.txt:2: vertex 1: expected 1 numbers, found more, expected one value\n"
            "f.txt:2: the file ends after 2 values, expected one for each of the model's 3 "
            "vertices\n"
            "f.txt:4: more values than the model's 3 vertices, expected one per vertex\n");
}

TEST(TetReader, ReadsFilesByExtension) {
  ScratchDirectory dir;
  dir.write("m.node", "4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n");
  dir.write("m.ele", "1 4 0\n0 0 1 2 3\n");
  std::vector<Diagnostic> errors;
  const auto mesh = read_tet_mesh(dir.path() / "m.ele", errors);
  ASSERT_TRUE(mesh) << format_diagnostics(errors);
  EXPECT_EQ(mesh->tets.size(), 1u);
  EXPECT_FALSE(read_tet_mesh(dir.path() / "missing.tet", errors));
  EXPECT_NE(format_diagnostics(errors).find("missing.tet: cannot read the file"),
            std::string::npos);
}

// The layers of a box with the field z: planes at the §5.3 heights.
TEST(IsoLayers, LinearFieldGivesPlanesAtKnownHeights) {
  const TetMesh box = tet_box(6, 5, 8, 1.0);
  std::vector<double> field;
  for (const auto& p : box.vertices) field.push_back(0.01 * p.z() + 3.0);  // not in mm
  const auto gradients = tet_gradients(box, field);
  const double scale = median_gradient_norm(gradients, tet_volumes(box));
  EXPECT_NEAR(scale, 0.01, 1e-12);
  for (double& g : field) g = (g - 3.0) / scale;
  auto scaled = gradients;
  for (auto& g : scaled) g /= scale;
  LayerSpacing spacing{0.3, 0.8, 0.4};
  const auto levels = choose_layer_levels(box, field, scaled, spacing);
  // 0.2, 0.5, ... below 8.
  ASSERT_EQ(levels.size(), 26u);
  for (std::size_t i = 0; i < levels.size(); ++i) {
    EXPECT_NEAR(levels[i].iso, 0.2 + 0.3 * static_cast<double>(i), 1e-9);
    EXPECT_FALSE(levels[i].partial);
  }
  const LayerMesh layer = extract_iso_surface(box, field, scaled, levels[10].iso);
  ASSERT_FALSE(layer.triangles.empty());
  double area = 0.0;
  for (const auto& p : layer.vertices) EXPECT_NEAR(p.z(), 3.2, 1e-9);
  for (const auto& n : layer.normals) EXPECT_NEAR(n.z(), 1.0, 1e-9);
  std::unordered_map<std::uint64_t, int> uses;
  for (const auto& t : layer.triangles) {
    const Eigen::Vector3d a = layer.vertices[t[0]], b = layer.vertices[t[1]],
                          c = layer.vertices[t[2]];
    EXPECT_GT((b - a).cross(c - a).z(), 0.0);  // counter-clockwise seen from +z
    area += 0.5 * (b - a).cross(c - a).norm();
    for (int k = 0; k < 3; ++k) {
      const int i = std::min(t[k], t[(k + 1) % 3]), j = std::max(t[k], t[(k + 1) % 3]);
      ++uses[static_cast<std::uint64_t>(i) << 32 | static_cast<std::uint64_t>(j)];
    }
  }
  EXPECT_NEAR(area, 30.0, 1e-9);
  // Watertight inside: an edge used once lies on the box's side.
  for (const auto& [key, count] : uses) {
    EXPECT_LE(count, 2);
    if (count == 1) {
      const Eigen::Vector3d a = layer.vertices[key >> 32];
      const Eigen::Vector3d b = layer.vertices[key & 0xffffffffu];
      const Eigen::Vector3d m = 0.5 * (a + b);
      const bool side = std::abs(m.x()) < 1e-9 || std::abs(m.x() - 6) < 1e-9 ||
                        std::abs(m.y()) < 1e-9 || std::abs(m.y() - 5) < 1e-9;
      EXPECT_TRUE(side) << m.transpose();
    }
  }
}

// A field whose gradient varies across the box: layers fan out and partial layers fill in.
TEST(IsoLayers, FanningFieldGetsPartialLayersWithinThickness) {
  const TetMesh box = tet_box(12, 2, 12, 1.0);
  std::vector<double> field;
  // |grad| ~ 1 / (1 + x / 4): layers 2.5 times farther apart at x = 6 than at x = 0.
  for (const auto& p : box.vertices) field.push_back(p.z() / (1.0 + p.x() / 4.0));
  const auto gradients = tet_gradients(box, field);
  const LayerSpacing spacing{0.3, 0.7, 0.3};
  const auto levels = choose_layer_levels(box, field, gradients, spacing);
  std::size_t partial = 0;
  for (const auto& l : levels) partial += l.partial;
  EXPECT_GT(partial, 5u);
  // Every layer's points are t_min..t_max from what was printed just below them.
  std::vector<LayerMesh> layers;
  for (const auto& l : levels)
    layers.push_back(extract_iso_surface(box, field, gradients, l.iso, l.tet_mask));
  std::size_t below_full = 0, checked = 0;
  for (std::size_t i = 1; i < layers.size(); ++i) {
    TriangleSet under(1.0);
    for (std::size_t k = below_full; k < i; ++k) under.add(layers[k]);
    for (const auto& p : layers[i].vertices) {
      // Points on the box's sides can be closer to a layer's edge; away from them, the field's
      // normal direction.
      if (p.x() < 0.5 || p.x() > 11.5 || p.z() < 0.5) continue;
      const double d = under.distance(p, 2.0);
      EXPECT_GE(d, spacing.t_min_mm - 1e-6)
          << "layer " << i << (levels[i].partial ? " (partial)" : "") << " at " << p.transpose();
      EXPECT_LE(d, spacing.t_max_mm + 0.02)
          << "layer " << i << (levels[i].partial ? " (partial)" : "") << " at " << p.transpose();
      ++checked;
    }
    if (!levels[i].partial) below_full = i;
  }
  EXPECT_GT(checked, 500u);
}

TEST(IsoLayers, PlacementPutsTheModelOnThePlatformAndFlipsAFallingField) {
  TetMesh box = tet_box(2, 2, 3, 1.0);
  for (auto& p : box.vertices) p += Eigen::Vector3d(10, 20, 30);
  std::vector<double> field;
  for (const auto& p : box.vertices) field.push_back(p.y());  // rises with y
  Placement placement;
  placement.y_up = true;                          // y becomes z
  placement.rotation_rad.x() = std::numbers::pi;  // upside down: the field falls
  const PlacementResult placed = place_model(box, field, placement);
  EXPECT_TRUE(placed.field_flipped);
  Eigen::Vector3d lo = box.vertices[0], hi = lo;
  for (const auto& p : box.vertices) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  EXPECT_NEAR(lo.z(), 0.0, 1e-9);
  EXPECT_NEAR(hi.z(), 2.0, 1e-9);
  EXPECT_NEAR(lo.x() + hi.x(), 0.0, 1e-9);
  EXPECT_NEAR(lo.y() + hi.y(), 0.0, 1e-9);
  // After the flip the field rises with z.
  const auto g = tet_gradients(box, field);
  for (const auto& v : g) EXPECT_NEAR(v.normalized().z(), 1.0, 1e-9);
}

// A flat square layer, the z = 0.5 slice of a box.
LayerMesh flat_layer(int n, double h) {
  const TetMesh box = tet_box(n, n, 1, h);
  std::vector<double> field;
  for (const auto& p : box.vertices) field.push_back(p.z());
  return extract_iso_surface(box, field, tet_gradients(box, field), 0.5 * h);
}

TEST(LayerToolpaths, HeatMethodDistanceOnASquare) {
  const LayerMesh layer = flat_layer(20, 1.0);
  const Eigen::VectorXd phi = boundary_distance(layer);
  double worst = 0.0;
  for (std::size_t i = 0; i < layer.vertices.size(); ++i) {
    const Eigen::Vector3d& p = layer.vertices[i];
    const double exact = std::min({p.x(), 20.0 - p.x(), p.y(), 20.0 - p.y()});
    worst = std::max(worst, std::abs(phi[static_cast<Eigen::Index>(i)] - exact));
  }
  EXPECT_LT(worst, 0.6);  // within a cell, on a mesh of 1 mm cells
}

struct SpacingStats {
  std::size_t waypoints = 0, in_range = 0, samples = 0, covered = 0;
  // Interior samples: at least w/2 from the layer's edge (a bead centred on the edge would
  // stick out of the model to reach a point closer to it).
  std::size_t inner_samples = 0, inner_covered = 0;
  std::size_t paths = 0, gap_fill = 0;  // toolpaths, and of them gap-fill beads
  std::vector<Eigen::Vector3d> gaps;    // the first interior samples farther than w from a path
};

// The layer's boundary edges as two-point paths.
std::vector<Toolpath> boundary_edges(const LayerMesh& layer) {
  std::unordered_map<std::uint64_t, int> uses;
  for (const auto& t : layer.triangles) {
    for (int k = 0; k < 3; ++k) {
      const int i = std::min(t[k], t[(k + 1) % 3]), j = std::max(t[k], t[(k + 1) % 3]);
      ++uses[static_cast<std::uint64_t>(i) << 32 | static_cast<std::uint64_t>(j)];
    }
  }
  std::vector<Toolpath> out;
  for (const auto& [key, count] : uses) {
    if (count != 1) continue;
    Toolpath edge;
    edge.points = {layer.vertices[key >> 32], layer.vertices[key & 0xffffffffu]};
    out.push_back(edge);
  }
  return out;
}

// The paper's checks on one layer: each waypoint's nearest other toolpath (another path, or
// its own path more than 2 w away along it) at w +- w/2; every point of the layer within w of
// a path.
void measure(const LayerMesh& layer, const std::vector<Toolpath>& paths, double w,
             SpacingStats& stats, std::mt19937& random) {
  SegmentSet segments(2.0);
  segments.add(paths);
  for (const auto& p : paths) stats.gap_fill += p.gap_fill;
  stats.paths += paths.size();
  for (std::size_t p = 0; p < paths.size(); ++p) {
    double s = 0.0;
    for (std::size_t k = 0; k < paths[p].points.size(); ++k) {
      if (k > 0) s += (paths[p].points[k] - paths[p].points[k - 1]).norm();
      const double d =
          segments.distance(paths[p].points[k], 2.0 * w, static_cast<int>(p), s, 2.0 * w);
      ++stats.waypoints;
      if (d >= 0.5 * w - 1e-9 && d <= 1.5 * w + 1e-9) ++stats.in_range;
    }
  }
  SegmentSet edge(2.0);
  edge.add(boundary_edges(layer));
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const auto& t : layer.triangles) {
    const Eigen::Vector3d a = layer.vertices[t[0]], b = layer.vertices[t[1]],
                          c = layer.vertices[t[2]];
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const int count = static_cast<int>(std::ceil(area / (w * w)));
    for (int i = 0; i < count; ++i) {
      double u = unit(random), v = unit(random);
      if (u + v > 1.0) u = 1.0 - u, v = 1.0 - v;
      const Eigen::Vector3d q = a + u * (b - a) + v * (c - a);
      ++stats.samples;
      const bool covered = segments.distance(q, w) <= w;
      stats.covered += covered;
      if (edge.distance(q, 0.5 * w) >= 0.5 * w) {
        ++stats.inner_samples;
        stats.inner_covered += covered;
        if (!covered && stats.gaps.size() < 20) stats.gaps.push_back(q);
      }
    }
  }
}

TEST(LayerToolpaths, SquareIsCoveredAtTheBeadSpacing) {
  const LayerMesh layer = flat_layer(20, 1.0);
  ToolpathOptions options;
  options.width_mm = 0.45;
  options.contours = 3;
  options.infill_angle_rad = 0.3;
  const auto paths = layer_toolpaths(layer, options);
  std::size_t contours = 0;
  for (const auto& p : paths) {
    contours += p.contour;
    for (const auto& n : p.normals) EXPECT_NEAR(n.z(), 1.0, 1e-9);
    for (const auto& q : p.points) EXPECT_NEAR(q.z(), 0.5, 1e-9);
    for (std::size_t k = 1; k < p.points.size(); ++k) {
      EXPECT_LE((p.points[k] - p.points[k - 1]).norm(),
                std::max(options.step_mm, options.join_factor * options.width_mm) + 1e-9);
    }
  }
  EXPECT_EQ(contours, 3u);
  EXPECT_GT(paths.size(), contours);  // and infill
  SpacingStats stats;
  std::mt19937 random(7);
  measure(layer, paths, options.width_mm, stats, random);
  EXPECT_GE(static_cast<double>(stats.in_range), 0.979 * static_cast<double>(stats.waypoints))
      << stats.in_range << " of " << stats.waypoints;
  EXPECT_EQ(stats.inner_covered, stats.inner_samples);
  EXPECT_GE(static_cast<double>(stats.covered), 0.999 * static_cast<double>(stats.samples));
}

// Gap fill on its own: one contour and no infill leave the middle of a square empty, and the
// gap fill covers it with short beads (at most 2 w long, every one w/2 or more inside the
// edge), so that every interior point is still within w of a path.
TEST(LayerToolpaths, GapFillCoversWhatThePathsLeave) {
  const LayerMesh layer = flat_layer(6, 1.0);
  ToolpathOptions options;
  options.width_mm = 0.4;
  options.contours = 1;
  options.infill = false;
  const auto paths = layer_toolpaths(layer, options);
  std::size_t beads = 0;
  for (const auto& p : paths) {
    if (!p.gap_fill) continue;
    ++beads;
    EXPECT_FALSE(p.contour);
    ASSERT_EQ(p.points.size(), 2u);
    EXPECT_LE((p.points[1] - p.points[0]).norm(), 2.0 * options.width_mm + 1e-9);
    for (const auto& q : p.points) {
      EXPECT_GE(std::min({q.x(), 6.0 - q.x(), q.y(), 6.0 - q.y()}),
                0.5 * options.width_mm - 0.25 * options.width_mm - 1e-9);
      EXPECT_NEAR(q.z(), 0.5, 1e-9);
    }
  }
  // The 5.2 mm square inside the contour, w/2 beyond it covered by the contour: about
  // (5.2 - 0.4)^2 / (2 w * 2 w) beads at the least.
  EXPECT_GT(beads, 30u);
  SpacingStats stats;
  std::mt19937 random(5);
  measure(layer, paths, options.width_mm, stats, random);
  EXPECT_EQ(stats.inner_covered, stats.inner_samples);
  for (const auto& q : stats.gaps) ADD_FAILURE() << "gap at " << q.transpose();
  // With the infill there is nothing to fill on the square.
  options.infill = true;
  options.contours = 2;
  for (const auto& p : layer_toolpaths(layer, options)) EXPECT_FALSE(p.gap_fill);
}

// A flat layer at z = 0 made of the h-sized grid cells (two triangles each) whose centres are
// inside `shape`, over [0, nx h] x [0, ny h].
LayerMesh grid_layer(int nx, int ny, double h, const std::function<bool(double, double)>& shape) {
  LayerMesh layer;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      layer.vertices.emplace_back(i * h, j * h, 0.0);
      layer.normals.emplace_back(0.0, 0.0, 1.0);
    }
  const auto index = [&](int i, int j) { return j * (nx + 1) + i; };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      if (!shape((i + 0.5) * h, (j + 0.5) * h)) continue;
      layer.triangles.push_back({index(i, j), index(i + 1, j), index(i + 1, j + 1)});
      layer.triangles.push_back({index(i, j), index(i + 1, j + 1), index(i, j + 1)});
    }
  // Drop the vertices no triangle uses.
  std::vector<int> renumber(layer.vertices.size(), -1);
  LayerMesh out;
  for (auto& t : layer.triangles) {
    for (int& v : t) {
      if (renumber[v] < 0) {
        renumber[v] = static_cast<int>(out.vertices.size());
        out.vertices.push_back(layer.vertices[v]);
        out.normals.push_back(layer.normals[v]);
      }
      v = renumber[v];
    }
  }
  out.triangles = layer.triangles;
  return out;
}

// Narrow places: two 4 mm squares joined by necks 1.5 w, 2.5 w and 3.5 w wide, and round
// islands 1.5 w to 5 w across, each its own component of the layer. Every interior point
// (w/2 or more from the edge) is within w of a path, in the necks and on the islands too,
// where the loops are too short to print as loops.
TEST(LayerToolpaths, NarrowNecksAndSmallIslandsAreCovered) {
  const double w = 0.4, h = 0.1;
  const std::array<double, 5> diameter{1.5 * w, 2.0 * w, 3.0 * w, 4.0 * w, 5.0 * w};
  const auto square = [](double x, double y, double x0, double y0) {
    return x >= x0 && x <= x0 + 4.0 && y >= y0 && y <= y0 + 4.0;
  };
  const auto shape = [&](double x, double y) {
    if (square(x, y, 0.5, 0.5) || square(x, y, 8.5, 0.5)) return true;
    // Necks from x = 4.5 to 8.5, centred at y = 1.5, 2.7, 3.9.
    if (x > 4.4 && x < 8.6) {
      const std::array<double, 3> centre{1.3, 2.6, 3.9}, width{1.5 * w, 2.5 * w, 3.5 * w};
      for (int k = 0; k < 3; ++k) {
        if (std::abs(y - centre[k]) <= 0.5 * width[k]) return true;
      }
    }
    // Islands along y = 6.5.
    for (int k = 0; k < 5; ++k) {
      const double cx = 1.0 + 2.5 * k, cy = 6.5;
      if (std::hypot(x - cx, y - cy) <= 0.5 * diameter[k]) return true;
    }
    return false;
  };
  const LayerMesh layer = grid_layer(130, 75, h, shape);
  ToolpathOptions options;
  options.width_mm = w;
  const auto paths = layer_toolpaths(layer, options);
  SpacingStats stats;
  std::mt19937 random(3);
  for (int repeat = 0; repeat < 3; ++repeat) measure(layer, paths, w, stats, random);
  std::cout << stats.covered << " of " << stats.samples << " points within w, "
            << stats.inner_covered << " of " << stats.inner_samples << " interior ones\n";
  EXPECT_GT(stats.inner_samples, 1000u);
  EXPECT_EQ(stats.inner_covered, stats.inner_samples);
  for (const auto& q : stats.gaps) ADD_FAILURE() << "gap at " << q.transpose();
  // Every island got a bead: a path point within its radius of its centre.
  for (int k = 0; k < 5; ++k) {
    const Eigen::Vector3d centre(1.0 + 2.5 * k, 6.5, 0.0);
    double nearest = 1e9;
    for (const auto& p : paths)
      for (const auto& q : p.points) nearest = std::min(nearest, (q - centre).norm());
    EXPECT_LT(nearest, 0.5 * diameter[k]) << "island " << k;
  }
}

// The bridge of Support_Generation_for_Curved_RoboFDM, placed as its tool prints it.
struct Bridge {
  TetMesh mesh;
  std::vector<double> field;
  std::vector<Eigen::Vector3d> gradients;
  std::vector<LayerLevel> levels;
  LayerSpacing spacing{0.4, 0.8, 0.4};
};

const Bridge& bridge() {
  static const Bridge b = [] {
    Bridge out;
    std::vector<Diagnostic> errors;
    auto mesh = read_tet_mesh(kBridge + "/bridge.tet", errors);
    EXPECT_TRUE(mesh) << format_diagnostics(errors);
    if (!mesh) return out;
    auto field =
        read_scalar_field(kBridge + "/bridge_scalarField.txt", mesh->vertices.size(), errors);
    EXPECT_TRUE(field) << format_diagnostics(errors);
    if (!field) return out;
    out.mesh = std::move(*mesh);
    out.field = std::move(*field);
    Placement placement;
    placement.y_up = true;
    placement.rotation_rad.x() = std::numbers::pi;
    EXPECT_TRUE(place_model(out.mesh, out.field, placement).field_flipped);
    out.gradients = tet_gradients(out.mesh, out.field);
    const double scale = median_gradient_norm(out.gradients, tet_volumes(out.mesh));
    for (double& g : out.field) g /= scale;
    for (auto& g : out.gradients) g /= scale;
    out.levels = choose_layer_levels(out.mesh, out.field, out.gradients, out.spacing);
    return out;
  }();
  return b;
}

// Every `every`-th layer: each vertex is at least t_min from the layers printed just under it
// (the previous full layer and the partial ones since), and at most t_max unless its nearest
// point there is on their edge, where the layer below ends sooner at the model's side.
void check_layer_spacing(std::size_t every) {
  const Bridge& b = bridge();
  ASSERT_GT(b.levels.size(), 200u);
  ASSERT_LT(b.levels.size(), 320u);
  std::size_t checked = 0, beyond = 0, islands = 0;
  std::vector<LayerMesh> layers;
  for (const auto& l : b.levels) {
    layers.push_back(extract_iso_surface(b.mesh, b.field, b.gradients, l.iso, l.tet_mask));
  }
  std::size_t below_full = 0;
  double lowest = 1e9, highest = 0.0;
  for (std::size_t i = 1; i < layers.size(); ++i) {
    if (i % every == 0) {
      TriangleSet under(3.0);
      SegmentSet edges(3.0);
      for (std::size_t k = below_full; k < i; ++k) {
        under.add(layers[k]);
        edges.add(boundary_edges(layers[k]));
      }
      for (const auto& p : layers[i].vertices) {
        Eigen::Vector3d q = p;
        const double d = under.distance(p, 3.0, &q);
        ++checked;
        EXPECT_GE(d, b.spacing.t_min_mm - 1e-6) << "layer " << i << " at " << p.transpose();
        if (d > b.spacing.t_max_mm) {
          // Nothing under it within 3 mm: an island starts here (the field has a local minimum;
          // support's job). Otherwise the nearest point below must be on that layer's edge.
          if (std::isinf(d)) {
            ++islands;
          } else {
            ++beyond;
            EXPECT_LT(edges.distance(q, 0.1), 1e-6) << "layer " << i << " at " << p.transpose();
          }
          continue;
        }
        lowest = std::min(lowest, d);
        highest = std::max(highest, d);
      }
    }
    if (!b.levels[i].partial) below_full = i;
  }
  std::cout << "layers " << layers.size() << ", points " << checked << ", distance " << lowest
            << " to " << highest << " mm, " << beyond
            << " beyond t_max where the layer below ends, " << islands
            << " with nothing under them\n";
  EXPECT_GT(checked, 1000u);
  EXPECT_LT(static_cast<double>(beyond + islands), 0.05 * static_cast<double>(checked));
}

TEST(SliceBridge, EveryTenthLayerWithinThickness) {
  check_layer_spacing(10);
}
// Release only (excluded from the asan preset): every layer.
TEST(SliceBridgeFull, EveryLayerWithinThickness) {
  check_layer_spacing(1);
}

void check_toolpaths(std::size_t every) {
  const Bridge& b = bridge();
  ToolpathOptions options;
  options.width_mm = 0.4;
  SpacingStats stats;
  std::mt19937 random(1);
  for (std::size_t i = 0; i < b.levels.size(); i += every) {
    const LayerMesh layer =
        extract_iso_surface(b.mesh, b.field, b.gradients, b.levels[i].iso, b.levels[i].tet_mask);
    options.infill_angle_rad = i % 2 ? 0.5 * std::numbers::pi : 0.0;
    measure(layer, layer_toolpaths(layer, options), options.width_mm, stats, random);
  }
  std::cout << stats.in_range << " of " << stats.waypoints << " waypoints at w +- w/2, "
            << stats.covered << " of " << stats.samples << " points within w, "
            << stats.inner_covered << " of " << stats.inner_samples
            << " of those w/2 or more from the layer's edge; " << stats.gap_fill << " of "
            << stats.paths << " toolpaths are gap fill\n";
  EXPECT_GE(static_cast<double>(stats.in_range), 0.979 * static_cast<double>(stats.waypoints));
  // The "no gap wider than w": every interior sample (w/2 or more from the layer's
  // boundary edges, random, one per w^2 of triangle area) is within w of a path. Before the gap
  // fill 10 of 532,382 were not (57 before the straight-line distance near the edge).
  EXPECT_EQ(stats.inner_covered, stats.inner_samples);
  for (const auto& q : stats.gaps) ADD_FAILURE() << "gap at " << q.transpose();
  EXPECT_GE(static_cast<double>(stats.covered), 0.998 * static_cast<double>(stats.samples));
  // Gap fill is the exception, not the fill.
  EXPECT_LT(static_cast<double>(stats.gap_fill), 0.2 * static_cast<double>(stats.paths));
}

TEST(SliceBridge, ToolpathsOfEveryFiftiethLayer) {
  check_toolpaths(50);
}
TEST(SliceBridgeFull, ToolpathsOfEveryFifthLayer) {
  check_toolpaths(5);
}

// Writes `mesh` as dir/box.tet and the field f(vertex) as dir/box.txt; a request for them.
host::SliceRequest write_model(const ScratchDirectory& dir, const TetMesh& mesh,
                               const std::function<double(const Eigen::Vector3d&)>& f) {
  std::ostringstream tet, field;
  tet << mesh.vertices.size() << " vertices\n" << mesh.tets.size() << " tets\n";
  for (const auto& p : mesh.vertices) tet << p.x() << ' ' << p.y() << ' ' << p.z() << '\n';
  for (const auto& t : mesh.tets)
    tet << "4 " << t[0] << ' ' << t[1] << ' ' << t[2] << ' ' << t[3] << '\n';
  field.precision(17);
  for (const auto& p : mesh.vertices) field << f(p) << '\n';
  dir.write("box.tet", tet.str());
  dir.write("box.txt", field.str());
  host::SliceRequest request;
  request.model = dir.path() / "box.tet";
  request.field = dir.path() / "box.txt";
  request.job_out = dir.path() / "job";
  return request;
}

// A field whose least value is halfway up a box (|z - 2|, not flipped): its first layer is
// the pair of planes about z = 2, 2 mm above the platform with nothing under them, and would
// print in the air. Refused, with what and where, unless allowed.
TEST(SliceCommand, RefusesAFirstLayerThatWouldPrintInTheAir) {
  ScratchDirectory dir;
  host::SliceRequest request =
      write_model(dir, tet_box(8, 6, 8, 0.5), [](const auto& p) { return std::abs(p.z() - 2.0); });
  request.placement.flip_field = Placement::FieldFlip::no;
  request.t_max_mm = 0.8;
  const auto profile = trunnion::testing::shipped_profile("bc-table-reference");
  std::ostringstream out, err;
  host::SliceOutcome outcome;
  EXPECT_EQ(host::slice_model(profile, request, out, err, &outcome), 1);
  EXPECT_NE(err.str().find("box.tet: "), std::string::npos) << err.str();
  EXPECT_NE(err.str().find("waypoints are more than t_max (0.8 mm) above the platform, up to 2.1"),
            std::string::npos)
      << err.str();
  EXPECT_NE(err.str().find("would print in the air"), std::string::npos) << err.str();
  EXPECT_FALSE(std::filesystem::exists(request.job_out / "job.yaml"));

  request.allow_first_layer_in_air = true;
  std::ostringstream out2, err2;
  EXPECT_EQ(host::slice_model(profile, request, out2, err2, &outcome), 0) << err2.str();
  EXPECT_NE(err2.str().find("warning: "), std::string::npos) << err2.str();
  EXPECT_EQ(outcome.first_layer_lift_mm, 0.0);  // raised, never lowered
  EXPECT_GT(outcome.first_layer_low_mm, 1.8);
  EXPECT_EQ(outcome.first_layer_in_air, outcome.first_layer_waypoints);
  EXPECT_TRUE(std::filesystem::exists(request.job_out / "job.yaml"));
}

// End to end: a small box sliced into a job that the native reader and the planner take.
TEST(SliceCommand, WritesAJobThatPlans) {
  ScratchDirectory dir;
  // A tilted field, in no particular unit, falling with height: the slicer flips it. Its first
  // layer is the strip along the low side; each later one lies on the platform where it
  // reaches it and on the layers before elsewhere.
  host::SliceRequest request = write_model(
      dir, tet_box(10, 8, 4, 1.5), [](const auto& p) { return 5.0 - 0.1 * (p.z() + 0.2 * p.x()); });
  const auto profile = trunnion::testing::shipped_profile("bc-table-reference");
  request.layers_obj = dir.path() / "obj";
  request.t_max_mm = 0.8;
  std::ostringstream out, err;
  host::SliceOutcome outcome;
  ASSERT_EQ(host::slice_model(profile, request, out, err, &outcome), 0) << err.str();
  EXPECT_EQ(err.str(), "");
  EXPECT_NEAR(outcome.first_layer_low_mm, 0.3, 1e-9);  // the profile's min_thickness
  EXPECT_LT(outcome.first_layer_high_mm, 0.8);
  EXPECT_EQ(outcome.first_layer_in_air, 0u);
  EXPECT_TRUE(outcome.field_flipped);
  EXPECT_GT(outcome.layers, 15u);
  EXPECT_TRUE(std::filesystem::exists(dir.path() / "obj" / "layer_0000.obj"));
  std::vector<Diagnostic> errors;
  auto job = NativeJob::open(request.job_out, errors);
  ASSERT_TRUE(job) << format_diagnostics(errors);
  EXPECT_EQ(job->layer_count(), outcome.layers);
  Layer layer;
  std::size_t waypoints = 0;
  double last_z = -1e9;
  while (job->next(layer, errors)) {
    waypoints += layer.waypoints.size();
    // The field leans 0.2 along x: the normals do too, away from what was printed.
    const Eigen::Vector3d n = layer.waypoints[layer.waypoints.size() / 2].normal;
    EXPECT_NEAR(n.x() / n.z(), 0.2, 1e-3);
    EXPECT_GT(
        layer.waypoints.front().position_mm.z() + 0.2 * layer.waypoints.front().position_mm.x(),
        last_z);
    last_z =
        layer.waypoints.front().position_mm.z() + 0.2 * layer.waypoints.front().position_mm.x();
  }
  EXPECT_TRUE(errors.empty()) << format_diagnostics(errors);
  EXPECT_EQ(waypoints, outcome.waypoints);

  host::PlanRequest plan;
  plan.job = request.job_out;
  plan.gcode_out = dir.path() / "box.gcode";
  std::ostringstream plan_out, plan_err;
  EXPECT_EQ(host::plan_job(profile, plan, plan_out, plan_err), 0) << plan_err.str();
  EXPECT_TRUE(std::filesystem::exists(plan.gcode_out));
}

// A flat field (z, and a z + b in no unit) on a box: what a planar slicer makes. The first
// layer on the platform at the first layer's height, then planes t_min apart; on each, two
// closed contours w/2 and 3 w/2 inside the sides, then infill lines w apart, along y on even
// layers and along x on odd ones.
void check_planar_slice(double a, double b) {
  ScratchDirectory dir;
  const double w = 0.4, c = 0.3, t = 0.35;
  host::SliceRequest request =
      write_model(dir, tet_box(20, 16, 6, 0.5), [&](const auto& p) { return a * p.z() + b; });
  request.t_min_mm = t;
  request.t_max_mm = 0.8;
  request.first_layer_mm = c;
  request.width_mm = w;
  std::ostringstream out, err;
  host::SliceOutcome outcome;
  ASSERT_EQ(host::slice_model(trunnion::testing::shipped_profile("bc-table-reference"), request,
                              out, err, &outcome),
            0)
      << err.str();
  EXPECT_EQ(err.str(), "");
  EXPECT_NEAR(outcome.first_layer_low_mm, c, 1e-9);
  EXPECT_NEAR(outcome.first_layer_high_mm, c, 1e-6);
  // Planes at c/2 + k t in the field's mm, raised by c/2: c, c + t, ... up to the top (3 mm).
  EXPECT_EQ(outcome.layers, 9u);
  std::vector<Diagnostic> errors;
  auto job = NativeJob::open(request.job_out, errors);
  ASSERT_TRUE(job) << format_diagnostics(errors);
  Layer layer;
  std::size_t index = 0;
  while (job->next(layer, errors)) {
    const double z = c + static_cast<double>(index) * t;
    // Paths: split at travels.
    std::vector<std::vector<Eigen::Vector3d>> paths;
    for (const auto& wp : layer.waypoints) {
      EXPECT_NEAR(wp.position_mm.z(), z, 1e-4) << "layer " << index;
      EXPECT_NEAR(wp.normal.z(), 1.0, 1e-9);
      if (wp.travel_before) paths.emplace_back();
      paths.back().push_back(wp.position_mm);
    }
    ASSERT_GE(paths.size(), 3u);
    // The box, centred on the platform, is [-5, 5] x [-4, 4]; the distance to its sides.
    const auto inset = [](const Eigen::Vector3d& p) {
      return std::min(5.0 - std::abs(p.x()), 4.0 - std::abs(p.y()));
    };
    // The two loops, nearest first from where the nozzle is: either may be the outer one.
    double mean_inset = 0.0;
    for (const auto& p : paths[0]) mean_inset += inset(p) / static_cast<double>(paths[0].size());
    const std::size_t outer = mean_inset < w ? 0 : 1;
    for (std::size_t k = 0; k < 2; ++k) {
      const auto& loop = paths[k == 0 ? outer : 1 - outer];
      ASSERT_GT(loop.size(), 20u);
      EXPECT_LT((loop.front() - loop.back()).norm(), 1e-9) << "layer " << index;
      double worst = 0.0;
      for (const auto& p : loop) {
        // Away from the corners, which the smooth distance field rounds off.
        if (std::abs(p.x()) > 5.0 - 3 * w && std::abs(p.y()) > 4.0 - 3 * w) continue;
        worst = std::max(worst, std::abs(inset(p) - (k + 0.5) * w));
      }
      // The heat method's distance is off by up to 0.15 mm (0.38 w) on layers that cut the
      // 0.5 mm tets into slivers near their vertices (z = 1.7, 3.1), 0.06 mm on the others.
      EXPECT_LT(worst, 0.4 * w) << "layer " << index << " loop " << k;
    }
    // Infill: long segments are along y (even layers) or x (odd ones), at coordinates w apart.
    const bool along_y = index % 2 == 0;
    std::vector<double> across;
    for (std::size_t k = 2; k < paths.size(); ++k) {
      for (std::size_t i = 1; i < paths[k].size(); ++i) {
        const Eigen::Vector3d d = paths[k][i] - paths[k][i - 1];
        if (d.norm() < 1.6 * w) continue;  // joins between lines are at most 1.5 w long
        EXPECT_LT(std::abs(along_y ? d.x() : d.y()), 1e-3 * d.norm()) << "layer " << index;
        across.push_back(along_y ? paths[k][i].x() : paths[k][i].y());
      }
    }
    std::sort(across.begin(), across.end());
    across.erase(std::unique(across.begin(), across.end(),
                             [](double u, double v) { return std::abs(u - v) < 0.05; }),
                 across.end());
    ASSERT_GE(across.size(), 10u);
    for (std::size_t k = 1; k < across.size(); ++k)
      EXPECT_NEAR(across[k] - across[k - 1], w, 0.01) << "layer " << index;
    ++index;
  }
  EXPECT_TRUE(errors.empty()) << format_diagnostics(errors);
  EXPECT_EQ(index, outcome.layers);
}

TEST(SliceCommand, FlatFieldSlicesLikeAPlanarSlicer) {
  check_planar_slice(1.0, 0.0);
}
TEST(SliceCommand, FlatFieldInArbitraryUnitsSlicesTheSame) {
  check_planar_slice(0.037, 12.5);
}

TEST(SliceCommand, ReportsABadFieldFile) {
  ScratchDirectory dir;
  dir.write("m.tet", "4 vertices\n1 tets\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 3\n");
  dir.write("f.txt", "0\n1\n2\n");
  host::SliceRequest request;
  request.model = dir.path() / "m.tet";
  request.field = dir.path() / "f.txt";
  request.job_out = dir.path() / "job";
  std::ostringstream out, err;
  EXPECT_EQ(host::slice_model(trunnion::testing::shipped_profile("bc-table-reference"), request,
                              out, err),
            1);
  EXPECT_NE(err.str().find("f.txt:3: the file ends after 3 values"), std::string::npos)
      << err.str();
  EXPECT_FALSE(std::filesystem::exists(request.job_out / "job.yaml"));
}

}  // namespace
}  // namespace trunnion::planner
