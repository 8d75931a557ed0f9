// The Marlin line-protocol streamer, pure: fed the board's reply lines and the time, asked
// for the bytes to send next. No threads, no sockets; StreamSession (stream_session.hpp)
// drives it over a ByteStream. The rules, with the Marlin behaviour each relies on, are in
// docs/links.md.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace trunnion::drivers {

using Seconds = double;

// One line of G-code as the board gets it: no comment (from ';'), no white space around it;
// empty when nothing is left to send.
std::string_view gcode_command(std::string_view line);

// The commands of a G-code text as the board should get them: comments and blank lines
// gone, each with the line of the file it came from. `errors` names lines the board could
// never take (too long once numbered and checksummed).
struct PreparedGcode {
  std::vector<std::string> commands;
  std::vector<std::size_t> source_lines;  // 1-based, per command
  std::vector<std::string> errors;
};
// Longest numbered line each firmware takes: Marlin's MAX_CMD_SIZE (96 with the terminator);
// RepRapFirmware takes 255 characters of command (MaxGCodeLength with the terminator), its N
// and checksum not counted: 255 for the whole numbered line is stricter than it needs.
inline constexpr std::size_t kMarlinMaxLine = 95;
inline constexpr std::size_t kReprapfirmwareMaxLine = 255;
// Klippy reads its pseudo-terminal in blocks and has no line limit; this only bounds nonsense.
inline constexpr std::size_t kKlipperMaxLine = 1024;
PreparedGcode prepare_gcode(std::string_view text, std::size_t max_line_length = kMarlinMaxLine);

// `N<number> <command>*<checksum>`: the checksum is the XOR of every byte before '*'.
std::string numbered_line(long number, std::string_view command);
int line_checksum(std::string_view bytes);
// `N<number> <command>*<crc>`: RepRapFirmware 3's CRC-16 of every byte before '*', always
// five digits (StringParser::LineFinished() takes five digits as a CRC).
std::string numbered_line_crc(long number, std::string_view command);

// The line protocol of the board: Marlin's (resend requests, duplicates dropped, XOR
// checksums), RepRapFirmware's (bad lines dropped silently, no line-number check, CRC-16) or
// Klippy's G-code pseudo-terminal (plain lines, one `ok` each, `!! <error>` before the `ok` of
// a refused command; it skips N words and ignores checksums, so none are sent).
enum class LineProtocol { marlin, reprapfirmware, klipper };

struct StreamerConfig {
  LineProtocol protocol = LineProtocol::marlin;
  std::size_t window = 4;  // lines in flight: Marlin's BUFSIZE (RepRapFirmware: 1)
  // Bytes in flight: what the board's serial buffer holds while its command buffer is full
  // (Marlin's RX_BUFFER_SIZE: 128 on AVR boards, 256 or more on 32-bit ones; a ring buffer
  // keeps one byte free).
  std::size_t receive_buffer_bytes = 255;
  Seconds reply_timeout_s = 5.0;  // silence that makes the streamer poke
  int max_pokes = 3;              // unanswered pokes in a row before it gives up
  // RepRapFirmware sends nothing while a command waits (no `busy:`), and reads no poke until
  // it is done: the silence allowed while the line in flight is one that waits (M109, M190,
  // M116, G28, G4, M400, T).
  Seconds waiting_reply_timeout_s = 600.0;
  // A board error about a command (a refused move, `echo:Unknown command`) fails the stream:
  // nothing more is sent after a line the board did not run as written. Off, the errors are
  // only collected (a script of commands typed by the operator runs to its end).
  bool stop_on_board_error = true;
};

// The streamer for a RepRapFirmware board: one line in flight, CRC-16, the rest of `base`.
StreamerConfig reprapfirmware_streamer(StreamerConfig base = {});
// The streamer for Klippy's pseudo-terminal: plain lines, the rest of `base`.
StreamerConfig klipper_streamer(StreamerConfig base = {});

struct StreamerStatistics {
  std::uint64_t lines_sent = 0;    // transmissions of numbered lines, resends included
  std::uint64_t lines_resent = 0;  // transmissions of a line sent before
  std::uint64_t bytes_sent = 0;
  std::uint64_t resend_requests = 0;  // honoured
  std::uint64_t stale_resends_ignored = 0;
  std::uint64_t line_errors = 0;  // checksum, line number... (each followed by a resend)
  std::uint64_t timeouts = 0;
  std::uint64_t pokes = 0;
  std::uint64_t busy_replies = 0;
  std::uint64_t oks = 0;
  std::uint64_t board_errors = 0;  // errors that are not about the line, unknown commands
  std::uint64_t reconnects = 0;
  std::uint64_t lines_repeated_after_reconnect = 0;  // RepRapFirmware: harmless to run twice
};

// Whether running commands[index] a second time leaves the machine as running it once, given
// the modes set by the commands before it: an absolute G0/G1 (no relative E), a temperature,
// fan or mode setting, a wait, a home, a tool select. A relative move, an arc, an extrusion
// in M83 or anything unknown is not.
bool repeat_is_harmless(const std::vector<std::string>& commands, std::size_t index);

enum class StreamState { streaming, done, failed, stopped };

class LineStreamer {
 public:
  LineStreamer(std::vector<std::string> commands, StreamerConfig config = {});

  // A reply line from the board (without its newline), received at `now`.
  void on_reply(std::string_view line, Seconds now);
  // The bytes to write now; empty when the window is full or nothing is left.
  std::string next_bytes(Seconds now);
  // Time passes: a timeout may make the streamer poke or give up.
  void on_time(Seconds now);
  // When on_time() next has something to decide, if anything is awaited.
  std::optional<Seconds> deadline() const;
  // Emergency stop: the next bytes are `M112` alone, ahead of anything queued; then
  // nothing more is sent. `reason` (an e-stop input, a signal) goes into failure().
  void emergency_stop(std::string_view reason = {});
  // Pause (a filament runout, the operator): no new line is sent; lines already sent are
  // still answered, resent and timed out as usual. unpause() continues where it stopped.
  void pause() { paused_ = true; }
  void unpause() { paused_ = false; }
  bool paused() const { return paused_; }
  // The link went away: the stream fails with `reason`.
  void link_lost(std::string_view reason);
  // The link went away but may come back: hold (nothing to send, no timeouts) and, on
  // resume(), resend from the first line not confirmed; lines the board already has are
  // duplicates it drops with an ok, so nothing is lost or doubled. RepRapFirmware drops no
  // duplicate: a line sent and not answered when the link went may have run, and is sent
  // again only when running it twice is harmless; otherwise the stream fails here, naming it.
  void hold_for_reconnect();
  void resume(Seconds now);
  bool holding() const { return holding_; }

  StreamState state() const { return state_; }
  const std::string& failure() const { return failure_; }
  // Errors the board reported about commands (soft limits...): the stream completes, but
  // the job did not run as written.
  const std::vector<std::string>& board_errors() const { return board_error_messages_; }
  std::size_t total_lines() const { return commands_.size() - 1; }
  // Lines the board is known to have taken, in order from the first.
  std::size_t confirmed_lines() const {
    return confirmed_ < 0 ? 0 : static_cast<std::size_t>(confirmed_);
  }
  const StreamerStatistics& statistics() const { return stats_; }
  bool uses_advanced_ok() const { return advanced_ok_; }
  // The bookkeeping in one line, for failure reports and debugging.
  std::string describe() const;

 private:
  struct Transmission {
    long number;        // -1: the M105 poke
    std::size_t bytes;  // with its newline
  };
  void fail(std::string message);
  void on_ok(const struct MarlinReply& reply);
  void on_resend(long number);
  void on_board_error(std::string_view text, std::optional<long> line = std::nullopt);
  bool window_open(std::size_t line_bytes) const;
  void pop_front_transmission();
  bool poke_in_flight() const;
  void poke_answered();
  void confirm(long number);
  std::string format_line(long number, std::string_view command) const;
  bool rrf() const { return config_.protocol == LineProtocol::reprapfirmware; }
  bool klipper() const { return config_.protocol == LineProtocol::klipper; }

  std::vector<std::string> commands_;  // [0] is the M110 that sets the line number
  StreamerConfig config_;
  StreamState state_ = StreamState::streaming;
  std::string failure_;
  std::vector<std::string> board_error_messages_;
  StreamerStatistics stats_;
  long next_ = 0;                       // number of the next line to send
  long high_water_ = 0;                 // one past the highest number ever sent
  long confirmed_ = -1;                 // highest number the board is known to have taken
  std::deque<Transmission> in_flight_;  // sent, no ok yet, in order
  std::size_t in_flight_bytes_ = 0;
  bool advanced_ok_ = false;
  std::uint64_t error_oks_expected_ = 0;  // oks that answer a line error, not a command
  long rewind_target_ = -1;
  std::uint64_t stale_resends_expected_ = 0;
  bool poke_due_ = false;
  int pokes_unanswered_ = 0;
  Seconds last_activity_ = 0.0;
  bool stop_requested_ = false;
  std::string stop_reason_;
  bool holding_ = false;
  bool paused_ = false;
  std::optional<std::string> unknown_command_;  // waits for the ok that says whose it was
};

}  // namespace trunnion::drivers
