// Profile loading: a small typed reader over yaml-cpp nodes that checks every key, type and
// range, and collects every error with its line and column instead of stopping at the first.
#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <utility>

#include "machine_profiles/profile.hpp"

namespace trunnion::profile {
namespace {

using Eigen::Vector3d;
using motion::KinematicsType;
using motion::TiltAxis;

constexpr double kDegree = std::numbers::pi / 180.0;

struct Range {
  double min;
  double max;
  bool min_exclusive = false;
};

std::string describe(const Range& r) {
  if (std::isinf(r.max)) return fmt::format("a number {} {}", r.min_exclusive ? ">" : ">=", r.min);
  return fmt::format("a number from {} to {}{}", r.min, r.max,
                     r.min_exclusive ? " (exclusive of the low end)" : "");
}

class Reporter {
 public:
  explicit Reporter(std::string_view file) : file_(file) {}

  void error(const YAML::Mark& mark, std::string message) {
    errors_.push_back(Diagnostic{file_, mark.line >= 0 ? mark.line + 1 : 0,
                                 mark.column >= 0 ? mark.column + 1 : 0, std::move(message)});
  }
  std::vector<Diagnostic>& errors() { return errors_; }

 private:
  std::string file_;
  std::vector<Diagnostic> errors_;
};

// One YAML mapping being read. Every key a reader asks for is marked as known; keys nobody
// asked for are reported by finish() as unknown, with the list of keys that were expected.
class Section {
 public:
  // `mark` locates the section itself (its key), for errors about keys it lacks. A section
  // that is absent altogether reports none of its own required keys: its parent already
  // said it is missing, or it is optional and its defaults apply.
  Section(Reporter& reporter, const std::optional<YAML::Node>& node, std::string path,
          YAML::Mark mark)
      : reporter_(reporter), path_(std::move(path)), mark_(mark), absent_(!node) {
    if (!node || node->IsNull()) return;
    read_entries(*node);
  }

  const YAML::Mark& mark() const { return mark_; }
  const std::string& path() const { return path_; }
  Reporter& reporter() { return reporter_; }

 private:
  void read_entries(const YAML::Node& node) {
    if (!node.IsMap()) {
      reporter_.error(valid(node.Mark()) ? node.Mark() : mark_,
                      fmt::format("'{}' must be a mapping of keys to values", display_path()));
      return;
    }
    for (auto it = node.begin(); it != node.end(); ++it) {
      std::string key = it->first.IsScalar() ? it->first.Scalar() : std::string();
      for (const Entry& seen : entries_) {
        if (seen.key == key) {
          reporter_.error(it->first.Mark(), fmt::format("duplicate key '{}'{}", key, where()));
        }
      }
      entries_.push_back(Entry{std::move(key), it->first, it->second, false});
    }
  }

 public:
  // The value node of `key`, or nullopt; a missing required key is reported.
  std::optional<YAML::Node> take(std::string_view key, bool required) {
    expected_.emplace_back(key);
    for (Entry& entry : entries_) {
      if (entry.key == key && !entry.taken) {
        entry.taken = true;
        return entry.value;
      }
    }
    if (required && !absent_) {
      reporter_.error(mark_, fmt::format("missing key '{}'{}", key, where()));
    }
    return std::nullopt;
  }

  // Marks `key` as known but not allowed here, with the reason.
  void forbid(std::string_view key, std::string_view reason) {
    if (auto node = take(key, false)) {
      reporter_.error(key_mark(key), fmt::format("key '{}'{} {}", key, where(), reason));
    }
  }

  bool has(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key) return true;
    return false;
  }

  double number(std::string_view key, double fallback, const Range& range, double scale = 1.0) {
    auto node = take(key, false);
    if (!node) return fallback;
    return parse_number(*node, key, range, fallback / scale) * scale;
  }

  std::optional<double> required_number(std::string_view key, const Range& range,
                                        double scale = 1.0) {
    auto node = take(key, true);
    if (!node) return std::nullopt;
    const double value = parse_number(*node, key, range, std::nan(""));
    if (std::isnan(value)) return std::nullopt;
    return value * scale;
  }

  bool boolean(std::string_view key, bool fallback) {
    auto node = take(key, false);
    if (!node) return fallback;
    bool value = fallback;
    if (!node->IsScalar() || !YAML::convert<bool>::decode(*node, value)) {
      value_error(*node, key, "true or false");
      return fallback;
    }
    return value;
  }

  std::string text(std::string_view key, std::string fallback, bool required = false) {
    auto node = take(key, required);
    if (!node) return fallback;
    if (!node->IsScalar() || node->Scalar().empty()) {
      value_error(*node, key, "a non-empty string");
      return fallback;
    }
    return node->Scalar();
  }

  template <typename T>
  std::optional<T> choice(std::string_view key,
                          std::initializer_list<std::pair<std::string_view, T>> options,
                          bool required) {
    auto node = take(key, required);
    if (!node) return std::nullopt;
    if (node->IsScalar()) {
      for (const auto& [name, value] : options)
        if (node->Scalar() == name) return value;
    }
    std::string names;
    for (const auto& option : options)
      names += (names.empty() ? "" : ", ") + std::string(option.first);
    value_error(*node, key, "one of: " + names);
    return std::nullopt;
  }

  Vector3d vector3(std::string_view key, const Vector3d& fallback) {
    auto node = take(key, false);
    if (!node) return fallback;
    if (!node->IsSequence() || node->size() != 3) {
      value_error(*node, key, "a list of three numbers [x, y, z] in mm");
      return fallback;
    }
    Vector3d v = fallback;
    for (std::size_t i = 0; i < 3; ++i) {
      const YAML::Node element = (*node)[i];
      double value = 0.0;
      if (!element.IsScalar() || !YAML::convert<double>::decode(element, value) ||
          !std::isfinite(value)) {
        reporter_.error(element.Mark(),
                        fmt::format("'{}' element {} is {}, expected a finite number in mm",
                                    child_path(key), i + 1, shown(element)));
        return fallback;
      }
      v[static_cast<Eigen::Index>(i)] = value;
    }
    return v;
  }

  // A nested mapping; when it is absent the child reads nothing and every getter falls
  // back to its default (or reports its required keys as missing).
  Section child(std::string_view key, bool required) {
    auto node = take(key, required);
    return Section(reporter_, node, child_path(key), node ? key_mark(key) : mark_);
  }

  YAML::Mark key_mark(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key) return entry.key_node.Mark();
    return mark_;
  }

  YAML::Mark value_mark(std::string_view key) const {
    for (const Entry& entry : entries_)
      if (entry.key == key && valid(entry.value.Mark())) return entry.value.Mark();
    return key_mark(key);
  }

  void finish() {
    for (const Entry& entry : entries_) {
      if (entry.taken) continue;
      bool known = false;
      for (const std::string& e : expected_) known = known || e == entry.key;
      if (known) continue;  // a duplicate, already reported
      std::string names;
      for (const std::string& e : expected_) {
        if (names.find(e) == std::string::npos) names += (names.empty() ? "" : ", ") + e;
      }
      reporter_.error(entry.key_node.Mark(), fmt::format("unknown key '{}'{}, expected one of: {}",
                                                         entry.key, where(), names));
    }
  }

  std::string child_path(std::string_view key) const {
    return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  }

  void value_error(const YAML::Node& node, std::string_view key, std::string_view expected) {
    reporter_.error(valid(node.Mark()) ? node.Mark() : key_mark(key),
                    fmt::format("'{}' is {}, expected {}", child_path(key), shown(node), expected));
  }

 private:
  struct Entry {
    std::string key;
    YAML::Node key_node;
    YAML::Node value;
    bool taken;
  };

  static bool valid(const YAML::Mark& m) { return m.line >= 0; }

  static std::string shown(const YAML::Node& node) {
    if (node.IsNull()) return "empty";
    if (node.IsScalar()) return "'" + node.Scalar() + "'";
    if (node.IsSequence()) return "a list";
    if (node.IsMap()) return "a mapping";
    return "invalid";
  }

  std::string where() const { return path_.empty() ? "" : " in '" + path_ + "'"; }
  std::string display_path() const { return path_.empty() ? "the profile" : path_; }

  double parse_number(const YAML::Node& node, std::string_view key, const Range& range,
                      double fallback) {
    double value = 0.0;
    if (!node.IsScalar() || !YAML::convert<double>::decode(node, value) || !std::isfinite(value)) {
      value_error(node, key, describe(range));
      return fallback;
    }
    const bool below = range.min_exclusive ? value <= range.min : value < range.min;
    if (below || value > range.max) {
      value_error(node, key, describe(range));
      return fallback;
    }
    return value;
  }

  Reporter& reporter_;
  std::string path_;
  YAML::Mark mark_;
  bool absent_;
  std::vector<Entry> entries_;
  std::vector<std::string> expected_;
};

constexpr double kInf = std::numeric_limits<double>::infinity();
const Range kPositive{0.0, kInf, true};
const Range kAnyCoordinate{-1e5, 1e5};

motion::RotationSense read_sense(Section& s, std::string_view key) {
  return s
      .choice<motion::RotationSense>(key,
                                     {{"right-handed", motion::RotationSense::right_handed},
                                      {"left-handed", motion::RotationSense::left_handed}},
                                     false)
      .value_or(motion::RotationSense::right_handed);
}

void read_kinematics(Section& s, MachineProfile& p) {
  auto& g = p.geometry;
  g.type = s.choice<KinematicsType>("type",
                                    {{"table-table", KinematicsType::table_table},
                                     {"head-table", KinematicsType::head_table},
                                     {"cartesian", KinematicsType::cartesian}},
                                    true)
               .value_or(KinematicsType::cartesian);
  g.part_origin_mm = s.vector3("part_origin", Vector3d::Zero());
  if (g.type == KinematicsType::cartesian) {
    for (std::string_view key : {"tilt_axis", "tilt_direction", "c_direction", "c_axis_point",
                                 "tilt_axis_point", "tool_length"}) {
      s.forbid(key, "does not apply to a cartesian machine, which has no rotary axes");
    }
    return;
  }
  g.tilt_axis = s.choice<TiltAxis>("tilt_axis",
                                   {{"A", TiltAxis::a_about_x}, {"B", TiltAxis::b_about_y}}, true)
                    .value_or(TiltAxis::b_about_y);
  g.tilt_sense = read_sense(s, "tilt_direction");
  g.c_sense = read_sense(s, "c_direction");
  g.c_axis_point_mm = s.vector3("c_axis_point", Vector3d::Zero());
  if (g.type == KinematicsType::table_table) {
    g.tilt_axis_point_mm = s.vector3("tilt_axis_point", g.c_axis_point_mm);
    s.forbid("tool_length", "applies to head-table machines only");
  } else {
    g.tool_length_mm = s.required_number("tool_length", kPositive).value_or(0.0);
    s.forbid("tilt_axis_point",
             "applies to table-table machines only (a head-table tilt pivot sits "
             "tool_length above the nozzle tip)");
  }
}

motion::JointLimits read_joint(Section& s, bool rotary, bool may_be_continuous) {
  const double scale = rotary ? kDegree : 1.0;
  const std::string unit = rotary ? "deg" : "mm";
  motion::JointLimits j;
  j.continuous = may_be_continuous ? s.boolean("continuous", false) : false;
  if (!may_be_continuous) s.forbid("continuous", "only the C axis may be continuous");
  if (j.continuous) {
    s.forbid("min", "does not apply to a continuous axis");
    s.forbid("max", "does not apply to a continuous axis");
  } else {
    const Range range = rotary ? Range{-3600.0, 3600.0} : kAnyCoordinate;
    auto min = s.required_number("min", range, scale);
    auto max = s.required_number("max", range, scale);
    if (min && max) {
      j.min = *min;
      j.max = *max;
      if (*min >= *max) {
        s.reporter().error(s.value_mark("max"),
                           fmt::format("'{}' must be greater than min ({} {})", s.child_path("max"),
                                       *min / scale, unit));
      }
    }
  }
  j.max_velocity = s.required_number("max_velocity", kPositive, scale).value_or(1.0);
  j.max_acceleration = s.required_number("max_acceleration", kPositive, scale).value_or(1.0);
  s.finish();
  return j;
}

void read_joints(Section& s, MachineProfile& p) {
  using motion::Joint;
  for (auto [key, joint] : {std::pair{"x", Joint::x}, {"y", Joint::y}, {"z", Joint::z}}) {
    Section axis = s.child(key, true);
    p.limits[joint] = read_joint(axis, false, false);
  }
  const bool has_rotaries = p.geometry.type != KinematicsType::cartesian;
  const std::string_view tilt_key = p.geometry.tilt_axis == TiltAxis::a_about_x ? "a" : "b";
  const std::string_view other_tilt = tilt_key == "a" ? "b" : "a";
  if (has_rotaries) {
    Section tilt = s.child(tilt_key, true);
    p.limits[Joint::tilt] = read_joint(tilt, true, false);
    Section c = s.child("c", true);
    p.limits[Joint::c] = read_joint(c, true, true);
    s.forbid(other_tilt, fmt::format("does not match kinematics.tilt_axis, which names {}",
                                     tilt_key == "a" ? "A" : "B"));
  } else {
    for (std::string_view key : {"a", "b", "c"})
      s.forbid(key, "does not apply to a cartesian machine");
    p.limits[Joint::tilt] = motion::JointLimits{0.0, 0.0, false, 1.0, 1.0};
    p.limits[Joint::c] = motion::JointLimits{0.0, 0.0, false, 1.0, 1.0};
  }
  s.finish();
}

Extruder read_extruder(Section& s, bool is_support) {
  Extruder e;
  e.nozzle_diameter_mm = s.number("nozzle_diameter", e.nozzle_diameter_mm, Range{0.05, 5.0});
  e.line_width_mm = s.number("line_width", e.nozzle_diameter_mm, Range{0.05, 10.0});
  e.filament_diameter_mm = s.number("filament_diameter", e.filament_diameter_mm, Range{0.5, 5.0});
  e.temperature_c = s.number("temperature", e.temperature_c, Range{0.0, 500.0});
  e.standby_temperature_c =
      s.number("standby_temperature", e.standby_temperature_c, Range{0.0, 500.0});
  e.retract_length_mm = s.number("retract_length", e.retract_length_mm, Range{0.0, 50.0});
  e.retract_speed_mm_s = s.number("retract_speed", e.retract_speed_mm_s, Range{0.0, 500.0, true});
  e.prime_length_mm = s.number("prime_length", e.retract_length_mm, Range{0.0, 100.0});
  if (is_support) {
    e.offset_mm = s.vector3("offset", Vector3d::Zero());
  } else {
    s.forbid("offset", "is given for the support nozzle, relative to this one");
  }
  if (e.standby_temperature_c > e.temperature_c) {
    s.reporter().error(s.value_mark("standby_temperature"),
                       fmt::format("'{}' must not exceed temperature ({} C)",
                                   s.child_path("standby_temperature"), e.temperature_c));
  }
  s.finish();
  return e;
}

std::optional<GpioLine> read_gpio_line(Section& parent, std::string_view key) {
  if (!parent.has(key)) {
    parent.take(key, false);
    return std::nullopt;
  }
  Section s = parent.child(key, false);
  GpioLine line;
  line.chip = s.text("chip", "", true);
  line.line = static_cast<unsigned>(s.required_number("line", Range{0.0, 1023.0}).value_or(0.0));
  line.active_low = s.boolean("active_low", false);
  s.finish();
  return line;
}

void read_profile(Section& root, MachineProfile& p) {
  p.name = root.text("name", "", true);
  p.description = root.text("description", "");

  Section kinematics = root.child("kinematics", true);
  read_kinematics(kinematics, p);
  kinematics.finish();

  Section joints = root.child("joints", true);
  read_joints(joints, p);

  Section extruders = root.child("extruders", true);
  {
    Section model = extruders.child("model", true);
    p.model_extruder = read_extruder(model, false);
    if (extruders.has("support")) {
      Section support = extruders.child("support", false);
      p.support_extruder = read_extruder(support, true);
    } else {
      extruders.take("support", false);
    }
    extruders.finish();
  }

  Section feeds = root.child("feeds", false);
  const Range feed_range{0.0, 1000.0, true};
  p.feeds.model_mm_s = feeds.number("model", p.feeds.model_mm_s, feed_range);
  p.feeds.support_mm_s = feeds.number("support", p.feeds.support_mm_s, feed_range);
  p.feeds.first_layer_mm_s = feeds.number("first_layer", p.feeds.first_layer_mm_s, feed_range);
  p.feeds.travel_mm_s = feeds.number("travel", p.feeds.travel_mm_s, feed_range);
  feeds.finish();

  Section layers = root.child("layers", false);
  p.layers.min_mm = layers.number("min_thickness", p.layers.min_mm, Range{0.01, 10.0});
  p.layers.max_mm = layers.number("max_thickness", p.layers.max_mm, Range{0.01, 10.0});
  if (p.layers.min_mm > p.layers.max_mm) {
    root.reporter().error(layers.value_mark("max_thickness"),
                          fmt::format("'layers.max_thickness' ({} mm) must not be less than "
                                      "layers.min_thickness ({} mm)",
                                      p.layers.max_mm, p.layers.min_mm));
  }
  layers.finish();

  Section planning = root.child("planning", false);
  p.planning.singular_cone_rad =
      planning.number("singular_cone", 6.0 * kDegree, Range{0.0, 45.0}, kDegree);
  p.planning.max_normal_deviation_rad =
      planning.number("max_normal_deviation", 6.0 * kDegree, Range{0.0, 45.0}, kDegree);
  p.planning.tip_tolerance_mm = planning.number("tip_tolerance", 0.01, Range{0.0, 1.0, true});
  p.planning.travel_clearance_mm = planning.number("travel_clearance", 5.0, Range{0.0, 500.0});
  planning.finish();

  Section board = root.child("board", true);
  p.board.dialect = board
                        .choice<Dialect>("dialect",
                                         {{"marlin", Dialect::marlin},
                                          {"reprapfirmware", Dialect::reprapfirmware},
                                          {"grblhal", Dialect::grblhal}},
                                         true)
                        .value_or(Dialect::marlin);
  p.board.port = board.text("port", p.board.port);
  p.board.baud = static_cast<unsigned>(board
                                           .choice<unsigned>("baud",
                                                             {{"9600", 9600u},
                                                              {"19200", 19200u},
                                                              {"38400", 38400u},
                                                              {"57600", 57600u},
                                                              {"115200", 115200u},
                                                              {"230400", 230400u},
                                                              {"250000", 250000u},
                                                              {"460800", 460800u},
                                                              {"500000", 500000u},
                                                              {"921600", 921600u},
                                                              {"1000000", 1000000u}},
                                                             false)
                                           .value_or(p.board.baud));
  board.finish();

  Section gpio = root.child("gpio", false);
  p.gpio.estop = read_gpio_line(gpio, "estop");
  p.gpio.board_reset = read_gpio_line(gpio, "board_reset");
  p.gpio.psu = read_gpio_line(gpio, "psu");
  p.gpio.filament_runout = read_gpio_line(gpio, "filament_runout");
  gpio.finish();

  root.finish();
}

}  // namespace

char tilt_letter(const MachineProfile& profile) {
  return profile.geometry.tilt_axis == TiltAxis::a_about_x ? 'A' : 'B';
}

std::string_view dialect_name(Dialect dialect) {
  switch (dialect) {
    case Dialect::marlin:
      return "marlin";
    case Dialect::reprapfirmware:
      return "reprapfirmware";
    case Dialect::grblhal:
      return "grblhal";
  }
  return "marlin";
}

LoadResult parse_profile(std::string_view yaml_text, std::string_view source_name) {
  Reporter reporter(source_name);
  YAML::Node document;
  try {
    document = YAML::Load(std::string(yaml_text));
  } catch (const YAML::Exception& e) {
    reporter.error(e.mark, "not valid YAML: " + e.msg);
    return LoadResult{std::nullopt, std::move(reporter.errors())};
  }
  YAML::Mark start;
  start.line = 0;
  start.column = 0;
  if (!document.IsMap()) {
    reporter.error(document.Mark().line >= 0 ? document.Mark() : start,
                   "a profile must be a YAML mapping with at least name, kinematics, joints, "
                   "extruders and board");
    return LoadResult{std::nullopt, std::move(reporter.errors())};
  }
  MachineProfile profile;
  Section root(reporter, std::optional<YAML::Node>(document), "", start);
  read_profile(root, profile);
  if (!reporter.errors().empty()) return LoadResult{std::nullopt, std::move(reporter.errors())};
  return LoadResult{std::move(profile), {}};
}

LoadResult load_profile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return LoadResult{std::nullopt,
                      {Diagnostic{path.string(), 0, 0, "cannot open the profile for reading"}}};
  }
  std::ostringstream text;
  text << in.rdbuf();
  return parse_profile(text.str(), path.string());
}

}  // namespace trunnion::profile
