#include "host/command_checks.hpp"

#include <fmt/format.h>

#include <array>
#include <cmath>
#include <numbers>

#include "motion/units.hpp"

namespace trunnion::host {
using motion::kRadiansPerDegree;
namespace {


}  // namespace

std::string check_printer_state(PrinterState state, CommandSource source) {
  using S = PrinterState;
  if (source == CommandSource::job) {
    if (state == S::printing) return {};
    return fmt::format("a job's lines go to the board only while printing, not while {}",
                       state_name(state));
  }
  switch (state) {
    case S::idle:
    case S::done:
    case S::cancelled:
    case S::paused:
      return {};
    case S::printing:
      return "a job is printing; pause it first";
    case S::homing:
    case S::heating:
      return fmt::format("the printer is {}; wait until it is done", state_name(state));
    case S::e_stopped:
      return "the printer is e-stopped; reset it first (`trunnion reset`), then home it";
    case S::error:
      return "the printer is in error; reset it first (`trunnion reset`)";
    case S::disconnected:
    case S::connecting:
      return "no board is connected";
  }
  return "unknown state";
}

CommandChecker::CommandChecker(const profile::MachineProfile& profile, double flow_tolerance)
    : profile_(profile), flow_tolerance_(flow_tolerance), tilt_(profile::tilt_letter(profile)) {}

std::string CommandChecker::check(std::string_view command, const GcodePositionTracker& at) const {
  const std::string code = gcode_code(command);
  if (code == "G0" || code == "G1") return check_move(command, at);
  if (profile_.board.heaters == profile::Board::Heaters::none &&
      (code == "M104" || code == "M109" || code == "M140" || code == "M190" || code == "M105")) {
    return fmt::format(
        "{}: this board has no heaters (board.heaters: none); heat with their own controller",
        code);
  }
  if (code == "G2" || code == "G3") {
    return fmt::format("{}: arcs are not checked against the soft limits; expected G1 moves", code);
  }
  return {};
}

std::string CommandChecker::check_and_follow(std::string_view command,
                                             GcodePositionTracker& at) const {
  std::string error = check(command, at);
  if (error.empty()) at.feed(command);
  return error;
}

// Each joint moves linearly from where it is to its target, so a move stays inside the
// soft-limit box when both ends do: the check covers the whole move, not only its end.
std::string CommandChecker::check_move(std::string_view command,
                                       const GcodePositionTracker& at) const {
  const std::string code = gcode_code(command);
  const char letters[5] = {'X', 'Y', 'Z', tilt_, 'C'};
  const AxesPosition& p = at.position();
  std::array<double, 5> target = p.joints;
  std::array<bool, 5> moved{};
  std::array<double, 5> delta{};
  bool deltas_known = true;
  for (std::size_t k = 0; k < 5; ++k) {
    const std::optional<double> v = gcode_word(command, letters[k]);
    if (!v) continue;
    if (!at.axis_homed(k)) {
      return fmt::format("{}: {} is not homed; home it first ({}), then move", code, letters[k],
                         profile_.board.dialect == profile::Dialect::grblhal ? "$H" : "G28");
    }
    moved[k] = true;
    if (at.relative()) {
      if (!at.joint_known(k)) {
        return fmt::format(
            "{}: where {} is is not known (not reported by the board since it connected, "
            "homed, reset or refused a move); a relative move needs it: the board's M114 "
            "answer, or an absolute (G90) move of {} first",
            code, letters[k], letters[k]);
      }
      target[k] = p.joints[k] + *v;
      delta[k] = *v;
    } else {
      target[k] = *v;
      delta[k] = *v - p.joints[k];
      deltas_known = deltas_known && at.joint_known(k);
    }
  }
  for (std::size_t k = 0; k < 5; ++k) {
    if (!moved[k] && !at.joint_known(k)) continue;
    const motion::JointLimits& limit = profile_.limits.joint[k];
    if (limit.continuous) continue;
    const double scale = k >= 3 ? 1.0 / kRadiansPerDegree : 1.0;
    const double min = limit.min * scale, max = limit.max * scale;
    const double value = target[k];
    const double slack = 1e-9 * std::max(1.0, std::abs(value));
    if (value >= min - slack && value <= max + slack) continue;
    const char* unit = k >= 3 ? "deg" : "mm";
    if (moved[k]) {
      return fmt::format("{}: {} would go to {:.3f} {}, outside its soft limits [{:g}, {:g}]", code,
                         letters[k], value, unit, min, max);
    }
    return fmt::format("{}: {} is at {:.3f} {}, outside its soft limits [{:g}, {:g}]", code,
                       letters[k], value, unit, min, max);
  }

  // The extrusion rate of a move that lays a bead: filament volume over the move's time.
  const std::optional<double> e = gcode_word(command, 'E');
  if (!e) return {};
  const bool relative_e = at.relative() || at.relative_extrusion();
  if (!relative_e && !at.e_known()) return {};
  const double extruded = relative_e ? *e : *e - p.e;
  if (extruded <= 0.0 || !deltas_known) return {};
  const double feed = gcode_word(command, 'F').value_or(at.feed_rate());  // mm/min or 1/min
  if (!(feed > 0.0)) return {};
  const double linear = std::hypot(delta[0], delta[1], delta[2]);
  const double rotary = std::hypot(delta[3], delta[4]);
  double seconds = 0.0;
  double length = linear;
  if (at.inverse_time()) {
    seconds = 60.0 / feed;
  } else if (linear > 0.0) {
    seconds = linear / (feed / 60.0);
  } else if (rotary > 0.0) {
    seconds = rotary / (feed / 60.0);
  } else {
    return {};  // filament alone (a prime): no bead to melt it into
  }
  // A job's words are rounded: on a very short move they cannot tell its rate.
  if (flow_tolerance_ > 0.0 && length < 0.05) return {};
  const int tool = at.tool();
  const profile::Extruder& extruder =
      tool == 1 && profile_.support_extruder ? *profile_.support_extruder : profile_.model_extruder;
  const double area =
      std::numbers::pi * 0.25 * extruder.filament_diameter_mm * extruder.filament_diameter_mm;
  const double flow = extruded * area / seconds;
  if (flow <= extruder.max_volumetric_flow_mm3_s * (1.0 + flow_tolerance_)) return {};
  return fmt::format(
      "{}: E{:g} in {:.3f} s extrudes {:.1f} mm³/s, above T{}'s max_volumetric_flow of {:g} "
      "mm³/s; expected less filament or a lower feed",
      code, extruded, seconds, flow, tool, extruder.max_volumetric_flow_mm3_s);
}

}  // namespace trunnion::host
