// Where the board's axes are, followed from the G-code the board acknowledged (G90/G91,
// M82/M83, G92, G0/G1, G93/G94, T, heater targets) and set by its M114 replies; which axes a
// G28 the board acknowledged homed; and jog requests checked against the profile's soft
// limits. Pure: no I/O. G-code units (mm, degrees) as on the wire.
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
  // `extruder_letters`: grblHAL's axis letters for the extruders (model, support), which it
  // has instead of E; empty for boards with E.
  explicit GcodePositionTracker(char tilt_letter = 'B', std::string extruder_letters = {})
      : tilt_(tilt_letter), extruder_letters_(std::move(extruder_letters)) {}
  // A command the board took (no N, no checksum, no comment). An M114 applies the answer
  // that came before its ok again (a G28 fed before it in the same batch forgot it).
  void feed(std::string_view command);
  // An `X:1 Y:2 Z:3 B:4 C:5 E:6` reply (any order, E anywhere); false when it is not one.
  // Every joint is known after it.
  bool take_m114(std::string_view reply);
  // A grbl status report's MPos (X Y Z tilt C, then the extruder axes): every joint known,
  // E the model extruder's axis, the support extruder's after it.
  void take_machine_position(const std::vector<double>& mpos);
  // The board's position is not known (a refused move, a reset, an e-stop, a reconnect)
  // until the next M114 answer.
  void forget_position();
  // Nothing is homed (start, e-stop, reset, reconnect) until a G28 the board acknowledged.
  void forget_homing();

  const AxesPosition& position() const { return position_; }
  // The support extruder's axis (grblHAL's second extruder letter); E is the model's.
  double second_extruder() const { return second_e_; }
  const std::string& extruder_letters() const { return extruder_letters_; }
  double feed_rate() const { return feed_; }  // the last F (mm/min)
  int tool() const { return tool_; }
  bool relative_extrusion() const { return relative_e_; }
  std::array<double, 2> hotend_targets() const { return hotend_target_; }
  double bed_target() const { return bed_target_; }
  // Every axis homed by a G28 the board acknowledged since the last forget_homing().
  bool homed() const;
  bool axis_homed(std::size_t joint) const { return homed_[joint]; }
  // Joint k's position (X Y Z tilt C) is the board's: set by M114, an absolute move or G92
  // since the last forget_position() or G28.
  bool joint_known(std::size_t joint) const { return known_[joint]; }
  bool e_known() const { return e_known_; }
  bool position_known() const;
  bool relative() const { return relative_; }
  bool inverse_time() const { return inverse_time_; }
  char tilt_letter() const { return tilt_; }

 private:
  // A word for extruder `index`'s axis (E, or grbl's letter): its new value.
  void extrude(double value, bool relative, std::size_t index);

  char tilt_;
  std::string extruder_letters_;
  double second_e_ = 0.0;
  AxesPosition position_;
  bool relative_ = false;
  bool relative_e_ = false;
  double feed_ = 0.0;
  int tool_ = 0;
  std::array<double, 2> hotend_target_{};
  double bed_target_ = 0.0;
  std::optional<AxesPosition> report_;  // the last M114 answer, until its M114 is fed
  std::array<bool, 5> homed_{};
  std::array<bool, 5> known_{};
  bool e_known_ = false;
  bool inverse_time_ = false;
};

// A batch the board finished: its first `confirmed` commands were acknowledged, those at the
// indices `refused` with an error before their ok (the board skipped them: they change
// nothing, and the position is unknown after them). True when the position must be asked
// again (M114): after a refusal or a G28.
bool follow_board(GcodePositionTracker& tracker, const std::vector<std::string>& commands,
                  std::size_t confirmed, const std::vector<std::size_t>& refused);

// A tracker for the profile's board: its tilt letter, and grblHAL's extruder axis letters.
GcodePositionTracker board_tracker(const profile::MachineProfile& profile);

// The value of word `letter` in a G-code command, if present and numeric.
std::optional<double> gcode_word(std::string_view command, char letter);
// The command's code: "G1", "M104", "T1"...; empty when it has none.
std::string gcode_code(std::string_view command);
// X Y Z tilt C: 0..4; 5 for any other letter.
std::size_t gcode_joint_index(char axis, char tilt_letter);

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
