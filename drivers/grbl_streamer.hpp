// The grbl/grblHAL streaming protocol, pure: character counting against the board's
// receive buffer (every line is answered `ok` or `error:N`, in order), realtime commands
// that bypass the buffer (`?` status, `!` feed hold, `~` resume, Ctrl-X reset) and status
// polling. A status report may come before the answer of a line grblHAL already took (its
// `Ln:` then names that line); after an `error:N` grblHAL refuses every later G-code line
// until `$X`, so the stream stops there (tests/data/grblhal/, docs/links.md). Fed reply lines and
// the time like LineStreamer; GrblSession (grbl_session.hpp) drives it over a ByteStream
// (docs/links.md).
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace trunnion::drivers {

using Seconds = double;

// `<Idle|MPos:1.000,2.000,3.000,0.000,0.000|Bf:15,128|FS:0,0>`
struct GrblStatus {
  std::string state;                     // Idle, Run, Hold:0, Alarm...
  std::vector<double> machine_position;  // MPos, as many axes as reported
  std::optional<long> planner_free;      // Bf: blocks
  std::optional<long> buffer_free;       // Bf: bytes
  std::optional<long> line_number;       // Ln: the N of the block running (grblHAL, $10)
};

enum class GrblReplyKind { ok, error, alarm, status, welcome, message, other };

struct GrblReply {
  GrblReplyKind kind = GrblReplyKind::other;
  std::optional<long> code;  // error:N, ALARM:N
  GrblStatus status;         // for `status`
  std::string text;
};

// Any bytes give a result; fuzzed (tests/fuzz/grbl_reply_fuzz.cpp).
GrblReply parse_grbl_reply(std::string_view line);

// A `$$` setting the job needs at least: grblHAL's $110.. max rates (units/min), $120..
// accelerations (units/s²), $130.. travel (units), with what it is for in the message.
struct GrblSettingNeed {
  int number = 0;
  double minimum = 0.0;
  std::string what;  // "X max rate (mm/min) for joints.x.max_velocity 150 mm/s"
};

struct GrblStreamerConfig {
  std::size_t receive_buffer_bytes = 127;  // grbl's RX_BUFFER_SIZE 128, one kept free
  Seconds status_interval_s = 0.25;        // `?` this often while streaming
  Seconds reply_timeout_s = 5.0;           // no reply at all for this long: give up
  // Start with a status query `?` and stream nothing until grbl answers it: a board that
  // boots as its port opens (an Arduino's DTR reset) loses what arrives meanwhile and
  // prints its banner, which before that answer means "ask again", not "it restarted". A
  // status report in alarm fails the stream at once. `?` needs no buffer room and a
  // second answer is harmless, unlike an empty line's extra `ok`.
  bool handshake = false;
  // Send each line as `N<k> <command>` (k from 1) when it fits grbl's 80 characters: grbl
  // takes N and ignores its order; grblHAL reports the running block's N as `Ln:` in its
  // status when `$10` asks for line numbers, which narrows down, after a reconnect, what it
  // ran (docs/links.md).
  bool number_lines = false;
  // The axes of MPos in order, as the board reports them (its tilt letter is the profile's).
  std::string mpos_axes = "XYZBC";
  // How far MPos may be from where a line leaves the axes (it reports 3 decimals).
  double position_tolerance = 0.002;
  // Asked with `$$` after the handshake, before any line: the stream fails, one message per
  // setting too low, when grblHAL would run the job slower or shorter than planned.
  std::vector<GrblSettingNeed> settings_needed;
  // Once every line is answered, poll `?` until grbl reports a state other than Run, Hold,
  // Jog or Home (Idle, Alarm...), then be done with that report in last_status(): where the
  // axes stopped (the host's M114). With no lines, only that report is asked for: a banner
  // before it means the board booted and is asked again, and `ok`/`error:N` answers are
  // those of lines sent before (by a host that died) and are let pass.
  bool status_at_end = false;
};

// What grblHAL's error code means (errors.h names), for messages; empty when unknown.
std::string_view grbl_error_meaning(long code);

enum class GrblState { streaming, done, failed };

class GrblStreamer {
 public:
  GrblStreamer(std::vector<std::string> commands, GrblStreamerConfig config = {});

  void on_reply(std::string_view line, Seconds now);
  // Realtime bytes first (they need no room in the buffer), then whole lines while their
  // characters fit in what the board has free.
  std::string next_bytes(Seconds now);
  void on_time(Seconds now);
  std::optional<Seconds> deadline() const;

  void feed_hold() { realtime_ += '!'; }
  void resume() { realtime_ += '~'; }
  // Ctrl-X: grbl drops its buffer and planner; the stream stops.
  void reset();
  // Ctrl-X as the next bytes and nothing after it (grbl has no M112: the reset stops the
  // axes and empties its planner); the stream fails with the reason.
  void emergency_stop(std::string_view reason);
  // A read or write error: the stream fails with the reason.
  void link_lost(std::string_view reason);
  // The link went away but may come back: hold (nothing sent, no timeouts). grbl keeps
  // running what it received, and its answers meanwhile are lost.
  void hold_for_reconnect();
  // Back on a new link: poll `?` (no lines) until grbl is Idle with an empty receive buffer,
  // then work out from MPos (and Ln) how many of the unanswered lines it ran, and continue
  // after them; fail when that cannot be told (docs/links.md).
  void reconnected(Seconds now);
  bool holding() const { return holding_; }
  bool recovering() const { return recovering_; }

  GrblState state() const { return state_; }
  const std::string& failure() const { return failure_; }
  // `line k: error:N` for each line grbl refused. After the first, grblHAL refuses every
  // later G-code line with the same code until `$X` (its error lock): nothing more is sent,
  // the lines already in its buffer come back refused, then the stream fails saying why.
  const std::vector<std::string>& line_errors() const { return line_errors_; }
  // The indices of the lines grbl answered `error:N` (they did not run).
  const std::vector<std::size_t>& refused_lines() const { return refused_lines_; }
  std::size_t acknowledged_lines() const { return acknowledged_; }
  std::size_t total_lines() const { return commands_.size(); }
  std::size_t bytes_in_flight() const { return in_flight_bytes_; }
  std::size_t bytes_in_flight_limit() const { return config_.receive_buffer_bytes; }
  const std::optional<GrblStatus>& last_status() const { return status_; }
  // Lines grbl ran whose `ok` never came (lost, or sent while the link was down), found out
  // from a status report whose `Ln:` names a later line, or after a reconnect.
  std::size_t answers_lost() const { return answers_lost_; }
  // Lines sent again after a reconnect because grbl had not received them.
  std::size_t lines_resent() const { return lines_resent_; }
  std::size_t reconnects() const { return reconnects_; }

 private:
  void fail(std::string message);
  void on_status(const GrblReply& reply);
  // Where MPos stands after the first `count` lines, from the G-code (G90/G91, G92, G28).
  void track_positions(const std::vector<double>& start);
  bool at(std::size_t count, const std::vector<double>& mpos) const;
  std::string line_text(std::size_t index) const;
  // grbl is Idle and has nothing in its receive buffer: all it received has run.
  bool drained(const GrblStatus& status) const;
  void settle(std::size_t executed);
  // Every line answered: done, or with status_at_end first the final report.
  void all_answered();
  void answered(bool refused, const GrblReply& reply, Seconds now);
  // A line of the `$$` answer; its `ok` checks the settings.
  void on_settings_reply(const GrblReply& reply);
  // Seconds the unanswered lines dwell (their G4 P): grbl answers a dwell when it ends.
  Seconds dwell_in_flight() const;
  // When an unanswered line at an Idle report counts as lost (on_time()).
  Seconds idle_answer_deadline() const;

  std::vector<std::string> commands_;
  GrblStreamerConfig config_;
  GrblState state_ = GrblState::streaming;
  std::string failure_;
  std::vector<std::string> line_errors_;
  std::vector<std::size_t> refused_lines_;
  bool awaiting_final_status_ = false;
  std::size_t next_ = 0;
  std::size_t acknowledged_ = 0;
  std::deque<std::size_t> in_flight_;  // line indices, oldest first
  std::size_t in_flight_bytes_ = 0;
  std::string realtime_;
  std::optional<GrblStatus> status_;
  Seconds last_reply_ = 0.0;
  Seconds last_answer_ = 0.0;  // the last ok/error, or the first line out after none in flight
  // The first error:N, its line and the lines refused after it by grblHAL's error lock.
  std::optional<std::size_t> error_line_;
  std::string error_text_;
  std::size_t refused_by_lock_ = 0;
  Seconds next_status_ = 0.0;
  bool status_requested_ = false;
  bool reset_sent_ = false;
  bool handshake_done_ = false;
  bool settings_requested_ = false;
  bool settings_checked_ = false;
  std::vector<std::pair<int, double>> settings_;  // what `$$` answered
  bool holding_ = false;
  bool recovering_ = false;
  std::size_t recovery_floor_ = 0;              // lines known run after the reconnect (from Ln)
  int recovery_fragment_reports_ = 0;           // Idle reports with bytes left in the buffer
  std::optional<long> empty_buffer_free_;       // Bf bytes when grbl's buffer is empty
  std::vector<std::vector<double>> positions_;  // [k]: MPos after the first k lines
  bool positions_from_status_ = false;
  std::size_t answers_lost_ = 0;
  std::size_t lines_resent_ = 0;
  std::size_t reconnects_ = 0;
};

}  // namespace trunnion::drivers
