// The simulated grblHAL board: a pure state machine like LineBoard (line_board.hpp),
// answering as grblHAL's Simulator does in the recordings of tests/data/grblhal/.
// Character counting is real: received bytes wait in a receive buffer of a fixed size (128
// on grbl, configurable on grblHAL; one byte of it kept free) until the line can be
// executed, and what overflows it is lost; each line is answered `ok` or `error:N` once it
// is in the planner, a dwell once it has ended. After an `error:N` every later G-code line
// is answered with the same error until a `$` line, an empty line or Ctrl-X (grblHAL's
// error lock). Realtime bytes act as they arrive: `?` status (with `Ln:`, the N of the
// running block or of the last line taken), `!` feed hold, `~` resume, Ctrl-X (0x18) reset
// with the banner (`ALARM:3` first when the axes were moving, then locked until `$X`). Moves run in
// simulated time with grbl's feed rule (F is the length of the move in all axes together, in their
// units, per minute; G93: F is 1/minutes), from rest to rest at the board's acceleration.
// docs/links.md lists what is modelled and what is not.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "sim/fault_spec.hpp"
#include "sim/simulated_board.hpp"

namespace trunnion::sim {

struct GrblBoardConfig {
  char tilt_letter = 'B';
  // The build's axes after C, one per extruder (grblHAL has no E): the first moves joint 5,
  // the second its own axis; both reported in MPos after C. Other letters are error:36.
  std::string extruder_letters = "UV";
  std::size_t rx_buffer_bytes = 128;  // grbl's RX_BUFFER_SIZE; grblHAL's default is 1024
  std::size_t planner_blocks = 15;    // grbl's BLOCK_BUFFER_SIZE 16, one kept free
  std::size_t max_line = 80;          // grbl's LINE_BUFFER_SIZE; longer: error:11
  double acceleration = 1500.0;       // units/s², every axis ($120...)
  double rapid_per_min = 6000.0;      // G0, units/min ($110...)
  std::string banner = "GrblHAL 1.1f ['$' or '$HELP' for help]";
  // Where `$H` (homing, all axes or `$H<letters>`) leaves the axes: the profile's endstops.
  JointPosition home_position{};
  // `|Ln:<N of the running block>` in the status report (grblHAL's `$10` line-number bit).
  bool report_line_numbers = true;
  // corrupt, drop, lose-ok, stall-after, reset-after, disconnect-after (no resend: grbl
  // never asks for a line again); counts are lines run.
  FaultSpec faults;
  std::uint64_t seed = 1;
};

struct GrblBoardStatistics {
  std::uint64_t bytes_received = 0;
  std::uint64_t rx_overflow_bytes = 0;  // lost: the host sent more than the buffer holds
  std::uint64_t lines = 0;
  std::uint64_t errors = 0;
  std::uint64_t status_reports = 0;
  std::uint64_t resets = 0;
  std::uint64_t underruns = 0;        // the planner ran dry mid-job and a move came after
  std::uint64_t corrupted_bytes = 0;  // faults
  std::uint64_t dropped_lines = 0;
  std::uint64_t lost_oks = 0;
  bool stalled = false;
  std::uint64_t fault_resets = 0;
};

class GrblBoard final : public SimulatedBoard {
 public:
  explicit GrblBoard(GrblBoardConfig config = {});

  void receive(std::string_view bytes, Seconds now) override;
  void advance(Seconds now) override;
  std::string take_output() override;
  // When advance() next has something to do (a move ends).
  std::optional<Seconds> next_event() const override;

  // Idle, Run, Hold:0
  std::string state() const;
  std::string status_report() const;
  const JointPosition& position() const { return current_; }
  std::size_t rx_used() const { return rx_.size(); }
  std::size_t planner_used() const { return planner_.size(); }
  const std::vector<LogEntry>& log() const { return log_; }
  void on_log(std::function<void(const LogEntry&)> sink) override { log_sink_ = std::move(sink); }
  const GrblBoardStatistics& statistics() const { return stats_; }
  bool wants_disconnect() const override { return wants_disconnect_; }
  void acknowledge_disconnect() override { wants_disconnect_ = false; }

 private:
  struct Block {
    JointPosition target;
    double second_extruder;  // where the second extruder axis ends
    Seconds duration;
    double feed_per_min;
    long line_number;  // its N, 0 without one
  };
  // The joint of an axis letter (0-5), 6 for the second extruder axis, -1 for none.
  int axis_of(char letter) const;
  void send(std::string_view line);
  void send_ok();
  bool chance(double probability);
  void reset();
  // The reset-after fault: as a reset (ALARM:3 first when the axes were moving).
  void fault_reset();
  void count_run_line();
  void process(Seconds now);
  // Runs one line; false when it must wait for a planner block (the line stays buffered).
  bool execute(std::string_view line, Seconds now);
  JointPosition interpolated() const;
  double second_extruder_interpolated() const;

  GrblBoardConfig config_;
  GrblBoardStatistics stats_;
  std::string rx_;
  std::string output_;
  std::deque<Block> planner_;
  JointPosition planned_{};  // where the planner will leave the axes
  JointPosition current_{};  // where they are at the start of the running block
  Seconds block_start_ = 0.0;
  Seconds block_elapsed_ = 0.0;  // of the running block, before block_start_
  Seconds now_ = 0.0;
  bool held_ = false;
  bool absolute_ = true;
  bool inverse_time_ = false;
  std::optional<double> feed_per_min_;
  bool moved_ = false;
  bool alarm_ = false;  // after a reset in motion: G-code refused (error:9) until $X
  int last_error_ = 0;  // the error lock: repeated for every G-code line until $ or empty
  long line_number_ = 0;              // the N of the last G-code line taken (0: it had none)
  std::optional<Seconds> dwell_end_;  // a G4 under way: its ok when it ends
  double second_extruder_planned_ = 0.0;
  double second_extruder_current_ = 0.0;
  std::vector<LogEntry> log_;
  std::function<void(const LogEntry&)> log_sink_;
  std::mt19937_64 random_;
  std::uint64_t lines_run_ = 0;
  bool stalled_ = false;
  bool front_drop_drawn_ = false;
  bool stall_done_ = false;
  bool reset_done_ = false;
  bool disconnect_done_ = false;
  bool wants_disconnect_ = false;
};

}  // namespace trunnion::sim
