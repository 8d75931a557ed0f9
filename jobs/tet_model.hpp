// A tetrahedral model and a scalar field on its vertices, the input of on-device slicing
// (docs/slicing.md): readers for the `.tet` format, TetGen `.node`/`.ele` and one-float-per-line
// fields, from text or from a file.
#pragma once

#include <Eigen/Core>
#include <array>
#include <filesystem>
#include <optional>
#include <string_view>
#include <vector>

#include "io/diagnostic.hpp"

namespace trunnion::planner {

struct TetMesh {
  std::vector<Eigen::Vector3d> vertices;  // mm
  std::vector<std::array<int, 4>> tets;   // 0-based vertex indices
};

// `.tet`: line 1 "<N> vertices", line 2 "<M> tets", N lines "x y z", M lines "4 i j k l"
// (0-based). Blank lines and '#' comments are skipped; line numbers in messages count them.
// Returns false, with every error (at most 50) as file:line: ..., on bad text.
bool parse_tet(std::string_view text, std::string_view source_name, TetMesh& mesh,
               std::vector<Diagnostic>& errors);

// TetGen `.node`: "<N> <dim=3> <attributes> <markers 0|1>", then "<index> x y z [attr...]
// [marker]"; indices count from the first one (0 or 1), consecutively. `first_index` is set.
bool parse_tetgen_node(std::string_view text, std::string_view source_name,
                       std::vector<Eigen::Vector3d>& vertices, int& first_index,
                       std::vector<Diagnostic>& errors);

// TetGen `.ele`: "<M> <nodes per tet 4|10> <attributes>", then "<index> n1 n2 n3 n4 [...]";
// node numbers count from `first_index` (the .node file's) and must be below it + vertex_count.
bool parse_tetgen_ele(std::string_view text, std::string_view source_name, std::size_t vertex_count,
                      int first_index, std::vector<std::array<int, 4>>& tets,
                      std::vector<Diagnostic>& errors);

// One finite number per line, exactly `vertex_count` of them.
bool parse_scalar_field(std::string_view text, std::string_view source_name,
                        std::size_t vertex_count, std::vector<double>& field,
                        std::vector<Diagnostic>& errors);

// Reads `path` by its extension: `.tet`, or TetGen `.node` / `.ele` (the other file beside it).
std::optional<TetMesh> read_tet_mesh(const std::filesystem::path& path,
                                     std::vector<Diagnostic>& errors);
std::optional<std::vector<double>> read_scalar_field(const std::filesystem::path& path,
                                                     std::size_t vertex_count,
                                                     std::vector<Diagnostic>& errors);

}  // namespace trunnion::planner
