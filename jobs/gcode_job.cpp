#include "jobs/gcode_job.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numbers>
#include <system_error>
#include <utility>

#include "io/line_numbers.hpp"

namespace trunnion::planner {
namespace {

using Eigen::Vector3d;

// Less XY motion than this is no motion: E on such a move primes or retracts in place.
constexpr double kMinMotionMm = 1e-6;
// Z above the layer's by more than this is a new layer (files without markers).
constexpr double kMinLayerStepMm = 1e-6;
// Largest magnitude of a number word; keeps every sum and width finite.
constexpr double kMaxWordValue = 1e9;
// Arcs are replaced by chords whose sagitta is at most this (the brief's bound is 0.01 mm).
constexpr double kArcToleranceMm = 0.009;
constexpr double kMaxArcSegments = 100000.0;
constexpr double kMaxBeadHeightMm = 10.0;

constexpr std::string_view kWordForm = "expected a letter followed by a number, e.g. X12.5";

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
}

bool is_letter(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z');
}

bool ends_word(char c) {
  return is_space(c) || is_letter(c) || c == ';' || c == '(' || c == '*';
}

std::string_view trimmed(std::string_view text) {
  while (!text.empty() && is_space(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_space(text.back())) text.remove_suffix(1);
  return text;
}

std::optional<int> as_integer(std::optional<double> value) {
  if (!value || *value != std::floor(*value) || std::abs(*value) > 1e6) return std::nullopt;
  return static_cast<int>(*value);
}

bool iequals_suffix(const std::string& name, std::string_view suffix) {
  if (name.size() < suffix.size()) return false;
  for (std::size_t i = 0; i < suffix.size(); ++i) {
    const char c = name[name.size() - suffix.size() + i];
    if (std::tolower(static_cast<unsigned char>(c)) != suffix[i]) return false;
  }
  return true;
}

}  // namespace

bool is_gcode_file(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  const std::string name = path.filename().string();
  return iequals_suffix(name, ".gcode") || iequals_suffix(name, ".gco") ||
         iequals_suffix(name, ".g");
}

bool is_layer_marker(std::string_view line) {
  line = trimmed(line);
  return line.starts_with(";LAYER_CHANGE") || line.starts_with(";LAYER:");
}

GcodeReader::GcodeReader(const GcodeJobOptions& options, std::filesystem::path file,
                         bool layer_markers)
    : options_(options),
      file_(std::move(file)),
      file_name_(file_.string()),
      layer_markers_(layer_markers),
      filament_area_mm2_(std::numbers::pi * 0.25 * options.filament_diameter_mm *
                         options.filament_diameter_mm) {}

bool GcodeReader::next_word(std::string_view line, std::size_t& position, Word& word, int number,
                            std::vector<Diagnostic>& errors) const {
  while (position < line.size()) {
    const char c = line[position];
    if (is_space(c)) {
      ++position;
    } else if (c == '(') {
      const std::size_t close = line.find(')', position);
      position = close == std::string_view::npos ? line.size() : close + 1;
    } else if (c == ';' || c == '*') {  // comment, or the checksum after an N line
      position = line.size();
    } else {
      break;
    }
  }
  if (position >= line.size()) return false;
  const std::size_t start = position;
  const int column = static_cast<int>(start) + 1;
  if (!is_letter(line[start])) {
    while (position < line.size() && !is_space(line[position])) ++position;
    errors.push_back(Diagnostic{file_name_, number, column,
                                fmt::format("'{}' is not a G-code word, {}",
                                            line.substr(start, position - start), kWordForm)});
    position = line.size();
    return false;
  }
  ++position;
  while (position < line.size() && !ends_word(line[position])) ++position;
  const std::string_view text = line.substr(start, position - start);
  word.letter = static_cast<char>(std::toupper(static_cast<unsigned char>(line[start])));
  word.value.reset();
  if (text.size() > 1) {
    word.value = parse_number(text.substr(1));
    if (!word.value) {
      errors.push_back(Diagnostic{file_name_, number, column,
                                  fmt::format("'{}' is not a G-code word, {}", text, kWordForm)});
      position = line.size();
      return false;
    }
    if (std::abs(*word.value) > kMaxWordValue) {
      errors.push_back(
          Diagnostic{file_name_, number, column,
                     fmt::format("'{}' is out of range, expected a magnitude up to {:g}", text,
                                 kMaxWordValue)});
      position = line.size();
      return false;
    }
  }
  return true;
}

void GcodeReader::marker(std::string_view comment, int number, std::vector<Diagnostic>& errors) {
  const auto value_of = [&](std::string_view key) { return trimmed(comment.substr(key.size())); };
  if (comment.starts_with("LAYER_CHANGE")) {
    ++layer_serial_;
    ++slicer_layer_;
    marker_z_.reset();
    marker_height_.reset();
  } else if (comment.starts_with("LAYER:")) {
    const std::string_view text = value_of("LAYER:");
    const auto layer = as_integer(parse_number(text));
    if (!layer) {
      errors.push_back(Diagnostic{
          file_name_, number, 0,
          fmt::format("';LAYER:{}' has no layer number, expected ;LAYER:<integer>", text)});
      return;
    }
    ++layer_serial_;
    slicer_layer_ = *layer;
    marker_z_.reset();
    marker_height_.reset();
  } else if (comment.starts_with("Z:") && layer_markers_) {
    const std::string_view text = value_of("Z:");
    const auto z = parse_number(text);
    if (!z) {
      errors.push_back(
          Diagnostic{file_name_, number, 0,
                     fmt::format("';Z:{}' has no layer height, expected ;Z:<mm>", text)});
      return;
    }
    marker_z_ = *z;
  } else if (comment.starts_with("HEIGHT:")) {
    const std::string_view text = value_of("HEIGHT:");
    const auto height = parse_number(text);
    if (!height || *height <= 0.0 || *height > kMaxBeadHeightMm) {
      errors.push_back(Diagnostic{
          file_name_, number, 0,
          fmt::format("';HEIGHT:{}' is not a layer height, expected ;HEIGHT:<mm> above 0 and up "
                      "to {:g}",
                      text, kMaxBeadHeightMm)});
      return;
    }
    marker_height_ = *height;
  }
}

bool GcodeReader::feed(std::string_view line, int number, Layer& done,
                       std::vector<Diagnostic>& errors) {
  ++stats_.lines;
  const std::string_view code = trimmed(line);
  if (code.starts_with(';')) {
    marker(trimmed(code.substr(1)), number, errors);
    return false;
  }
  std::size_t position = 0;
  Word word;
  if (!next_word(line, position, word, number, errors)) return false;  // blank or bad
  if (word.letter == 'N' && !next_word(line, position, word, number, errors)) return false;

  if (word.letter == 'T') {
    const auto tool = as_integer(word.value);
    if (!tool || *tool < 0 || *tool > 1) {
      errors.push_back(Diagnostic{file_name_, number, 0,
                                  "this tool is not supported, expected T0 (model) or T1 "
                                  "(support)"});
      return false;
    }
    tool_ = *tool == 1 ? Tool::support : Tool::model;
    return false;
  }
  const auto code_number = as_integer(word.value);
  if (word.letter == 'M' && code_number && (*code_number == 82 || *code_number == 83)) {
    e_relative_ = *code_number == 83;
    return false;
  }
  if (word.letter != 'G' || !code_number) {
    ++stats_.ignored_commands;  // M104, M106, M117 text, ...: nothing that moves
    return false;
  }
  switch (*code_number) {
    case 0:
    case 1:
      return move(line, position, number, false, false, done, errors);
    case 2:
    case 3:
      return move(line, position, number, true, *code_number == 2, done, errors);
    case 20:
      errors.push_back(Diagnostic{file_name_, number, 0,
                                  "G20 selects inches, which are not supported; expected "
                                  "millimetres (G21)"});
      return false;
    case 21:
      return false;
    case 90:
    case 91:
      relative_ = *code_number == 91;
      return false;
    case 28: {
      // Homing: the homed axes (all, when none is named) are somewhere we do not know.
      bool any = false;
      std::array<bool, 3> homed{};
      while (next_word(line, position, word, number, errors)) {
        const auto axis = std::string_view("XYZ").find(word.letter);
        if (axis == std::string_view::npos) continue;
        homed[axis] = true;
        any = true;
      }
      for (std::size_t k = 0; k < 3; ++k) {
        if (homed[k] || !any) position_[k].reset();
      }
      section_open_ = false;
      return false;
    }
    case 92: {
      std::array<std::optional<double>, 4> set;  // X Y Z E
      bool any = false;
      const std::size_t errors_before = errors.size();
      while (next_word(line, position, word, number, errors)) {
        const auto axis = std::string_view("XYZE").find(word.letter);
        if (axis == std::string_view::npos) continue;
        set[axis] = word.value.value_or(0.0);
        any = true;
      }
      if (errors.size() != errors_before) return false;
      for (std::size_t k = 0; k < 4; ++k) {
        if (!set[k] && any) continue;
        const double value = set[k].value_or(0.0);
        if (k == 3) {
          e_ = value;
        } else {
          position_[k] = value;
          section_open_ = false;
        }
      }
      return false;
    }
    default:
      ++stats_.ignored_commands;  // G4, G29, G80, ...
      return false;
  }
}

bool GcodeReader::move(std::string_view line, std::size_t position, int number, bool arc,
                       bool clockwise, Layer& done, std::vector<Diagnostic>& errors) {
  std::array<std::optional<double>, 3> axis_words;
  std::optional<double> e_word, i_word, j_word, r_word;
  Word word;
  const std::size_t errors_before = errors.size();
  while (next_word(line, position, word, number, errors)) {
    std::optional<double>* slot = nullptr;
    switch (word.letter) {
      case 'X':
        slot = &axis_words[0];
        break;
      case 'Y':
        slot = &axis_words[1];
        break;
      case 'Z':
        slot = &axis_words[2];
        break;
      case 'E':
        slot = &e_word;
        break;
      case 'I':
        slot = &i_word;
        break;
      case 'J':
        slot = &j_word;
        break;
      case 'R':
        slot = &r_word;
        break;
      case 'F':
        break;  // the planner takes its feeds from the profile
      default:
        continue;
    }
    if (!word.value) {
      errors.push_back(
          Diagnostic{file_name_, number, 0,
                     fmt::format("'{}' has no number, expected {}", word.letter, kWordForm)});
      return false;
    }
    if (slot) *slot = word.value;
  }
  if (errors.size() != errors_before) return false;

  const std::array<std::optional<double>, 3> from = position_;
  std::array<std::optional<double>, 3> to = from;
  bool axis_moved = false;
  for (std::size_t k = 0; k < 3; ++k) {
    if (!axis_words[k]) continue;
    axis_moved = true;
    to[k] = relative_ ? (from[k] ? std::optional<double>(*from[k] + *axis_words[k]) : std::nullopt)
                      : axis_words[k];
  }
  double e_delta = 0.0;
  if (e_word) {
    e_delta = relative_ || e_relative_ ? *e_word : *e_word - e_;
    e_ = relative_ || e_relative_ ? e_ + *e_word : *e_word;
  }
  position_ = to;

  const bool known = from[0] && from[1] && from[2] && to[0] && to[1] && to[2];
  if (!known) {
    if (e_delta > 0.0 && (axis_words[0] || axis_words[1])) ++stats_.unknown_position_moves;
    if (axis_moved) section_open_ = false;
    return false;
  }
  const Vector3d a(*from[0], *from[1], *from[2]);
  const Vector3d b(*to[0], *to[1], *to[2]);

  if (!arc) {
    if ((b - a).head<2>().norm() > kMinMotionMm) {
      if (e_delta > 0.0) return extrude(a, b, e_delta, number, true, done, errors);
      section_open_ = false;  // a travel (or a wipe while retracting)
      return false;
    }
    if (std::abs(b.z() - a.z()) > 0.0) section_open_ = false;
    if (e_delta < 0.0) ++stats_.retractions;
    return false;
  }

  // An arc in the XY plane around a centre given by I J (relative to the start) or by R.
  ++stats_.arcs;
  Eigen::Vector2d centre;
  if (i_word || j_word) {
    centre = a.head<2>() + Eigen::Vector2d(i_word.value_or(0.0), j_word.value_or(0.0));
  } else if (r_word) {
    // As grbl: the centre on the side that gives the short arc for R > 0, the long one for R < 0.
    const Eigen::Vector2d d = (b - a).head<2>();
    const double chord = d.norm();
    const double radius = *r_word;
    const double square = 4.0 * radius * radius - chord * chord;
    if (chord <= kMinMotionMm || square < 0.0) {
      errors.push_back(Diagnostic{
          file_name_, number, 0,
          fmt::format("the arc's radius R{:g} cannot reach its end point {:.3f} mm away, "
                      "expected |R| at least half the distance",
                      radius, chord)});
      return false;
    }
    double h = -std::sqrt(square) / chord;
    if (!clockwise) h = -h;
    if (radius < 0.0) h = -h;
    centre = a.head<2>() + 0.5 * Eigen::Vector2d(d.x() - d.y() * h, d.y() + d.x() * h);
  } else {
    errors.push_back(Diagnostic{file_name_, number, 0,
                                "the arc has no centre, expected I and J (or R) on G2/G3"});
    return false;
  }
  const double r0 = (a.head<2>() - centre).norm();
  const double r1 = (b.head<2>() - centre).norm();
  if (r0 <= kMinMotionMm || std::abs(r1 - r0) > std::max(0.05, 1e-3 * r0)) {
    errors.push_back(Diagnostic{
        file_name_, number, 0,
        fmt::format("the arc's end is {:.3f} mm off its circle (radius {:.3f} mm), expected I J "
                    "(or R) that put start and end on one circle",
                    std::abs(r1 - r0), r0)});
    return false;
  }
  const double a0 = std::atan2(a.y() - centre.y(), a.x() - centre.x());
  const double a1 = std::atan2(b.y() - centre.y(), b.x() - centre.x());
  double sweep = a1 - a0;
  if (clockwise && sweep >= -1e-12) sweep -= 2.0 * std::numbers::pi;
  if (!clockwise && sweep <= 1e-12) sweep += 2.0 * std::numbers::pi;
  const double r = std::max(r0, r1);
  const double step =
      r > kArcToleranceMm ? 2.0 * std::acos(1.0 - kArcToleranceMm / r) : std::numbers::pi / 2;
  const double segments = std::ceil(std::abs(sweep) / step);
  if (segments > kMaxArcSegments) {
    errors.push_back(Diagnostic{
        file_name_, number, 0,
        fmt::format("the arc (radius {:.1f} mm) needs more than {:g} chords, expected a smaller "
                    "arc",
                    r, kMaxArcSegments)});
    return false;
  }
  const int n = std::max(1, static_cast<int>(segments));
  bool finished = false;
  Vector3d previous = a;
  for (int i = 1; i <= n; ++i) {
    const double s = static_cast<double>(i) / n;
    Vector3d point = b;
    if (i < n) {
      const double angle = a0 + s * sweep;
      const double radius = r0 + s * (r1 - r0);
      point = Vector3d(centre.x() + radius * std::cos(angle), centre.y() + radius * std::sin(angle),
                       a.z() + s * (b.z() - a.z()));
    }
    if (e_delta > 0.0) {
      finished = extrude(previous, point, e_delta / n, number, i == 1, done, errors) || finished;
    } else {
      section_open_ = false;
    }
    previous = point;
  }
  return finished;
}

bool GcodeReader::extrude(const Vector3d& from, const Vector3d& to, double e_delta, int number,
                          bool may_split, Layer& done, std::vector<Diagnostic>& errors) {
  if (!layer_markers_ && may_split && (!seen_extrusion_ || from.z() > layer_z_ + kMinLayerStepMm)) {
    ++layer_serial_;  // a file without markers: Z rose between extrusions
    ++slicer_layer_;
  }
  seen_extrusion_ = true;
  if (geometry_serial_ != layer_serial_) {
    geometry_serial_ = layer_serial_;
    layer_z_ = marker_z_.value_or(from.z());
    step_height_ = layer_z_ - previous_layer_z_;
    // What comes before the first marker (a purge line) is not a layer below layer 0.
    if (!layer_markers_ || slicer_layer_ >= 0 || layer_serial_ > 0) {
      previous_layer_z_ = layer_z_;
    } else {
      step_height_ = layer_z_;
    }
  }
  const double height = marker_height_.value_or(step_height_);
  if (height <= kMinLayerStepMm) {
    if (height_error_serial_ != layer_serial_) {
      height_error_serial_ = layer_serial_;
      errors.push_back(Diagnostic{
          file_name_, number, 0,
          fmt::format("the layer at Z {:.3f} is not above the previous one (Z {:.3f}), expected "
                      "Z to rise between layers or a ;HEIGHT: comment",
                      layer_z_, layer_z_ - step_height_)});
    }
    return false;
  }

  bool finished = false;
  if (!current_.waypoints.empty() && (current_serial_ != layer_serial_ || current_.tool != tool_)) {
    std::swap(done, current_);
    current_.waypoints.clear();
    finished = true;
  }
  if (current_.waypoints.empty()) start_piece();
  stats_.extruded_mm += e_delta;
  if (!section_open_) {
    Waypoint w;
    w.position_mm = from + options_.translation_mm;
    w.travel_before = true;
    w.height_mm = height;
    w.source_line = number;
    current_.waypoints.push_back(w);
  }
  Waypoint w;
  w.position_mm = to + options_.translation_mm;
  w.height_mm = height;
  // The bead that puts down this much filament over this length: the planner's volumetric
  // extrusion (width * height * length / filament area) gives back the slicer's E.
  w.width_mm = e_delta * filament_area_mm2_ / (height * (to - from).norm());
  w.source_line = number;
  current_.waypoints.push_back(w);
  section_open_ = true;
  return finished;
}

void GcodeReader::start_piece() {
  if (current_serial_ != layer_serial_) {
    piece_ = 0;
    tools_in_layer_ = 0;
  } else {
    ++piece_;
  }
  current_serial_ = layer_serial_;
  const unsigned bit = 1u << static_cast<unsigned>(tool_);
  std::string name = slicer_layer_ < 0 && layer_markers_ ? "start" : std::to_string(slicer_layer_);
  if (tool_ == Tool::support) name += ".T1";
  if ((tools_in_layer_ & bit) != 0) name += fmt::format("#{}", piece_);
  tools_in_layer_ |= bit;
  current_.name = std::move(name);
  current_.file = file_;
  current_.index = layers_out_++;
  current_.tool = tool_;
  current_.source_layer = slicer_layer_;
  current_.source_piece = piece_;
  current_.repaired_normals = 0;
  current_.flipped_normals = 0;
  current_.waypoints.clear();
  section_open_ = false;
}

bool GcodeReader::finish(Layer& done) {
  if (current_.waypoints.empty()) return false;
  std::swap(done, current_);
  current_.waypoints.clear();
  return true;
}

GcodeParse parse_gcode(std::string_view text, const GcodeJobOptions& options,
                       const std::filesystem::path& file) {
  GcodeParse result;
  bool markers = false;
  for_each_line(text,
                [&](std::string_view line, int) { markers = markers || is_layer_marker(line); });
  GcodeReader reader(options, file, markers);
  Layer layer;
  for_each_line(text, [&](std::string_view line, int number) {
    if (reader.feed(line, number, layer, result.errors)) result.layers.push_back(layer);
  });
  if (reader.finish(layer)) result.layers.push_back(layer);
  result.statistics = reader.statistics();
  if (!result.errors.empty()) result.layers.clear();
  return result;
}

std::unique_ptr<GcodeJob> GcodeJob::open(const std::filesystem::path& path,
                                         const GcodeJobOptions& options,
                                         std::vector<Diagnostic>& errors) {
  const std::string where = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    errors.push_back(Diagnostic{where, 0, 0, "cannot read the file, expected a G-code file"});
    return nullptr;
  }
  // Whether to split at the slicer's markers or where Z rises: decided for the whole file.
  std::string line;
  bool markers = false;
  while (!markers && std::getline(in, line)) markers = is_layer_marker(line);
  in.clear();
  in.seekg(0);

  // Every error, and the layer count, without keeping more than one layer.
  const std::size_t errors_before = errors.size();
  GcodeReader reader(options, path, markers);
  Layer layer;
  std::size_t count = 0;
  int number = 0;
  while (std::getline(in, line)) count += reader.feed(line, ++number, layer, errors) ? 1 : 0;
  if (in.bad()) {
    errors.push_back(Diagnostic{where, number, 0, "reading the file failed"});
    return nullptr;
  }
  count += reader.finish(layer) ? 1 : 0;
  if (errors.size() != errors_before) return nullptr;
  if (count == 0) {
    errors.push_back(Diagnostic{where, 0, 0,
                                "has no extruding moves, expected G1 moves with X or Y and a "
                                "rising E from a known position"});
    return nullptr;
  }
  std::unique_ptr<GcodeJob> job(new GcodeJob(path, options, markers, count, reader.statistics()));
  job->in_.open(path, std::ios::binary);
  return job;
}

bool GcodeJob::next(Layer& layer, std::vector<Diagnostic>& errors) {
  if (ended_) return false;
  const std::size_t errors_before = errors.size();
  while (std::getline(in_, line_)) {
    if (reader_.feed(line_, ++line_number_, layer, errors)) return errors.size() == errors_before;
  }
  ended_ = true;
  if (in_.bad()) {
    errors.push_back(Diagnostic{path_.string(), line_number_, 0, "reading the file failed"});
    return false;
  }
  return reader_.finish(layer) && errors.size() == errors_before;
}

}  // namespace trunnion::planner
