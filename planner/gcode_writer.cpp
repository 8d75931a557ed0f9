#include "planner/gcode_writer.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>

namespace trunnion::planner {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;
constexpr int kLinearDecimals = 3;  // 1 µm
constexpr int kAngleDecimals = 4;   // 0.0001°: 0.17 µm at 100 mm from the axis
constexpr int kExtrusionDecimals = 5;

double rounded(double value, int decimals) {
  const double scale = std::pow(10.0, decimals);
  return std::round(value * scale) / scale;
}

int tool_number(Tool tool) {
  return tool == Tool::support ? 1 : 0;
}

}  // namespace

std::string format_number(double value, int decimals) {
  std::string text = fmt::format("{:.{}f}", value, decimals);
  if (text.find('.') != std::string::npos) {
    while (text.back() == '0') text.pop_back();
    if (text.back() == '.') text.pop_back();
  }
  if (text == "-0") text = "0";
  return text;
}

GcodeWriter::GcodeWriter(const profile::MachineProfile& profile, std::ostream& out)
    : profile_(profile),
      out_(out),
      inverse_time_(profile.board.dialect != profile::Dialect::marlin),
      tilt_letter_(profile::tilt_letter(profile)),
      grbl_(profile.board.dialect == profile::Dialect::grblhal) {}

void GcodeWriter::line(const std::string& text) {
  out_ << text << '\n';
  ++lines_;
}

void GcodeWriter::begin(const std::string& job_name) {
  line(fmt::format("; trunnion plan of {} for {} ({})", job_name, profile_.name,
                   profile::dialect_name(profile_.board.dialect)));
  line("G21");
  line("G90");
  // grbl has one distance mode for every axis, E included: no relative extrusion.
  if (!grbl_) line("M83");
  line(inverse_time_ ? "G93" : "G94");
  line("G28");
  line("G92 E0");
}

void GcodeWriter::heater(const std::string& command) {
  // grblHAL has no heater: the host heats before the job and the operator watches; the line
  // stays as a comment so the file says what the tool needs.
  line(grbl_ ? "; heater (not grbl's): " + command : command);
}

void GcodeWriter::layer_started(const Layer& layer) {
  line(fmt::format(";LAYER:{} {} {}", layer.index, layer.name,
                   layer.tool == Tool::support ? "support" : "model"));
}

void GcodeWriter::tool_change(Tool tool) {
  const auto& model = profile_.model_extruder;
  const profile::Extruder& next =
      tool == Tool::support && profile_.support_extruder ? *profile_.support_extruder : model;
  if (tool_) {
    const profile::Extruder& previous =
        *tool_ == Tool::support && profile_.support_extruder ? *profile_.support_extruder : model;
    heater(fmt::format("M104 S{} T{}", format_number(previous.standby_temperature_c, 1),
                       tool_number(*tool_)));
  }
  line(fmt::format("T{}", tool_number(tool)));
  heater(fmt::format("M109 S{} T{}", format_number(next.temperature_c, 1), tool_number(tool)));
  tool_ = tool;
}

void GcodeWriter::move(const Move& m) {
  if (m.kind == MoveKind::tool_change) {
    tool_change(m.tool);
    return;
  }
  const bool rotary = profile_.geometry.type != motion::KinematicsType::cartesian;
  const std::array<double, 5> target = {rounded(m.end.linear_mm.x(), kLinearDecimals),
                                        rounded(m.end.linear_mm.y(), kLinearDecimals),
                                        rounded(m.end.linear_mm.z(), kLinearDecimals),
                                        rounded(m.end.tilt_rad / kDegree, kAngleDecimals),
                                        rounded(m.end.c_rad / kDegree, kAngleDecimals)};
  const char letters[5] = {'X', 'Y', 'Z', tilt_letter_, 'C'};
  // G1 for travel too: a rapid (G0) would ignore the planned duration.
  std::string text = "G1";
  double linear2 = 0.0;
  std::array<double, 5> deltas{};
  double angular2 = 0.0;
  bool changed = false;
  for (std::size_t k = 0; k < (rotary ? 5u : 3u); ++k) {
    if (last_[k] && *last_[k] == target[k]) continue;
    const double delta = last_[k] ? target[k] - *last_[k] : 0.0;
    deltas[k] = delta;
    (k < 3 ? linear2 : angular2) += delta * delta;
    text += fmt::format(" {}{}", letters[k],
                        format_number(target[k], k < 3 ? kLinearDecimals : kAngleDecimals));
    last_[k] = target[k];
    changed = true;
  }
  const double e = rounded(m.extrusion_mm, kExtrusionDecimals);
  if (e != 0.0) {
    e_total_ = rounded(e_total_ + e, kExtrusionDecimals);
    text += " E" + format_number(grbl_ ? e_total_ : e, kExtrusionDecimals);
  }
  if (!changed && e == 0.0) return;  // nothing for the board to do

  // The board must take m.duration_s; in inverse time mode every G1 carries its F. A move
  // from an unknown position (the first one, after homing) has no planned duration: it
  // runs at the travel feed in units-per-minute mode.
  if (m.duration_s <= 0.0) {
    const std::string feed = " F" + format_number(profile_.feeds.travel_mm_s * 60.0, 2);
    if (inverse_time_) line("G94");
    line(text + feed);
    if (inverse_time_) line("G93");
    return;
  }
  // Rounding the words may lengthen a joint's step a little: never ask the board for
  // more than a joint's limit because of it, and round F down, never up.
  double seconds = m.duration_s;
  const std::array<motion::Joint, 5> joints = {motion::Joint::x, motion::Joint::y, motion::Joint::z,
                                               motion::Joint::tilt, motion::Joint::c};
  for (std::size_t k = 0; k < (rotary ? 5u : 3u); ++k) {
    const double step = std::abs(deltas[k]) * (k < 3 ? 1.0 : kDegree);
    seconds = std::max(seconds, step / profile_.limits[joints[k]].max_velocity);
  }
  const double minutes = seconds / 60.0;
  const auto floored = [](double value, int decimals) {
    const double scale = std::pow(10.0, decimals);
    return std::floor(value * scale) / scale;
  };
  if (inverse_time_) {
    text += " F" + format_number(floored(1.0 / minutes, 4), 4);
  } else {
    const double length = linear2 > 0.0    ? std::sqrt(linear2)
                          : angular2 > 0.0 ? std::sqrt(angular2)
                                           : std::abs(e);
    text += " F" + format_number(floored(length / minutes, 2), 2);
  }
  line(text);
}

void GcodeWriter::end() {
  heater("M104 S0 T0");
  if (profile_.support_extruder) heater("M104 S0 T1");
  if (inverse_time_) line("G94");
  // grbl releases the motors itself after its idle delay ($1); it has no M84.
  if (!grbl_) line("M84");
  line("; end");
}

}  // namespace trunnion::planner
