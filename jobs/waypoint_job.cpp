#include "jobs/waypoint_job.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <system_error>

#include "io/line_numbers.hpp"
#include "io/text_file.hpp"

namespace trunnion::planner {
namespace {

bool is_digit(char c) {
  return c >= '0' && c <= '9';
}

// What every message about a line's shape ends with: the expected form.
constexpr std::string_view kColumns =
    "a waypoint line is 'x y z nx ny nz' (mm, then the nozzle axis)";

}  // namespace

bool natural_less(std::string_view a, std::string_view b) {
  std::size_t i = 0;
  std::size_t j = 0;
  while (i < a.size() && j < b.size()) {
    if (is_digit(a[i]) && is_digit(b[j])) {
      // Compare the runs as numbers without converting (they may be longer than any integer):
      // skip leading zeros, then the longer run is larger, then digit by digit.
      std::size_t run_a = i;
      std::size_t run_b = j;
      while (run_a < a.size() && a[run_a] == '0') ++run_a;
      while (run_b < b.size() && b[run_b] == '0') ++run_b;
      std::size_t end_a = run_a;
      std::size_t end_b = run_b;
      while (end_a < a.size() && is_digit(a[end_a])) ++end_a;
      while (end_b < b.size() && is_digit(b[end_b])) ++end_b;
      const std::string_view digits_a = a.substr(run_a, end_a - run_a);
      const std::string_view digits_b = b.substr(run_b, end_b - run_b);
      if (digits_a.size() != digits_b.size()) return digits_a.size() < digits_b.size();
      if (digits_a != digits_b) return digits_a < digits_b;
      i = end_a;
      j = end_b;
      continue;
    }
    if (a[i] != b[j]) return a[i] < b[j];
    ++i;
    ++j;
  }
  if (a.size() - i != b.size() - j) return a.size() - i < b.size() - j;
  return a < b;  // equal by value ("010" and "10"): any fixed order will do
}

bool parse_waypoint_layer(std::string_view text, const WaypointJobOptions& options, Layer& layer,
                          std::vector<Diagnostic>& errors) {
  layer.waypoints.clear();
  layer.repaired_normals = 0;
  layer.flipped_normals = 0;
  const std::string file = layer.file.string();
  const std::size_t errors_before = errors.size();

  const auto add = [&](const std::array<double, 6>& v, int number) {
    Waypoint w;
    w.position_mm = {v[0], v[1], v[2]};
    w.normal = {v[3], v[4], v[5]};
    w.source_line = number;
    if (!w.position_mm.allFinite()) {
      errors.push_back(Diagnostic{
          file, number, 0,
          fmt::format("position ({}, {}, {}) is not finite, expected three finite numbers in mm",
                      v[0], v[1], v[2])});
      return;
    }
    if (options.y_up) {
      w.position_mm = y_up_to_z_up(w.position_mm);
      w.normal = y_up_to_z_up(w.normal);
    }
    w.position_mm += options.translation_mm;
    layer.waypoints.push_back(w);
  };
  // for_each_line, with a line of six plain decimals (nearly every one) read whole, its end
  // found with its fields (parse_plain_line_at); any other line as for_each_line gives it.
  int number = 0;
  std::size_t start = 0;
  while (start < text.size()) {
    ++number;
    std::array<double, 6> v{};
    std::size_t end = parse_plain_line_at(text, start, v);
    if (end != std::string_view::npos) {
      add(v, number);
      start = end + 1;
      continue;
    }
    end = std::min(text.find('\n', start), text.size());
    const std::string_view line = text.substr(start, end - start);
    start = end + 1;
    if (is_blank_or_comment(line)) continue;
    // Normals may be nan or inf here: that is a bad normal, repaired below when it can be.
    const std::string problem =
        parse_numbers(line, v, NonFinite::accept, text.data() + text.size());
    if (!problem.empty()) {
      errors.push_back(Diagnostic{file, number, 0, fmt::format("{}; {}", problem, kColumns)});
      continue;
    }
    add(v, number);
  }
  if (errors.size() != errors_before) return false;
  if (layer.waypoints.empty()) {
    errors.push_back(
        Diagnostic{file, 0, 0, fmt::format("the layer has no waypoints; {}", kColumns)});
    return false;
  }

  std::size_t pointing_down = 0;
  for (const Waypoint& w : layer.waypoints) pointing_down += w.normal.z() < 0.0 ? 1 : 0;
  if (static_cast<double>(pointing_down) >
      options.flip_fraction * static_cast<double>(layer.waypoints.size())) {
    for (Waypoint& w : layer.waypoints) w.normal = -w.normal;
    layer.flipped_normals = layer.waypoints.size();
  }

  const double jump_mm =
      layer.tool == Tool::support ? options.support_jump_mm : options.model_jump_mm;
  for (std::size_t i = 0; i < layer.waypoints.size(); ++i) {
    layer.waypoints[i].travel_before =
        i == 0 ||
        (layer.waypoints[i].position_mm - layer.waypoints[i - 1].position_mm).norm() > jump_mm;
  }
  return repair_normals(layer, errors, options.normals);
}

std::unique_ptr<WaypointJob> WaypointJob::open(const std::filesystem::path& directory,
                                               const WaypointJobOptions& options,
                                               std::vector<Diagnostic>& errors) {
  const std::string where = directory.string();
  std::error_code ec;
  if (!std::filesystem::is_directory(directory, ec)) {
    errors.push_back(Diagnostic{where, 0, 0,
                                std::filesystem::exists(directory, ec)
                                    ? "is not a directory, expected a directory of layer files"
                                    : "no such directory, expected a directory of layer files"});
    return nullptr;
  }
  std::vector<LayerFile> files;
  const std::size_t errors_before = errors.size();
  bool has_scheme_numbers = false;
  std::vector<int> numbers;
  for (auto it = std::filesystem::directory_iterator(directory, ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec)) {
    const std::filesystem::path& path = it->path();
    if (path.extension() != ".txt" || !it->is_regular_file(ec)) continue;
    const std::string name = path.stem().string();
    // Names are digits with an optional 'S' for support: "17", "10201", "11200S".
    std::size_t digits = 0;
    while (digits < name.size() && is_digit(name[digits])) ++digits;
    const bool support = digits + 1 == name.size() && name.back() == 'S';
    if (digits == 0 || (digits != name.size() && !support) || digits > 9) {
      errors.push_back(Diagnostic{
          path.string(), 0, 0,
          fmt::format("'{}' is not a layer file name, expected up to 9 digits with an optional S "
                      "for support, e.g. 17.txt or 11200S.txt",
                      path.filename().string())});
      continue;
    }
    int number = 0;
    (void)std::from_chars(name.data(), name.data() + digits, number);
    has_scheme_numbers = has_scheme_numbers || number >= 100;
    files.push_back(LayerFile{path, name, support ? Tool::support : Tool::model, number, 0});
  }
  if (ec) {
    errors.push_back(Diagnostic{where, 0, 0, "cannot list the directory: " + ec.message()});
    return nullptr;
  }
  if (errors.size() != errors_before) return nullptr;
  if (files.empty()) {
    errors.push_back(Diagnostic{where, 0, 0,
                                "has no layer files, expected one .txt file per layer with lines "
                                "'x y z nx ny nz'"});
    return nullptr;
  }
  if (has_scheme_numbers) {
    for (LayerFile& f : files) {
      f.source_piece = f.source_layer % 100;
      f.source_layer /= 100;
    }
  }
  std::sort(files.begin(), files.end(),
            [](const LayerFile& a, const LayerFile& b) { return natural_less(a.name, b.name); });
  return std::unique_ptr<WaypointJob>(new WaypointJob(std::move(files), options));
}

bool WaypointJob::next(Layer& layer, std::vector<Diagnostic>& errors) {
  if (next_index_ >= files_.size()) return false;
  const std::size_t index = next_index_++;
  const LayerFile& f = files_[index];
  layer.name = f.name;
  layer.file = f.path;
  layer.index = index;
  layer.tool = f.tool;
  layer.source_layer = f.source_layer;
  layer.source_piece = f.source_piece;
  if (!read_text_file(f.path, text_)) {
    layer.waypoints.clear();
    errors.push_back(Diagnostic{f.path.string(), 0, 0, "cannot read the layer file"});
    return false;
  }
  return parse_waypoint_layer(text_, options_, layer, errors);
}

}  // namespace trunnion::planner
