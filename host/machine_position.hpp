// Where the board's axes are, followed from the G-code the daemon sends (G90/G91, M82/M83,
// G92, G0/G1, T, heater targets) and corrected by M114 replies; and jog requests checked
// against the profile's soft limits. Pure: no I/O. G-code units (mm, degrees) as on the wire.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "machine_profiles/profile.hpp"

namespace trunnion::host {

struct AxesPosition {
  std::array<double, 5> joints{};  // X Y Z mm, tilt and C degrees
  double e = 0.0;                  // the extruder's logical position (mm)
};

class GcodePositionTracker {
 public:
  explicit GcodePositionTracker(char tilt_letter = 'B') : tilt_(tilt_letter) {}
  // A command as sent (no N, no checksum, no comment).
  void feed(std::string_view command);
  // An `X:1 Y:2 Z:3 B:4 C:5 E:6` reply; false when it is not one.
  bool take_m114(std::string_view reply);

  const AxesPosition& position() const { return position_; }
  double feed_rate() const { return feed_; }  // the last F (mm/min)
  int tool() const { return tool_; }
  bool relative_extrusion() const { return relative_e_; }
  std::array<double, 2> hotend_targets() const { return hotend_target_; }
  double bed_target() const { return bed_target_; }
  bool homed() const { return homed_; }
  char tilt_letter() const { return tilt_; }

 private:
  char tilt_;
  AxesPosition position_;
  bool relative_ = false;
  bool relative_e_ = false;
  double feed_ = 0.0;
  int tool_ = 0;
  std::array<double, 2> hotend_target_{};
  double bed_target_ = 0.0;
  bool homed_ = false;
};

// The value of word `letter` in a G-code command, if present and numeric.
std::optional<double> gcode_word(std::string_view command, char letter);

enum class JogFrame { machine, part };

struct JogRequest {
  char axis = 'X';                     // X Y Z, the tilt letter (A or B) or C
  double distance = 0.0;               // mm or degrees
  double speed = 0.0;                  // mm/s or deg/s; 0: a tenth of the joint's max velocity
  JogFrame frame = JogFrame::machine;  // part: X Y Z move the tip in the part frame
};

struct JogPlan {
  std::vector<std::string> commands;  // G91-free: absolute G1 to the target
  std::string error;                  // empty when the jog may go
};

// The G-code for a jog from `at`, or why not: beyond the soft limits (the message names the
// axis, the target and the range), an unknown axis, or a tilt or C jog in the part frame.
JogPlan plan_jog(const profile::MachineProfile& profile, const AxesPosition& at,
                 const JogRequest& jog);

// Park for a pause: retract `retract_mm` and lift Z by `lift_mm` (clamped to the Z soft
// limit); resume: back over the part at the lifted height with all five axes, descend,
// prime and restore the extruder position and feed. Both absolute (G90, M83 left as found).
std::vector<std::string> park_commands(const profile::MachineProfile& profile,
                                       const GcodePositionTracker& at, double retract_mm,
                                       double lift_mm);
std::vector<std::string> unpark_commands(const profile::MachineProfile& profile,
                                         const GcodePositionTracker& at, double retract_mm,
                                         double lift_mm);

}  // namespace trunnion::host
