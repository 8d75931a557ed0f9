// Profile loading over checked_yaml::Section, which checks every key, type and range and
// collects every error with its line and column instead of stopping at the first.
#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <utility>

#include "io/checked_yaml.hpp"
#include "machine_profiles/profile.hpp"
#include "motion/units.hpp"

namespace trunnion::profile {
using motion::kRadiansPerDegree;
namespace {

using Eigen::Vector3d;
using motion::KinematicsType;
using motion::TiltAxis;

using checked_yaml::Range;
using checked_yaml::Reporter;
using checked_yaml::Section;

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
  const double scale = rotary ? kRadiansPerDegree : 1.0;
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
  j.max_jerk = s.number("max_jerk", 0.05 * j.max_velocity, kPositive, scale);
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
  e.max_volumetric_flow_mm3_s =
      s.number("max_volumetric_flow", e.max_volumetric_flow_mm3_s, Range{0.0, 1000.0, true});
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

HeadModel read_head(Section& s) {
  HeadModel h;
  h.shape = s.choice<HeadShape>(
                 "shape", {{"cone", HeadShape::cone}, {"cylinder", HeadShape::cylinder}}, false)
                .value_or(HeadShape::cone);
  h.nozzle_length_mm = s.number("nozzle_length", h.nozzle_length_mm, Range{0.0, 100.0});
  h.nozzle_radius_mm = s.number("nozzle_radius", h.nozzle_radius_mm, Range{0.0, 10.0});
  h.radius_mm = s.number("radius", h.radius_mm, Range{0.0, 200.0, true});
  if (h.shape == HeadShape::cone) {
    h.half_angle_rad =
        s.number("half_angle", h.half_angle_rad, Range{0.0, 80.0}, kRadiansPerDegree);
  } else {
    s.forbid("half_angle", "applies to shape: cone only");
    h.half_angle_rad = 0.0;
  }
  h.height_mm = s.number("height", h.height_mm, Range{0.0, 1000.0, true});
  if (h.nozzle_radius_mm > h.radius_mm) {
    s.reporter().error(s.value_mark("nozzle_radius"),
                       fmt::format("'{}' ({} mm) must not exceed radius ({} mm)",
                                   s.child_path("nozzle_radius"), h.nozzle_radius_mm, h.radius_mm));
  }
  if (h.nozzle_length_mm >= h.height_mm) {
    s.reporter().error(s.value_mark("height"),
                       fmt::format("'{}' ({} mm) must be greater than nozzle_length ({} mm)",
                                   s.child_path("height"), h.height_mm, h.nozzle_length_mm));
  }
  s.finish();
  return h;
}

struct GpioEntry {
  std::string_view device;
  std::optional<GpioLine> line;
  YAML::Mark mark;  // of its `line` value
  std::string path;
};

GpioEntry read_gpio_line(Section& parent, std::string_view key) {
  GpioEntry entry{key, std::nullopt, parent.mark(), {}};
  if (!parent.has(key)) {
    parent.take(key, false);
    return entry;
  }
  Section s = parent.child(key, false);
  GpioLine line;
  line.chip = s.text("chip", "", true);
  const double offset = s.required_number("line", Range{0.0, 1023.0}).value_or(0.0);
  entry.mark = s.value_mark("line");
  entry.path = s.child_path("line");
  if (offset != std::floor(offset)) {
    s.reporter().error(
        entry.mark, fmt::format("'{}' is '{}', expected a whole line offset", entry.path, offset));
  }
  line.line = static_cast<unsigned>(offset);
  line.active_low = s.boolean("active_low", false);
  s.finish();
  entry.line = line;
  return entry;
}

// grblHAL's extruder axes and heaters (board.extruder_axes, board.heaters): letters the
// build can have after X Y Z and the rotary joints, one per extruder.
void read_grbl_axes(Section& board, MachineProfile& p) {
  const bool grbl = p.board.dialect == Dialect::grblhal;
  using Heaters = Board::Heaters;
  const std::optional<Heaters> heaters =
      board.choice<Heaters>("heaters", {{"board", Heaters::board}, {"none", Heaters::none}}, false);
  p.board.heaters = heaters.value_or(grbl ? Heaters::none : Heaters::board);
  if (grbl && p.board.heaters != Heaters::none) {
    board.reporter().error(board.value_mark("heaters"),
                           "'board.heaters' is board, but grblHAL has no heaters; expected none "
                           "(heat elsewhere: the heater lines stay comments in the G-code)");
  }
  const std::size_t extruders = p.support_extruder ? 2 : 1;
  if (!grbl) {
    board.forbid("extruder_axes", "is for board.dialect grblhal (its extruders are axes)");
    return;
  }
  const std::optional<YAML::Node> node = board.take("extruder_axes", false);
  if (!node) {
    p.board.extruder_axes = std::string("UV").substr(0, extruders);
    return;
  }
  const char tilt = tilt_letter(p);
  std::string letters;
  bool good = node->IsSequence() && node->size() == extruders;
  for (std::size_t i = 0; good && i < node->size(); ++i) {
    const YAML::Node element = (*node)[i];
    const std::string letter = element.IsScalar() ? element.Scalar() : std::string();
    good = letter.size() == 1 && std::string_view("ABCUVW").find(letter[0]) != std::string::npos &&
           letter[0] != tilt && letter[0] != 'C' && letters.find(letter[0]) == std::string::npos;
    letters += letter;
  }
  if (!good) {
    board.reporter().error(
        board.value_mark("extruder_axes"),
        fmt::format("'board.extruder_axes' must list {} axis letter{} of the grblHAL build, one "
                    "per extruder (model first), each one of A B C U V W, not {} nor C (the "
                    "rotary joints) and not repeated, e.g. [{}]",
                    extruders, extruders == 1 ? "" : "s", tilt, extruders == 1 ? "U" : "U, V"));
    return;
  }
  p.board.extruder_axes = letters;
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
  p.planning.singular_cone_rad = planning.number("singular_cone", 6.0 * kRadiansPerDegree,
                                                 Range{0.0, 45.0}, kRadiansPerDegree);
  p.planning.max_normal_deviation_rad = planning.number(
      "max_normal_deviation", 6.0 * kRadiansPerDegree, Range{0.0, 45.0}, kRadiansPerDegree);
  p.planning.tip_tolerance_mm = planning.number("tip_tolerance", 0.01, Range{0.0, 1.0, true});
  p.planning.travel_clearance_mm = planning.number("travel_clearance", 5.0, Range{0.0, 500.0});
  using OnHeadCollision = PlanningTolerances::OnHeadCollision;
  p.planning.on_head_collision =
      planning
          .choice<OnHeadCollision>(
              "on_head_collision",
              {{"fail", OnHeadCollision::fail}, {"warn", OnHeadCollision::warn}}, false)
          .value_or(OnHeadCollision::fail);
  planning.finish();

  Section head = root.child("head", false);
  p.head = read_head(head);

  Section board = root.child("board", true);
  p.board.dialect = board
                        .choice<Dialect>("dialect",
                                         {{"marlin", Dialect::marlin},
                                          {"reprapfirmware", Dialect::reprapfirmware},
                                          {"grblhal", Dialect::grblhal},
                                          {"klipper", Dialect::klipper}},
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
  p.board.rx_buffer_bytes = board
                                .choice<unsigned>("rx_buffer_bytes",
                                                  {{"32", 32u},
                                                   {"64", 64u},
                                                   {"128", 128u},
                                                   {"256", 256u},
                                                   {"512", 512u},
                                                   {"1024", 1024u},
                                                   {"2048", 2048u}},
                                                  false)
                                .value_or(p.board.rx_buffer_bytes);
  p.board.shutdown_heaters_off =
      board.choice<bool>("shutdown_heaters", {{"off", true}, {"keep", false}}, false)
          .value_or(p.board.shutdown_heaters_off);
  read_grbl_axes(board, p);
  board.finish();

  Section api = root.child("api", false);
  p.api.tcp = api.text("tcp", "");
  if (std::string error; !p.api.tcp.empty() && !parse_tcp_listen(p.api.tcp, error)) {
    root.reporter().error(api.value_mark("tcp"), "api.tcp " + error);
  }
  p.api.token_file = api.text("token_file", "");
  api.finish();

  Section gpio = root.child("gpio", false);
  const std::array<GpioEntry, 4> lines = {
      read_gpio_line(gpio, "estop"), read_gpio_line(gpio, "board_reset"),
      read_gpio_line(gpio, "psu"), read_gpio_line(gpio, "filament_runout")};
  gpio.finish();
  p.gpio.estop = lines[0].line;
  p.gpio.board_reset = lines[1].line;
  p.gpio.psu = lines[2].line;
  p.gpio.filament_runout = lines[3].line;
  // One device per line: the kernel grants a line to one request.
  for (std::size_t i = 0; i < lines.size(); ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      if (lines[i].line && lines[j].line && lines[i].line->chip == lines[j].line->chip &&
          lines[i].line->line == lines[j].line->line) {
        root.reporter().error(
            lines[i].mark, fmt::format("'{}' ({} line {}) is already gpio.{}'s line", lines[i].path,
                                       lines[i].line->chip, lines[i].line->line, lines[j].device));
      }
    }
  }

  root.finish();
}

}  // namespace

std::optional<TcpListen> parse_tcp_listen(std::string_view text, std::string& error) {
  const auto expected = [&](std::string what) {
    error = "'" + std::string(text) + "': " + what +
            "; expected PORT, ADDRESS:PORT or [IPV6]:PORT with PORT 0 to 65535";
    return std::nullopt;
  };
  TcpListen out;
  std::string_view port = text;
  if (!text.empty() && text.front() == '[') {
    const std::size_t close = text.find(']');
    if (close == std::string_view::npos || close + 1 >= text.size() || text[close + 1] != ':') {
      return expected("an IPv6 address in brackets must be followed by :PORT");
    }
    out.address = std::string(text.substr(1, close - 1));
    port = text.substr(close + 2);
  } else if (const std::size_t colon = text.rfind(':'); colon != std::string_view::npos) {
    out.address = std::string(text.substr(0, colon));
    if (out.address.find(':') != std::string::npos) {
      return expected("an IPv6 address must be in brackets");
    }
    port = text.substr(colon + 1);
  }
  if (out.address.empty() && port.size() != text.size()) return expected("the address is empty");
  if (out.address.empty()) out.address = "127.0.0.1";
  if (port.empty() || port.size() > 5 ||
      !std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return expected("the port is not a number");
  }
  unsigned value = 0;
  for (char c : port) value = value * 10 + static_cast<unsigned>(c - '0');
  if (value > 65535) return expected("the port is out of range");
  out.port = static_cast<std::uint16_t>(value);
  return out;
}

char tilt_letter(const MachineProfile& profile) {
  return profile.geometry.tilt_axis == TiltAxis::a_about_x ? 'A' : 'B';
}

bool has_inverse_time(Dialect dialect) {
  return dialect == Dialect::reprapfirmware || dialect == Dialect::grblhal;
}

std::string_view dialect_name(Dialect dialect) {
  switch (dialect) {
    case Dialect::marlin:
      return "marlin";
    case Dialect::reprapfirmware:
      return "reprapfirmware";
    case Dialect::grblhal:
      return "grblhal";
    case Dialect::klipper:
      return "klipper";
  }
  return "marlin";
}

LoadResult parse_profile(std::string_view yaml_text, std::string_view source_name) {
  Reporter reporter(source_name, "the profile");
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
