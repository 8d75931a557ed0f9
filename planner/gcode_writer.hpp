// Absolute G-code (G90, relative E with M83) for the profile's board dialect. Each move takes
// its planned duration on the board: G93 inverse time where the firmware has it
// (RepRapFirmware, grblHAL), otherwise G94 with F from the firmware's feed rule (Marlin: XYZ
// length, or degrees when only rotary axes move; Klipper: XYZ length, or the largest extra-axis
// step). docs/gcode.md has the rules and sources.
#pragma once

#include <array>
#include <optional>
#include <ostream>
#include <string>
#include <string_view>

#include "machine_profiles/profile.hpp"
#include "planner/plan.hpp"

namespace trunnion::planner {

class GcodeWriter final : public MoveSink {
 public:
  GcodeWriter(const profile::MachineProfile& profile, std::ostream& out);

  void begin(const std::string& job_name);
  void layer_started(const Layer& layer) override;
  void move(const Move& move) override;
  void end();

  std::uint64_t lines() const { return lines_; }

 private:
  void line(std::string_view text);
  void write_line(const char* text, std::size_t size);
  void tool_change(Tool tool);
  void heater(const std::string& command);
  double klipper_cruise_feed(double mean_feed, double length_moved, double peak_over_mean,
                             const std::array<double, 5>& deltas) const;

  const profile::MachineProfile& profile_;
  std::ostream& out_;
  bool inverse_time_ = false;
  char tilt_letter_ = 'B';
  // Last word written per X Y Z T C, as its whole number of 10^-decimals and its value (as
  // rounded), for omitting repeats and for the feed rule, which the board applies to what
  // it was given.
  struct Last {
    bool written = false;
    double whole = 0.0;
    double value = 0.0;
  };
  std::array<Last, 5> last_;
  std::size_t joint_words_ = 5;             // X Y Z, and the rotaries unless cartesian
  std::array<double, 5> joint_velocity_{};  // each word's joint's max velocity, for the feed rule
  std::optional<Tool> tool_;
  std::uint64_t lines_ = 0;
  std::string text_;  // one move's line is built here: kept at its size, never reallocated per move
  // grblHAL: no M83, no heaters (see docs/links.md, "Planned G-code for grblHAL"): each
  // extruder is an absolute axis of its own letter (board.extruder_axes), its running total
  // written; heater lines are comments.
  bool grbl_ = false;
  std::array<double, 2> e_totals_{};  // model, support
  // Klipper: G94 only; without XYZ its F spans the largest extra-axis or E step.
  bool klipper_ = false;
};

// Number formatting of the output: fixed decimals, trailing zeros and point trimmed.
std::string format_number(double value, int decimals);
// The same, appended to `out` (no allocation once `out` has room).
void append_number(std::string& out, double value, int decimals);

}  // namespace trunnion::planner
