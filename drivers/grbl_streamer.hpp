// The grbl/grblHAL streaming protocol, pure: character counting against the board's
// receive buffer (every line is answered `ok` or `error:N`, in order), realtime commands
// that bypass the buffer (`?` status, `!` feed hold, `~` resume, Ctrl-X reset) and status
// polling. Fed reply lines and the time like LineStreamer; GrblSession (grbl_session.hpp)
// drives it over a ByteStream (docs/links.md).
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
};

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

  GrblState state() const { return state_; }
  const std::string& failure() const { return failure_; }
  // `line k: error:N` for each line grbl refused; streaming goes on, as grbl's stream.py.
  const std::vector<std::string>& line_errors() const { return line_errors_; }
  std::size_t acknowledged_lines() const { return acknowledged_; }
  std::size_t total_lines() const { return commands_.size(); }
  std::size_t bytes_in_flight() const { return in_flight_bytes_; }
  std::size_t bytes_in_flight_limit() const { return config_.receive_buffer_bytes; }
  const std::optional<GrblStatus>& last_status() const { return status_; }

 private:
  void fail(std::string message);

  std::vector<std::string> commands_;
  GrblStreamerConfig config_;
  GrblState state_ = GrblState::streaming;
  std::string failure_;
  std::vector<std::string> line_errors_;
  std::size_t next_ = 0;
  std::size_t acknowledged_ = 0;
  std::deque<std::size_t> in_flight_;  // line indices, oldest first
  std::size_t in_flight_bytes_ = 0;
  std::string realtime_;
  std::optional<GrblStatus> status_;
  Seconds last_reply_ = 0.0;
  Seconds next_status_ = 0.0;
  bool status_requested_ = false;
  bool reset_sent_ = false;
  bool handshake_done_ = false;
};

}  // namespace trunnion::drivers
