// The simulated line-protocol motor board, Marlin or RepRapFirmware (BoardConfig::firmware):
// a pure state machine. Fed received bytes, advanced by simulated time, it emits the reply
// bytes a Marlin 2.x board with ADVANCED_OK, EMERGENCY_PARSER and HOST_KEEPALIVE would (or
// RepRapFirmware 3), executes moves in time with Marlin's feed rule and its own acceleration, and logs every executed command. No threads, no I/O: the
// BoardRunner (board_runner.hpp) connects it to a ByteStream and a Clock.
// docs/links.md describes the dialect, the faults and the log format.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "sim/board_planner.hpp"
#include "sim/fault_spec.hpp"
#include "sim/simulated_board.hpp"

namespace trunnion::sim {

struct AxisRange {
  bool limited = true;
  double min = -1000.0;
  double max = 1000.0;
};

// The line-protocol firmware the board answers as. RepRapFirmware differs from Marlin where
// docs/links.md says ("RepRapFirmware behaviour"): no resend requests, no line-number
// check, CRC-16 checksums, one command at a time, no keep-alives.
enum class LineFirmware { marlin, reprapfirmware };

struct BoardConfig {
  LineFirmware firmware = LineFirmware::marlin;
  char tilt_letter = 'B';
  std::array<AxisRange, 5> soft_limits{};  // X Y Z tilt C; E is never limited
  JointPosition home_position{};           // where the simulated endstops are (E ignored)
  double linear_acceleration_mm_s2 = 1500.0;
  double rotary_acceleration_deg_s2 = 1350.0;
  double extruder_acceleration_mm_s2 = 3000.0;
  double junction_deviation_mm = 0.013;  // Marlin JUNCTION_DEVIATION_MM
  double homing_feed_mm_s = 50.0;
  double default_feed_mm_min = 1500.0;
  std::size_t command_buffer = 4;     // Marlin BUFSIZE
  std::size_t planner_blocks = 16;    // Marlin BLOCK_BUFFER_SIZE
  std::size_t rx_buffer_bytes = 128;  // Marlin RX_BUFFER_SIZE; more is lost
  std::size_t max_line = 96;          // Marlin MAX_CMD_SIZE, including the terminator
  bool advanced_ok = true;
  int extruders = 2;
  double heater_time_constant_s = 15.0;
  double ambient_c = 25.0;
  double temperature_window_c = 1.0;  // Marlin TEMP_WINDOW
  double keepalive_interval_s = 2.0;  // Marlin DEFAULT_KEEPALIVE_INTERVAL
  FaultSpec faults;
  std::uint64_t seed = 1;
};

// `base` answering as RepRapFirmware 3.5 on its USB channel: one command read at a time
// (the channel's GCodeBuffer), a deeper move queue, 255 characters of command, plain ok.
BoardConfig reprapfirmware_board(BoardConfig base);

struct BoardStatistics {
  std::uint64_t bytes_received = 0;
  std::uint64_t lines_received = 0;
  std::uint64_t lines_accepted = 0;  // numbered lines taken into the command buffer
  std::uint64_t commands_executed = 0;
  std::uint64_t checksum_errors = 0;
  std::uint64_t line_number_errors = 0;
  std::uint64_t other_line_errors = 0;  // no checksum, too long
  std::uint64_t duplicates_dropped = 0;
  std::uint64_t resends_requested = 0;
  std::uint64_t corrupted_bytes = 0;           // fault
  std::uint64_t corrupted_lines_accepted = 0;  // passed the checksum with a corrupted byte
  std::uint64_t dropped_lines = 0;             // fault
  std::uint64_t spurious_resends = 0;          // fault
  std::uint64_t lost_oks = 0;                  // fault
  std::uint64_t rx_overflow_bytes = 0;
  std::uint64_t underruns = 0;
  double heater_wait_s = 0.0;  // time M109 held the buffer waiting for a temperature
  std::uint64_t limit_errors = 0;
  std::uint64_t unknown_commands = 0;
  std::uint64_t resets = 0;
  std::uint64_t lines_discarded = 0;      // RepRapFirmware: dropped silently (bad or missing check)
  std::uint64_t duplicates_executed = 0;  // RepRapFirmware: a line number seen before, run again
  bool stalled = false;
  bool killed = false;
};

// A received line split into its parts. Pure, so it is fuzzed (tests/fuzz).
struct ReceivedLine {
  std::optional<long> line_number;  // the N word, when the line starts with one
  std::optional<int> checksum;      // the number after '*', when there is one
  bool checksum_malformed = false;  // '*' followed by something that is not 0..255
  int computed_checksum = 0;        // XOR of every byte before '*'
  std::size_t checksum_digits = 0;  // digits after '*' when they are all digits (else 0)
  long checksum_number = -1;        // their value when 1 to 5 digits (RepRapFirmware's CRC)
  int computed_crc16 = 0;           // CRC-16/XMODEM of every byte before '*'
  bool star = false;                // there is a '*'
  std::string command;              // without N, checksum and comment, trimmed
};
ReceivedLine split_received_line(std::string_view line);

class LineBoard final : public SimulatedBoard {
 public:
  explicit LineBoard(BoardConfig config);

  // Bytes that arrived on the serial line at `now`.
  void receive(std::string_view bytes, Seconds now) override;
  // Lets simulated time pass: moves complete, heaters warm, waiting commands finish.
  void advance(Seconds now) override;
  // The reply bytes produced so far, handed over once.
  std::string take_output() override;
  // When advance() next has something to do, if anything is pending.
  std::optional<Seconds> next_event() const override;

  // A disconnect fault fired: the runner closes the link and acknowledges it, once.
  bool wants_disconnect() const override { return wants_disconnect_; }
  void acknowledge_disconnect() override { wants_disconnect_ = false; }

  const BoardStatistics& statistics() const { return stats_; }
  const std::vector<LogEntry>& log() const { return log_; }
  // Also called for each log entry as it happens (for --log files).
  void on_log(std::function<void(const LogEntry&)> sink) override { log_sink_ = std::move(sink); }
  JointPosition position() const { return position_; }
  double temperature(int extruder, Seconds now) const;
  std::size_t planner_depth() const { return planner_.size(); }
  // The board's inner state in one line, for test failure messages.
  std::string describe() const;
  // The job has ended: an empty planner from now on is not an underrun.
  void job_finished() { job_started_ = false; }

 private:
  struct Command {
    std::optional<long> line_number;
    std::string text;
    bool corrupted = false;
  };
  struct Heater {
    double reference_c = 25.0;
    Seconds reference_time = 0.0;
    double target_c = 0.0;
  };
  enum class Step { done, replied, wait };  // replied: done, and it sent its own ok

  void boot(Seconds now);
  void process(Seconds now);
  void take_line(std::string line);
  void take_line_reprapfirmware(const ReceivedLine& parsed, std::string_view raw);
  bool reprapfirmware() const { return config_.firmware == LineFirmware::reprapfirmware; }
  void emergency_stop(Seconds now);
  Step execute(const Command& command, Seconds now);
  Step move(const Command& command, Seconds now);
  void retire_blocks(Seconds now);
  void send(std::string_view line);
  void send_ok(const Command& command);
  void line_error(std::string_view message);
  void record(const Command& command, Seconds now);
  bool chance(double probability);
  void set_heater(int extruder, double target_c, Seconds now);
  Seconds heated_time(int extruder) const;
  std::string temperatures(Seconds now) const;
  void count_accepted_line();

  BoardConfig config_;
  std::mt19937_64 random_;
  BoardStatistics stats_;
  std::string output_;
  std::string rx_;                  // received bytes not yet parsed into lines
  std::vector<bool> rx_corrupted_;  // per byte of rx_: changed by the corrupt fault
  bool line_corrupted_ = false;     // the line being taken held a corrupted byte
  bool discarding_long_line_ = false;
  std::string emergency_line_;  // the emergency parser's view of the incoming line
  std::deque<Command> queue_;   // the command buffer
  BoardPlanner planner_;
  std::vector<LogEntry> log_;
  std::function<void(const LogEntry&)> log_sink_;
  long last_line_ = 0;
  JointPosition position_{};  // planned position: the end of the last block
  bool absolute_ = true;
  bool extruder_relative_ = false;
  bool inverse_time_ = false;
  double feed_mm_min_ = 0.0;
  int tool_ = 0;
  std::vector<Heater> heaters_;
  Heater bed_;
  int execute_stage_ = 0;  // progress of a command that waits (G28, M109)
  Seconds stage_started_ = 0.0;
  std::optional<Seconds> next_keepalive_;
  std::optional<Seconds> next_heating_report_;  // M109 waiting: Marlin reports each second
  bool job_started_ = false;
  bool starving_ = false;
  Seconds now_ = 0.0;
  bool stalled_ = false;
  bool killed_ = false;
  bool wants_disconnect_ = false;
  bool reset_done_ = false;
  bool stall_done_ = false;
  bool disconnect_done_ = false;
  // RepRapFirmware's M575 P0 S<mode>: whether lines must carry a checksum, or a CRC.
  bool checksum_required_ = false;
  bool crc_required_ = false;
  std::optional<long> last_numbered_;  // RepRapFirmware: the last N seen, for duplicates
};

}  // namespace trunnion::sim
