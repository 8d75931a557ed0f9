#include "host/machine_position.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <numbers>

#include "motion/kinematics.hpp"
#include "motion/units.hpp"
#include "planner/gcode_writer.hpp"

namespace trunnion::host {
using motion::kRadiansPerDegree;
namespace {

char upper(char c) {
  return static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
}

std::optional<double> number_at(std::string_view text, std::size_t at) {
  std::size_t end = at;
  while (end < text.size() && (std::isdigit(static_cast<unsigned char>(text[end])) ||
                               text[end] == '.' || text[end] == '-' || text[end] == '+')) {
    ++end;
  }
  if (end == at) return std::nullopt;
  std::string_view digits = text.substr(at, end - at);
  if (digits.front() == '+') digits.remove_prefix(1);
  double value = 0.0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (ec != std::errc() || ptr != digits.data() + digits.size() || !std::isfinite(value)) {
    return std::nullopt;
  }
  return value;
}

}  // namespace

std::string gcode_code(std::string_view command) {
  std::size_t i = 0;
  while (i < command.size() && command[i] == ' ') ++i;
  if (i >= command.size()) return {};
  const char letter = upper(command[i]);
  if (letter != 'G' && letter != 'M' && letter != 'T') return {};
  const std::optional<double> n = number_at(command, i + 1);
  if (!n || *n < 0 || *n != std::floor(*n)) return {};
  return fmt::format("{}{}", letter, static_cast<long>(*n));
}

std::size_t gcode_joint_index(char axis, char tilt) {
  switch (upper(axis)) {
    case 'X':
      return 0;
    case 'Y':
      return 1;
    case 'Z':
      return 2;
    case 'C':
      return 4;
    default:
      return upper(axis) == tilt ? 3 : 5;
  }
}

namespace {

// Whether word `letter` appears after the code, with or without a number ("G28 X").
bool has_word(std::string_view command, char letter) {
  std::size_t i = 0;
  while (i < command.size() && command[i] == ' ') ++i;
  while (i < command.size() && command[i] != ' ') ++i;
  for (; i < command.size(); ++i) {
    if (upper(command[i]) == letter && command[i - 1] == ' ') return true;
  }
  return false;
}

std::string move_line(const std::array<double, 5>& j, char tilt, double feed_mm_min) {
  return fmt::format("G1 X{} Y{} Z{} {}{} C{} F{}", planner::format_number(j[0], 3),
                     planner::format_number(j[1], 3), planner::format_number(j[2], 3), tilt,
                     planner::format_number(j[3], 4), planner::format_number(j[4], 4),
                     planner::format_number(feed_mm_min, 1));
}

}  // namespace

std::optional<double> gcode_word(std::string_view command, char letter) {
  const char wanted = upper(letter);
  // Words start after the code: skip the first token.
  std::size_t i = 0;
  while (i < command.size() && command[i] == ' ') ++i;
  while (i < command.size() && command[i] != ' ') ++i;
  for (; i < command.size(); ++i) {
    if (upper(command[i]) == wanted && (i == 0 || command[i - 1] == ' ')) {
      return number_at(command, i + 1);
    }
  }
  return std::nullopt;
}

void GcodePositionTracker::feed(std::string_view command) {
  const std::string code = gcode_code(command);
  const char letters[5] = {'X', 'Y', 'Z', tilt_, 'C'};
  if (code == "G0" || code == "G1") {
    for (std::size_t k = 0; k < 5; ++k) {
      if (const auto v = gcode_word(command, letters[k])) {
        position_.joints[k] = relative_ ? position_.joints[k] + *v : *v;
        if (!relative_) known_[k] = true;
      }
    }
    if (const auto e = gcode_word(command, 'E')) extrude(*e, relative_ || relative_e_, 0);
    for (std::size_t i = 0; i < extruder_letters_.size() && i < 2; ++i) {
      if (const auto v = gcode_word(command, extruder_letters_[i])) extrude(*v, relative_, i);
    }
    if (const auto f = gcode_word(command, 'F')) feed_ = *f;
  } else if (code == "M114") {
    if (report_) {
      position_.joints = report_->joints;
      known_.fill(true);
      report_.reset();
    }
  } else if (code == "G90") {
    relative_ = false;
    relative_e_ = false;
  } else if (code == "G91") {
    relative_ = true;
  } else if (code == "G93") {
    inverse_time_ = true;
  } else if (code == "G94") {
    inverse_time_ = false;
  } else if (code == "M82") {
    relative_e_ = false;
  } else if (code == "M83") {
    relative_e_ = true;
  } else if (code == "G92") {
    if (const auto e = gcode_word(command, 'E')) extrude(*e, false, 0);
    for (std::size_t i = 0; i < extruder_letters_.size() && i < 2; ++i) {
      if (const auto v = gcode_word(command, extruder_letters_[i])) extrude(*v, false, i);
    }
    for (std::size_t k = 0; k < 5; ++k) {
      if (const auto v = gcode_word(command, letters[k])) {
        position_.joints[k] = *v;
        known_[k] = true;
      }
    }
  } else if (code == "G28") {
    // The axes named, or all of them; where they ended up only the board's M114 says.
    std::array<bool, 5> named{};
    bool any = false;
    for (std::size_t k = 0; k < 5; ++k) {
      named[k] = has_word(command, letters[k]);
      any = any || named[k];
    }
    for (std::size_t k = 0; k < 5; ++k) {
      if (any && !named[k]) continue;
      homed_[k] = true;
      known_[k] = false;
    }
  } else if (command.rfind("$H", 0) == 0) {
    // grbl's homing: the axes named after it (`$HX`), or all of them.
    const std::string_view named = command.substr(2);
    for (std::size_t k = 0; k < 5; ++k) {
      if (!named.empty() && named.find(letters[k]) == std::string_view::npos) continue;
      homed_[k] = true;
      known_[k] = false;
    }
  } else if (!code.empty() && code[0] == 'T') {
    tool_ = std::clamp(std::stoi(code.substr(1)), 0, 1);
  } else if (code == "M104" || code == "M109") {
    const int tool = static_cast<int>(gcode_word(command, 'T').value_or(tool_));
    if (const auto s = gcode_word(command, 'S')) hotend_target_[std::clamp(tool, 0, 1)] = *s;
  } else if (code == "M140" || code == "M190") {
    if (const auto s = gcode_word(command, 'S')) bed_target_ = *s;
  }
}

bool GcodePositionTracker::take_m114(std::string_view reply) {
  if (reply.rfind("X:", 0) != 0) return false;
  const char letters[5] = {'X', 'Y', 'Z', tilt_, 'C'};
  AxesPosition p = position_;
  for (std::size_t k = 0; k < 5; ++k) {
    const std::string key = " " + std::string(1, letters[k]) + ":";
    const std::size_t at = k == 0 ? 0 : reply.find(key);
    if (at == std::string_view::npos) return false;
    const auto v = number_at(reply, at + (k == 0 ? 2 : 3));
    if (!v) return false;
    p.joints[k] = *v;
  }
  bool e = false;
  if (const std::size_t at = reply.find(" E:"); at != std::string_view::npos) {
    if (const auto v = number_at(reply, at + 3)) {
      p.e = *v;
      e = true;
    }
  }
  position_ = p;
  report_ = p;
  known_.fill(true);
  e_known_ = e_known_ || e;
  return true;
}

void GcodePositionTracker::extrude(double value, bool relative, std::size_t index) {
  double& axis = index == 0 ? position_.e : second_e_;
  axis = relative ? axis + value : value;
  if (index == 0 && !relative) e_known_ = true;
}

void GcodePositionTracker::take_machine_position(const std::vector<double>& mpos) {
  if (mpos.size() < 5) return;
  for (std::size_t k = 0; k < 5; ++k) position_.joints[k] = mpos[k];
  known_.fill(true);
  if (mpos.size() > 5 && !extruder_letters_.empty()) {
    position_.e = mpos[5];
    e_known_ = true;
  }
  if (mpos.size() > 6 && extruder_letters_.size() > 1) second_e_ = mpos[6];
}

GcodePositionTracker board_tracker(const profile::MachineProfile& profile) {
  return GcodePositionTracker(
      profile::tilt_letter(profile),
      profile.board.dialect == profile::Dialect::grblhal ? profile.board.extruder_axes : "");
}

void GcodePositionTracker::forget_position() {
  known_.fill(false);
  e_known_ = false;
}

void GcodePositionTracker::forget_homing() {
  homed_.fill(false);
}

bool GcodePositionTracker::homed() const {
  return std::all_of(homed_.begin(), homed_.end(), [](bool h) { return h; });
}

bool GcodePositionTracker::position_known() const {
  return std::all_of(known_.begin(), known_.end(), [](bool k) { return k; });
}

bool follow_board(GcodePositionTracker& tracker, const std::vector<std::string>& commands,
                  std::size_t confirmed, const std::vector<std::size_t>& refused) {
  bool read_position = !refused.empty();
  const std::size_t taken = std::min(confirmed, commands.size());
  for (std::size_t i = 0; i < taken; ++i) {
    if (std::find(refused.begin(), refused.end(), i) != refused.end()) continue;
    tracker.feed(commands[i]);
    read_position = read_position || gcode_code(commands[i]) == "G28";
  }
  if (!refused.empty()) tracker.forget_position();
  return read_position && !tracker.position_known();
}

JogPlan plan_jog(const profile::MachineProfile& profile, const AxesPosition& at,
                 const JogRequest& jog) {
  JogPlan plan;
  const char tilt = profile::tilt_letter(profile);
  const std::size_t k = gcode_joint_index(jog.axis, tilt);
  if (k > 4) {
    plan.error = fmt::format("jog: unknown axis '{}'; expected X, Y, Z, {} or C", jog.axis, tilt);
    return plan;
  }
  if (!std::isfinite(jog.distance) || !std::isfinite(jog.speed) || jog.speed < 0) {
    plan.error = "jog: distance and speed must be finite numbers, speed >= 0";
    return plan;
  }
  std::array<double, 5> target = at.joints;
  if (jog.frame == JogFrame::part) {
    if (k > 2) {
      plan.error = "jog: the part frame moves the tip along X, Y or Z; rotate in the machine frame";
      return plan;
    }
    motion::JointPosition joints;
    joints.linear_mm = {at.joints[0], at.joints[1], at.joints[2]};
    joints.tilt_rad = at.joints[3] * kRadiansPerDegree;
    joints.c_rad = at.joints[4] * kRadiansPerDegree;
    Eigen::Vector3d tip = motion::forward(profile.geometry, joints).tip_mm;
    tip[static_cast<Eigen::Index>(k)] += jog.distance;
    const Eigen::Vector3d linear =
        motion::linear_joints_for_tip(profile.geometry, tip, joints.tilt_rad, joints.c_rad);
    for (int i = 0; i < 3; ++i) target[static_cast<std::size_t>(i)] = linear[i];
  } else {
    target[k] += jog.distance;
  }
  const char letters[5] = {'X', 'Y', 'Z', tilt, 'C'};
  for (std::size_t j = 0; j < 5; ++j) {
    const motion::JointLimits& limit = profile.limits.joint[j];
    const double scale = j >= 3 ? 1.0 / kRadiansPerDegree : 1.0;
    const double value = j >= 3 ? target[j] * kRadiansPerDegree : target[j];
    if (!limit.contains(value + (value > 0 ? -1e-9 : 1e-9))) {
      plan.error = fmt::format("jog: {} would go to {:.3f}, outside the soft limits [{:g}, {:g}]",
                               letters[j], target[j], limit.min * scale, limit.max * scale);
      return plan;
    }
  }
  // Feed rule: mm/min of the XYZ length, or degrees/min for a rotary-only move.
  const motion::JointLimits& limit = profile.limits.joint[k];
  double speed = jog.speed > 0
                     ? jog.speed
                     : 0.1 * limit.max_velocity * (k >= 3 ? 1.0 / kRadiansPerDegree : 1.0);
  const double cap = limit.max_velocity * (k >= 3 ? 1.0 / kRadiansPerDegree : 1.0);
  if (cap > 0) speed = std::min(speed, cap);
  if (speed <= 0) speed = k >= 3 ? 10.0 : 5.0;
  plan.commands.push_back("G90");
  plan.commands.push_back(move_line(target, tilt, speed * 60.0));
  return plan;
}

namespace {

// grblHAL's axis letter for the active tool's extruder; none on boards with E.
std::optional<char> extruder_axis(const GcodePositionTracker& at) {
  const std::string& letters = at.extruder_letters();
  if (letters.empty()) return std::nullopt;
  return letters[at.tool() == 1 && letters.size() > 1 ? 1 : 0];
}

double extruder_at(const GcodePositionTracker& at) {
  return at.tool() == 1 && at.extruder_letters().size() > 1 ? at.second_extruder()
                                                            : at.position().e;
}

}  // namespace

std::vector<std::string> park_commands(const profile::MachineProfile& profile,
                                       const GcodePositionTracker& at, double retract_mm,
                                       double lift_mm) {
  const AxesPosition& p = at.position();
  const double z_max = profile.limits.joint[2].max;
  const double lifted = std::min(p.joints[2] + lift_mm, std::isfinite(z_max) ? z_max : 1e9);
  std::vector<std::string> out;
  if (const std::optional<char> axis = extruder_axis(at)) {
    // grblHAL: the extruder is an axis in G90 like the others; the feeds per minute (G94),
    // inverse time again after them where the job prints in it.
    if (at.inverse_time()) out.push_back("G94");
    out.push_back("G90");
    out.push_back(fmt::format("G1 {}{} F2400", *axis,
                              planner::format_number(extruder_at(at) - retract_mm, 5)));
    out.push_back(fmt::format("G1 Z{} F600", planner::format_number(lifted, 3)));
    if (at.inverse_time()) out.push_back("G93");
    return out;
  }
  out.push_back("M83");
  out.push_back(fmt::format("G1 E{} F2400", planner::format_number(-retract_mm, 3)));
  out.push_back("G90");
  out.push_back(fmt::format("G1 Z{} F600", planner::format_number(lifted, 3)));
  if (!at.relative_extrusion()) out.push_back("M82");
  return out;
}

std::vector<std::string> unpark_commands(const profile::MachineProfile& profile,
                                         const GcodePositionTracker& at, double retract_mm,
                                         double lift_mm) {
  const AxesPosition& p = at.position();
  const char tilt = profile::tilt_letter(profile);
  const double z_max = profile.limits.joint[2].max;
  std::array<double, 5> over = p.joints;
  over[2] = std::min(p.joints[2] + lift_mm, std::isfinite(z_max) ? z_max : 1e9);
  std::vector<std::string> out;
  const bool grbl_inverse_time = extruder_axis(at) && at.inverse_time();
  if (grbl_inverse_time) out.push_back("G94");
  out.push_back("G90");
  out.push_back(move_line(over, tilt, 3000.0));     // XY and both rotaries, lifted
  out.push_back(move_line(p.joints, tilt, 600.0));  // descend
  if (const std::optional<char> axis = extruder_axis(at)) {
    // From wherever the axis stands (retracted, or reset to 0), primed by the retraction.
    const double e = extruder_at(at);
    out.push_back(fmt::format("G92 {}{}", *axis, planner::format_number(e - retract_mm, 5)));
    out.push_back(fmt::format("G1 {}{} F2400", *axis, planner::format_number(e, 5)));
    if (grbl_inverse_time) {
      out.push_back("G93");  // every G1 of the job carries its F
    } else if (at.feed_rate() > 0) {
      out.push_back(fmt::format("G1 F{}", planner::format_number(at.feed_rate(), 2)));
    }
    return out;
  }
  out.push_back("M83");
  out.push_back(fmt::format("G1 E{} F2400", planner::format_number(retract_mm, 3)));
  if (!at.relative_extrusion()) {
    out.push_back("M82");
    out.push_back(fmt::format("G92 E{}", planner::format_number(p.e, 5)));
  }
  if (at.feed_rate() > 0) {
    out.push_back(fmt::format("G1 F{}", planner::format_number(at.feed_rate(), 2)));
  }
  return out;
}

}  // namespace trunnion::host
