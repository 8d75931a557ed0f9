// The slicer's model and field readers (slicer/tet_mesh.hpp): any bytes give either a mesh
// whose indices are all in range, or diagnostics, never a crash. The first byte picks the
// reader: .tet, TetGen .node, TetGen .ele or a scalar field.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "jobs/tet_model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string_view text(reinterpret_cast<const char*>(data + 1), size - 1);
  std::vector<trunnion::Diagnostic> errors;
  switch (data[0] % 4) {
    case 0: {
      trunnion::planner::TetMesh mesh;
      const bool ok = trunnion::planner::parse_tet(text, "fuzz.tet", mesh, errors);
      if (ok != errors.empty() || (ok && mesh.tets.empty())) __builtin_trap();
      for (const auto& t : mesh.tets) {
        for (int v : t) {
          if (v < 0 || static_cast<std::size_t>(v) >= mesh.vertices.size()) __builtin_trap();
        }
      }
      for (const auto& p : mesh.vertices) {
        if (!p.allFinite()) __builtin_trap();
      }
      break;
    }
    case 1: {
      std::vector<Eigen::Vector3d> vertices;
      int first = 0;
      const bool ok =
          trunnion::planner::parse_tetgen_node(text, "fuzz.node", vertices, first, errors);
      if (ok != errors.empty() || (ok && (vertices.empty() || (first != 0 && first != 1))))
        __builtin_trap();
      break;
    }
    case 2: {
      std::vector<std::array<int, 4>> tets;
      const std::size_t vertex_count = 8;
      const int first = data[0] & 4 ? 1 : 0;
      const bool ok =
          trunnion::planner::parse_tetgen_ele(text, "fuzz.ele", vertex_count, first, tets, errors);
      if (ok != errors.empty()) __builtin_trap();
      for (const auto& t : tets) {
        for (int v : t) {
          if (v < 0 || static_cast<std::size_t>(v) >= vertex_count) __builtin_trap();
        }
      }
      break;
    }
    default: {
      std::vector<double> field;
      const bool ok = trunnion::planner::parse_scalar_field(text, "fuzz.txt", 5, field, errors);
      if (ok != errors.empty() || (ok && field.size() != 5)) __builtin_trap();
      for (double g : field) {
        if (!std::isfinite(g)) __builtin_trap();
      }
    }
  }
  return 0;
}
