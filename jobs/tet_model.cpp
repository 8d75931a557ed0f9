#include "jobs/tet_model.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <utility>

#include "io/line_numbers.hpp"
#include "io/text_file.hpp"

namespace trunnion::planner {
namespace {

constexpr std::size_t kMaxErrors = 50;
// Far more than any printable model; keeps a corrupt count from allocating the machine away.
constexpr double kMaxCount = 50'000'000.0;

// Collects errors for one file, at most kMaxErrors of them.
struct Errors {
  std::string_view file;
  std::vector<Diagnostic>& out;
  std::size_t count = 0;
  void add(int line, std::string message) {
    if (count++ < kMaxErrors) out.push_back({std::string(file), line, 0, std::move(message)});
  }
  bool full() const { return count >= kMaxErrors; }
};

// A whole number field, or nullopt.
std::optional<long long> parse_integer(std::string_view field) {
  const auto value = parse_number(field);
  if (!value || *value != std::floor(*value) || std::abs(*value) > 9e15) return std::nullopt;
  return static_cast<long long>(*value);
}

// The fields of a line, split on white space.
std::vector<std::string_view> fields_of(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t position = 0;
  while (const auto field = next_field(line, position)) out.push_back(*field);
  return out;
}

// "<count> <word>" on a header line of a .tet file.
std::optional<std::size_t> parse_count_line(std::string_view line, std::string_view word,
                                            int number, Errors& errors) {
  const auto f = fields_of(line);
  const auto count = f.empty() ? std::nullopt : parse_integer(f[0]);
  if (f.size() > 2 || !count || *count < 0 || static_cast<double>(*count) > kMaxCount ||
      (f.size() == 2 && f[1] != word)) {
    errors.add(number, fmt::format("'{}' is not a count line, expected '<number> {}'",
                                   trim_whitespace(line), word));
    return std::nullopt;
  }
  return static_cast<std::size_t>(*count);
}

// Vertex indices of a tet, checked against the vertex count.
bool check_tet(const std::array<long long, 4>& index, std::size_t vertex_count, int number,
               long long base, Errors& errors, std::array<int, 4>& tet) {
  for (int k = 0; k < 4; ++k) {
    if (index[k] < base || index[k] - base >= static_cast<long long>(vertex_count)) {
      errors.add(number, fmt::format("vertex {} does not exist, expected {} to {}", index[k], base,
                                     base + static_cast<long long>(vertex_count) - 1));
      return false;
    }
    tet[k] = static_cast<int>(index[k] - base);
  }
  for (int a = 0; a < 4; ++a) {
    for (int b = a + 1; b < 4; ++b) {
      if (tet[a] == tet[b]) {
        errors.add(number,
                   fmt::format("vertex {} appears twice, expected 4 different vertices", index[a]));
        return false;
      }
    }
  }
  return true;
}

}  // namespace

bool parse_tet(std::string_view text, std::string_view source_name, TetMesh& mesh,
               std::vector<Diagnostic>& all_errors) {
  mesh = {};
  Errors errors{source_name, all_errors};
  std::optional<std::size_t> vertex_count, tet_count;
  int last_line = 0;
  bool header_ok = true;
  for_each_line(text, [&](std::string_view line, int number) {
    last_line = number;
    if (!header_ok || errors.full() || is_blank_or_comment(line)) return;
    if (!vertex_count) {
      vertex_count = parse_count_line(line, "vertices", number, errors);
      header_ok = vertex_count.has_value();
      if (header_ok) mesh.vertices.reserve(std::min(*vertex_count, text.size() / 6));
      return;
    }
    if (!tet_count) {
      tet_count = parse_count_line(line, "tets", number, errors);
      header_ok = tet_count.has_value();
      if (header_ok) mesh.tets.reserve(std::min(*tet_count, text.size() / 10));
      return;
    }
    if (mesh.vertices.size() < *vertex_count) {
      std::array<double, 3> v{};
      const std::string problem = parse_numbers(line, v);
      if (!problem.empty()) {
        errors.add(number,
                   fmt::format("vertex {}: {}, expected 'x y z'", mesh.vertices.size(), problem));
      }
      mesh.vertices.emplace_back(v[0], v[1], v[2]);
      return;
    }
    if (mesh.tets.size() < *tet_count) {
      std::array<double, 5> v{};
      const std::string problem = parse_numbers(line, v);
      std::array<int, 4> tet{0, 0, 0, 0};
      if (!problem.empty() || v[0] != 4.0) {
        errors.add(number, fmt::format("tet {}: {}, expected '4 i j k l'", mesh.tets.size(),
                                       problem.empty() ? "the first number is not 4" : problem));
      } else {
        std::array<long long, 4> index{};
        bool whole = true;
        for (int k = 0; k < 4; ++k) {
          whole = whole && v[k + 1] == std::floor(v[k + 1]) && std::abs(v[k + 1]) < 9e15;
          index[k] = whole ? static_cast<long long>(v[k + 1]) : 0;
        }
        if (!whole) {
          errors.add(number, fmt::format("tet {}: an index is not a whole number, expected "
                                         "'4 i j k l'",
                                         mesh.tets.size()));
        } else {
          check_tet(index, *vertex_count, number, 0, errors, tet);
        }
      }
      mesh.tets.push_back(tet);
      return;
    }
    errors.add(number, fmt::format("unexpected line after {} vertices and {} tets, expected the "
                                   "end of the file",
                                   *vertex_count, *tet_count));
  });
  if (header_ok && errors.count == 0) {
    if (!vertex_count || !tet_count) {
      errors.add(last_line,
                 "the file ends before its header, expected '<N> vertices' and "
                 "'<M> tets'");
    } else if (mesh.vertices.size() < *vertex_count || mesh.tets.size() < *tet_count) {
      errors.add(last_line,
                 fmt::format("the file ends after {} of {} vertices and {} of {} tets",
                             mesh.vertices.size(), *vertex_count, mesh.tets.size(), *tet_count));
    } else if (mesh.tets.empty()) {
      errors.add(last_line, "the model has no tets, expected at least one");
    }
  }
  if (errors.count > kMaxErrors) {
    all_errors.push_back({std::string(source_name), 0, 0,
                          fmt::format("{} more errors not shown", errors.count - kMaxErrors)});
  }
  if (errors.count != 0) mesh = {};
  return errors.count == 0;
}

bool parse_tetgen_node(std::string_view text, std::string_view source_name,
                       std::vector<Eigen::Vector3d>& vertices, int& first_index,
                       std::vector<Diagnostic>& all_errors) {
  vertices.clear();
  Errors errors{source_name, all_errors};
  std::optional<std::size_t> count;
  std::size_t attributes = 0, markers = 0;
  int last_line = 0;
  bool header_ok = true;
  for_each_line(text, [&](std::string_view raw, int number) {
    last_line = number;
    // TetGen allows a comment after the numbers.
    const std::string_view line = raw.substr(0, raw.find('#'));
    if (!header_ok || errors.full() || is_blank_or_comment(line)) return;
    const auto f = fields_of(line);
    if (!count) {
      std::array<std::optional<long long>, 4> h;
      for (std::size_t k = 0; k < 4 && k < f.size(); ++k) h[k] = parse_integer(f[k]);
      if (f.empty() || f.size() > 4 || !h[0] || *h[0] < 1 || *h[0] > kMaxCount ||
          (f.size() > 1 && (!h[1] || *h[1] != 3)) ||
          (f.size() > 2 && (!h[2] || *h[2] < 0 || *h[2] > 1000)) ||
          (f.size() > 3 && (!h[3] || (*h[3] != 0 && *h[3] != 1)))) {
        errors.add(number, fmt::format("'{}' is not a .node header, expected '<points> 3 "
                                       "<attributes> <0|1 boundary markers>'",
                                       trim_whitespace(line)));
        header_ok = false;
        return;
      }
      count = static_cast<std::size_t>(*h[0]);
      attributes = f.size() > 2 ? static_cast<std::size_t>(*h[2]) : 0;
      markers = f.size() > 3 ? static_cast<std::size_t>(*h[3]) : 0;
      vertices.reserve(std::min(*count, text.size() / 8));
      return;
    }
    if (vertices.size() == *count) {
      errors.add(number, fmt::format("unexpected line after {} points, expected the end of the "
                                     "file",
                                     *count));
      return;
    }
    const std::size_t expected = 4 + attributes + markers;
    const auto index = f.empty() ? std::nullopt : parse_integer(f[0]);
    std::array<double, 3> p{};
    bool ok = f.size() == expected && index.has_value();
    for (std::size_t k = 0; ok && k < 3; ++k) {
      const auto v = parse_number(f[k + 1]);
      ok = v.has_value();
      if (ok) p[k] = *v;
    }
    if (!ok) {
      errors.add(number, fmt::format("point {}: '{}', expected '<index> x y z' and {} more "
                                     "numbers",
                                     vertices.size(), trim_whitespace(line), attributes + markers));
    } else {
      if (vertices.empty()) {
        first_index = static_cast<int>(*index);
        if (*index != 0 && *index != 1) {
          errors.add(number,
                     fmt::format("the first point is numbered {}, expected 0 or 1", *index));
        }
      }
      if (*index != first_index + static_cast<long long>(vertices.size())) {
        errors.add(number, fmt::format("point numbered {}, expected {}", *index,
                                       first_index + static_cast<long long>(vertices.size())));
      }
    }
    vertices.emplace_back(p[0], p[1], p[2]);
  });
  if (header_ok && errors.count == 0) {
    if (!count) {
      errors.add(last_line,
                 "the file has no header, expected '<points> 3 <attributes> "
                 "<markers>'");
    } else if (vertices.size() < *count) {
      errors.add(last_line,
                 fmt::format("the file ends after {} of {} points", vertices.size(), *count));
    }
  }
  if (errors.count != 0) vertices.clear();
  return errors.count == 0;
}

bool parse_tetgen_ele(std::string_view text, std::string_view source_name, std::size_t vertex_count,
                      int first_index, std::vector<std::array<int, 4>>& tets,
                      std::vector<Diagnostic>& all_errors) {
  tets.clear();
  Errors errors{source_name, all_errors};
  std::optional<std::size_t> count;
  std::size_t nodes = 4, attributes = 0;
  int last_line = 0;
  bool header_ok = true;
  for_each_line(text, [&](std::string_view raw, int number) {
    last_line = number;
    const std::string_view line = raw.substr(0, raw.find('#'));
    if (!header_ok || errors.full() || is_blank_or_comment(line)) return;
    const auto f = fields_of(line);
    if (!count) {
      std::array<std::optional<long long>, 3> h;
      for (std::size_t k = 0; k < 3 && k < f.size(); ++k) h[k] = parse_integer(f[k]);
      if (f.empty() || f.size() > 3 || !h[0] || *h[0] < 1 || *h[0] > kMaxCount ||
          (f.size() > 1 && (!h[1] || (*h[1] != 4 && *h[1] != 10))) ||
          (f.size() > 2 && (!h[2] || *h[2] < 0 || *h[2] > 1000))) {
        errors.add(number, fmt::format("'{}' is not a .ele header, expected '<tets> <4|10 "
                                       "nodes> <attributes>'",
                                       trim_whitespace(line)));
        header_ok = false;
        return;
      }
      count = static_cast<std::size_t>(*h[0]);
      nodes = f.size() > 1 ? static_cast<std::size_t>(*h[1]) : 4;
      attributes = f.size() > 2 ? static_cast<std::size_t>(*h[2]) : 0;
      tets.reserve(std::min(*count, text.size() / 10));
      return;
    }
    if (tets.size() == *count) {
      errors.add(number, fmt::format("unexpected line after {} tets, expected the end of the "
                                     "file",
                                     *count));
      return;
    }
    std::array<int, 4> tet{0, 0, 0, 0};
    std::array<long long, 4> index{};
    bool ok = f.size() == 1 + nodes + attributes;
    for (std::size_t k = 0; ok && k < 4; ++k) {
      const auto v = parse_integer(f[k + 1]);
      ok = v.has_value();
      if (ok) index[k] = *v;
    }
    if (!ok) {
      errors.add(number, fmt::format("tet {}: '{}', expected '<index>' and {} node numbers{}",
                                     tets.size(), trim_whitespace(line), nodes,
                                     attributes ? fmt::format(" and {} attributes", attributes)
                                                : std::string()));
    } else {
      check_tet(index, vertex_count, number, first_index, errors, tet);
    }
    tets.push_back(tet);
  });
  if (header_ok && errors.count == 0) {
    if (!count) {
      errors.add(last_line, "the file has no header, expected '<tets> <4|10> <attributes>'");
    } else if (tets.size() < *count) {
      errors.add(last_line, fmt::format("the file ends after {} of {} tets", tets.size(), *count));
    }
  }
  if (errors.count != 0) tets.clear();
  return errors.count == 0;
}

bool parse_scalar_field(std::string_view text, std::string_view source_name,
                        std::size_t vertex_count, std::vector<double>& field,
                        std::vector<Diagnostic>& all_errors) {
  field.clear();
  field.reserve(std::min(vertex_count, text.size() / 2));
  Errors errors{source_name, all_errors};
  int last_line = 0;
  for_each_line(text, [&](std::string_view line, int number) {
    last_line = number;
    if (errors.full() || is_blank_or_comment(line)) return;
    if (field.size() == vertex_count) {
      if (errors.count == 0) {
        errors.add(number, fmt::format("more values than the model's {} vertices, expected one "
                                       "per vertex",
                                       vertex_count));
      }
      return;
    }
    std::array<double, 1> v{};
    const std::string problem = parse_numbers(line, v);
    if (!problem.empty()) {
      errors.add(number, fmt::format("vertex {}: {}, expected one value", field.size(), problem));
    }
    field.push_back(v[0]);
  });
  if (errors.count == 0 && field.size() < vertex_count) {
    errors.add(last_line, fmt::format("the file ends after {} values, expected one for each of "
                                      "the model's {} vertices",
                                      field.size(), vertex_count));
  }
  if (errors.count != 0) field.clear();
  return errors.count == 0;
}

std::optional<TetMesh> read_tet_mesh(const std::filesystem::path& path,
                                     std::vector<Diagnostic>& errors) {
  std::string text;
  const auto read = [&](const std::filesystem::path& p) {
    if (read_text_file(p, text)) return true;
    errors.push_back({p.string(), 0, 0, "cannot read the file"});
    return false;
  };
  std::string extension = path.extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  TetMesh mesh;
  if (extension == ".node" || extension == ".ele") {
    std::filesystem::path node = path, ele = path;
    node.replace_extension(".node");
    ele.replace_extension(".ele");
    int first_index = 0;
    if (!read(node) || !parse_tetgen_node(text, node.string(), mesh.vertices, first_index, errors))
      return std::nullopt;
    if (!read(ele) ||
        !parse_tetgen_ele(text, ele.string(), mesh.vertices.size(), first_index, mesh.tets, errors))
      return std::nullopt;
    return mesh;
  }
  if (!read(path) || !parse_tet(text, path.string(), mesh, errors)) return std::nullopt;
  return mesh;
}

std::optional<std::vector<double>> read_scalar_field(const std::filesystem::path& path,
                                                     std::size_t vertex_count,
                                                     std::vector<Diagnostic>& errors) {
  std::string text;
  if (!read_text_file(path, text)) {
    errors.push_back({path.string(), 0, 0, "cannot read the file"});
    return std::nullopt;
  }
  std::vector<double> field;
  if (!parse_scalar_field(text, path.string(), vertex_count, field, errors)) return std::nullopt;
  return field;
}

}  // namespace trunnion::planner
