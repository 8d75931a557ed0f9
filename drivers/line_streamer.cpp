#include "drivers/line_streamer.hpp"

#include <fmt/format.h>

#include <algorithm>

#include "drivers/marlin_reply.hpp"
#include "gcode/words.hpp"
#include "io/line_numbers.hpp"

namespace trunnion::drivers {
namespace {

// Commands during which RepRapFirmware stays silent for long: heating waits, homing, dwells,
// waits for the moves, tool changes.
bool command_waits(std::string_view command) {
  const gcode::Words words = gcode::parse_words(command);
  if (words.letter == 'T') return true;
  if (words.letter == 'G') return words.code == 28 || words.code == 4;
  if (words.letter == 'M') {
    return words.code == 109 || words.code == 190 || words.code == 116 || words.code == 400;
  }
  return false;
}

}  // namespace

bool repeat_is_harmless(const std::vector<std::string>& commands, std::size_t index) {
  if (index >= commands.size()) return false;
  bool relative = false;    // G91
  bool e_relative = false;  // M83 (or G91)
  for (std::size_t i = 0; i < index; ++i) {
    const gcode::Words w = gcode::parse_words(gcode_command(commands[i]));
    if (w.letter == 'G' && w.code == 90) relative = false;
    if (w.letter == 'G' && w.code == 91) relative = true;
    if (w.letter == 'M' && w.code == 82) e_relative = false;
    if (w.letter == 'M' && w.code == 83) e_relative = true;
  }
  const gcode::Words w = gcode::parse_words(gcode_command(commands[index]));
  if (w.malformed) return false;
  if (w.letter == 'T') return true;  // selecting the active tool again does nothing
  if (w.letter == 'G') {
    if (w.code == 0 || w.code == 1) {
      if (relative) return false;
      return !w.has('E') || !e_relative;
    }
    // Modes, dwell, home, unit and feed modes.
    return w.code == 4 || w.code == 20 || w.code == 21 || w.code == 28 || w.code == 90 ||
           w.code == 91 || w.code == 93 || w.code == 94;
  }
  if (w.letter == 'M') {
    // Extrusion modes, temperatures (set and wait), fans, queries, waits for the moves.
    for (long code : {82L, 83L, 104L, 105L, 106L, 107L, 109L, 114L, 116L, 140L, 190L, 400L}) {
      if (w.code == code) return true;
    }
  }
  return false;
}

int line_checksum(std::string_view bytes) {
  int sum = 0;
  for (char c : bytes) sum ^= static_cast<unsigned char>(c);
  return sum;
}

std::string numbered_line(long number, std::string_view command) {
  std::string line = fmt::format("N{} {}", number, command);
  return fmt::format("{}*{}", line, line_checksum(line));
}

std::string numbered_line_crc(long number, std::string_view command) {
  std::string line = fmt::format("N{} {}", number, command);
  return fmt::format("{}*{:05}", line, gcode::line_crc16(line));
}

StreamerConfig reprapfirmware_streamer(StreamerConfig base) {
  base.protocol = LineProtocol::reprapfirmware;
  // RepRapFirmware never asks for a line again and does not check line numbers: a line it
  // drops (bad CRC) is noticed only by its missing ok, and only with one line in flight is
  // it known which line that was.
  base.window = 1;
  // The poke is a numbered line with its CRC, dropped like any other when a byte of it is
  // corrupted: give a board on a noisy line more of them before calling it dead.
  base.max_pokes = std::max(base.max_pokes, 10);
  return base;
}

StreamerConfig klipper_streamer(StreamerConfig base) {
  base.protocol = LineProtocol::klipper;
  return base;
}

std::string_view gcode_command(std::string_view line) {
  return trim_whitespace(line.substr(0, line.find(';')));
}

PreparedGcode prepare_gcode(std::string_view text, std::size_t max_line_length) {
  PreparedGcode prepared;
  std::size_t line_number = 0;
  while (!text.empty()) {
    const std::size_t end = text.find('\n');
    std::string_view line = text.substr(0, end);
    text = end == std::string_view::npos ? std::string_view{} : text.substr(end + 1);
    ++line_number;
    line = gcode_command(line);
    if (line.empty()) continue;
    // The largest number the stream will give a line is the command count; allow for it.
    const std::string numbered =
        numbered_line(static_cast<long>(prepared.commands.size() + 1), line);
    if (numbered.size() > max_line_length) {
      prepared.errors.push_back(
          fmt::format("line {}: {} characters once numbered and checksummed; the board takes {}",
                      line_number, numbered.size(), max_line_length));
    }
    prepared.commands.emplace_back(line);
    prepared.source_lines.push_back(line_number);
  }
  return prepared;
}

LineStreamer::LineStreamer(std::vector<std::string> commands, StreamerConfig config)
    : config_(config) {
  // Line 0 is `M110`: Marlin takes an M110 line whatever its number and continues from it,
  // so the stream starts cleanly after any earlier session.
  // RepRapFirmware ignores M110 (it checks no line numbers); its line 0 is `M575 P0 S6`
  // instead: from then on its USB channel drops every line without a good CRC, where by
  // default a line whose N or '*' was corrupted would run unchecked.
  commands_.reserve(commands.size() + 1);
  commands_.emplace_back(rrf() ? "M575 P0 S6" : "M110");
  for (std::string& command : commands) commands_.push_back(std::move(command));
}

std::string LineStreamer::format_line(long number, std::string_view command) const {
  if (klipper()) return std::string(command);
  return rrf() ? numbered_line_crc(number, command) : numbered_line(number, command);
}

void LineStreamer::fail(std::string message) {
  if (state_ != StreamState::streaming) return;
  state_ = StreamState::failed;
  failure_ = std::move(message);
}

void LineStreamer::link_lost(std::string_view reason) {
  fail(fmt::format("the link to the board was lost ({}) after {} of {} lines were confirmed",
                   reason, confirmed_lines(), total_lines()));
}

void LineStreamer::hold_for_reconnect() {
  if (state_ != StreamState::streaming) return;
  if (rrf()) {
    // RepRapFirmware runs a line it is sent twice (it checks no line numbers), and a line
    // sent and not answered may have run before the link went: nothing tells which.
    for (const Transmission& t : in_flight_) {
      if (t.number <= confirmed_ || t.number <= 0) continue;
      const auto index = static_cast<std::size_t>(t.number);
      if (repeat_is_harmless(commands_, index)) {
        ++stats_.lines_repeated_after_reconnect;
        continue;
      }
      fail(fmt::format(
          "the link to the board was lost with line {} (`{}`) sent and not answered; "
          "RepRapFirmware runs a line sent twice, so whether it ran is unknown and it was not "
          "sent again: check the board, then continue after line {} or {}; {} of {} lines "
          "confirmed",
          t.number, commands_[index], t.number - 1, t.number, confirmed_lines(), total_lines()));
      return;
    }
  }
  holding_ = true;
  // Whatever was on the wire is gone with the link; what the board took is known from its
  // oks, the rest is sent again.
  in_flight_.clear();
  in_flight_bytes_ = 0;
  poke_due_ = false;
  pokes_unanswered_ = 0;
  error_oks_expected_ = 0;
  stale_resends_expected_ = 0;
  unknown_command_.reset();
  next_ = confirmed_ + 1;
}

void LineStreamer::resume(Seconds now) {
  if (!holding_) return;
  holding_ = false;
  ++stats_.reconnects;
  last_activity_ = now;
}

void LineStreamer::emergency_stop(std::string_view reason) {
  stop_requested_ = true;
  stop_reason_ = reason;
}

bool LineStreamer::window_open(std::size_t line_bytes) const {
  // Bytes first, as Repetier-Host counts its "receive cache": lines the board cannot take
  // yet wait in its serial buffer, and what overflows it is lost.
  if (in_flight_bytes_ + line_bytes > config_.receive_buffer_bytes) return false;
  // With ADVANCED_OK every ok names the last line the board took, so the lines in flight are
  // counted exactly; otherwise each ok retires the oldest transmission.
  if (advanced_ok_) return next_ - 1 - confirmed_ < static_cast<long>(config_.window);
  return in_flight_.size() < config_.window;
}

void LineStreamer::pop_front_transmission() {
  in_flight_bytes_ -= in_flight_.front().bytes;
  in_flight_.pop_front();
}

void LineStreamer::confirm(long number) {
  if (number <= confirmed_) return;
  confirmed_ = std::min(number, high_water_ - 1);
  pokes_unanswered_ = 0;
  if (confirmed_ >= static_cast<long>(commands_.size()) - 1) state_ = StreamState::done;
}

std::string LineStreamer::next_bytes(Seconds now) {
  if (stop_requested_) {
    // Out of band: no number, no checksum, no window. Marlin's EMERGENCY_PARSER acts on
    // it as the bytes arrive, ahead of its full buffer.
    stop_requested_ = false;
    if (state_ == StreamState::streaming || state_ == StreamState::done) {
      state_ = StreamState::stopped;
      failure_ = "emergency stop (M112) sent";
      if (!stop_reason_.empty()) failure_ += ": " + stop_reason_;
    }
    // The leading newline ends a half line on the board (one cut short by a discarded output
    // buffer, or whose newline was corrupted), so the emergency parser sees M112 at a start.
    // RepRapFirmware (after M575 S6) takes no line without its CRC, M112 included.
    const std::string bytes = rrf() ? "\n" + numbered_line_crc(0, "M112") + "\n" : "\nM112\n";
    stats_.bytes_sent += bytes.size();
    return bytes;
  }
  if (state_ != StreamState::streaming || holding_) return {};
  std::string bytes;
  if (poke_due_) {
    poke_due_ = false;
    // The leading newline ends whatever half line the board holds (a line whose newline
    // was corrupted), so the poke is read on its own; Marlin skips empty lines.
    bytes = rrf() ? "\n" + numbered_line_crc(0, "M105") + "\n" : "\nM105\n";
    in_flight_.push_back({-1, bytes.size()});
    in_flight_bytes_ += bytes.size();
    ++stats_.pokes;
  }
  if (poke_in_flight()) {
    stats_.bytes_sent += bytes.size();
    return bytes;  // hold the stream until the board shows it is alive
  }
  const bool was_idle = in_flight_.empty();
  // Only the M110 until the board has answered it: a board that boots as the port opens
  // loses what arrives meanwhile, and repeating an M110 is harmless where a move is not.
  long limit = confirmed_ < 0 ? 1 : static_cast<long>(commands_.size());
  if (paused_) limit = std::min(limit, high_water_);  // resends only
  while (next_ < limit) {
    const std::string line = format_line(next_, commands_[static_cast<std::size_t>(next_)]) + '\n';
    if (!window_open(line.size())) break;
    bytes += line;
    in_flight_.push_back({next_, line.size()});
    in_flight_bytes_ += line.size();
    ++stats_.lines_sent;
    // A repeated M110 before the board answered is the handshake, not a resend.
    if (next_ < high_water_ && confirmed_ >= 0) ++stats_.lines_resent;
    ++next_;
    high_water_ = std::max(high_water_, next_);
  }
  if (was_idle && !bytes.empty()) last_activity_ = now;
  stats_.bytes_sent += bytes.size();
  return bytes;
}

bool LineStreamer::poke_in_flight() const {
  return std::any_of(in_flight_.begin(), in_flight_.end(),
                     [](const Transmission& t) { return t.number < 0; });
}

void LineStreamer::poke_answered() {
  // The board is alive and has answered everything sent before the poke, so transmissions
  // still counted ahead of it lost their ok (or never arrived). Resend from the first line
  // not confirmed; a line the board already has is a duplicate, dropped with an ok. Any
  // earlier poke that went unanswered (garbled, dropped) is settled by this answer too.
  while (poke_in_flight()) pop_front_transmission();
  pokes_unanswered_ = 0;
  error_oks_expected_ = 0;
  stale_resends_expected_ = 0;
  if (confirmed_ + 1 < next_) next_ = confirmed_ + 1;
}

void LineStreamer::on_ok(const MarlinReply& reply) {
  ++stats_.oks;
  if (unknown_command_) {
    const std::string text = std::move(*unknown_command_);
    unknown_command_.reset();
    if (reply.line) on_board_error(text, *reply.line);
    if (state_ != StreamState::streaming) return;
  }
  if (rrf() && reply.temperatures && !poke_in_flight()) {
    // Counting oks, an `ok T:` is a poke's answer: a board busy through two timeouts reads
    // both pokes, and the first answer settled them all. Taken for the line in flight it
    // would confirm a line the board never ran. (Unless that line is an M105 itself.)
    const bool m105_in_flight =
        !in_flight_.empty() && in_flight_.front().number >= 0 &&
        commands_[static_cast<std::size_t>(in_flight_.front().number)].rfind("M105", 0) == 0;
    if (!m105_in_flight) return;
  }
  if (!in_flight_.empty() && (reply.temperatures || in_flight_.front().number < 0) &&
      poke_in_flight()) {
    // The answer to M105 (or, its bytes garbled on the way, some other ok in its place).
    poke_answered();
    return;
  }
  std::optional<Transmission> answered;
  if (!in_flight_.empty()) {
    answered = in_flight_.front();
    pop_front_transmission();
  }
  if (reply.line || reply.buffer_free) advanced_ok_ = true;
  if (advanced_ok_) {
    // Every ok names the board's progress; an ok without N (after a line error) says nothing.
    error_oks_expected_ = 0;
    if (!reply.line) {
      // Marlin answers M105 with "ok T:..." and no N even with ADVANCED_OK (M105 prints its
      // own ok): that is the ok of the M105 at the front. Unconfirmed, it cost a reply
      // timeout, a poke and a second answer.
      if (reply.temperatures && answered && answered->number > 0) {
        const std::string& command = commands_[static_cast<std::size_t>(answered->number)];
        if (command.rfind("M105", 0) == 0 && (command.size() == 4 || command[4] == ' ')) {
          confirm(answered->number);
        }
      }
      return;
    }
    confirm(*reply.line);
    // The board works in order: transmissions of lines up to this one still counted at the
    // front were answered already or lost (a dropped line, a lost ok). Without this they
    // would hold the window shut until a timeout.
    while (!in_flight_.empty() && in_flight_.front().number >= 0 &&
           in_flight_.front().number <= *reply.line) {
      pop_front_transmission();
    }
    return;
  }
  if (error_oks_expected_ > 0) {
    --error_oks_expected_;  // the ok after Error/Resend confirms nothing
    return;
  }
  if (answered && answered->number >= 0) confirm(answered->number);
}

void LineStreamer::on_resend(long number) {
  if (number < 1 || number <= confirmed_ || number > high_water_) {
    // The M110, a line the board already acknowledged, or one never sent (a corrupted or
    // spurious request): the board has it or never asked for it in earnest. A real loss still shows
    // as a missing ok, and the poke after the timeout finds it.
    ++stats_.stale_resends_ignored;
    return;
  }
  if (number == rewind_target_ && stale_resends_expected_ > 0) {
    // Lines already on the wire when we rewound fail their number check one by one and
    // each asks for the same line again: answered already.
    --stale_resends_expected_;
    ++stats_.stale_resends_ignored;
    return;
  }
  ++stats_.resend_requests;
  // Resend from the asked line, keeping the numbers. The board's last line is number-1.
  rewind_target_ = number;
  // Each later line already on the wire will fail its number check and ask again.
  stale_resends_expected_ = static_cast<std::uint64_t>(
      std::count_if(in_flight_.begin(), in_flight_.end(),
                    [number](const Transmission& t) { return t.number > number; }));
  next_ = number;
  confirmed_ = std::min(confirmed_, number - 1);
}

void LineStreamer::on_reply(std::string_view line, Seconds now) {
  if (state_ != StreamState::streaming) return;
  const MarlinReply reply = parse_marlin_reply(line);
  last_activity_ = now;
  switch (reply.kind) {
    case ReplyKind::ok:
      on_ok(reply);
      break;
    case ReplyKind::resend:
      on_resend(*reply.line);
      break;
    case ReplyKind::line_error:
      ++stats_.line_errors;
      ++error_oks_expected_;
      break;
    case ReplyKind::error:
      // Klipper's `!!` is a refused command (its ok follows) unless Klipper shut down
      // (`!! Shutdown ...`, then `!! Printer is not ready` for every command).
      if (reply.halted && (!klipper() || reply.text.find("hutdown") != std::string::npos ||
                           reply.text.find("not ready") != std::string::npos)) {
        fail(fmt::format("the board halted: \"{}\"", reply.text));
        break;
      }
      on_board_error(reply.text);
      break;
    case ReplyKind::echo:
      // Marlin's answer to a command it does not know (a byte changed so that the checksum
      // still passed, `G13X...`): the line did not run, like a refused one.
      // A fragment of a line cut by a corrupted newline is run unnumbered and answered the
      // same way: with ADVANCED_OK the ok after it tells them apart (only a numbered line's
      // names it), so the error waits for that ok.
      // (The simulated board's `echo:Malformed number in "G13X10"` says the same.)
      if (reply.text.rfind("echo:Unknown command", 0) == 0 ||
          reply.text.rfind("echo:Malformed number", 0) == 0) {
        if (advanced_ok_) {
          unknown_command_ = reply.text;
        } else {
          on_board_error(reply.text);
        }
      }
      break;
    case ReplyKind::busy:
      ++stats_.busy_replies;  // the board is working on a long command: the timeout restarts
      break;
    case ReplyKind::start:
      // `start` before the board's first ok is its boot banner (many boards reboot when
      // the port opens, or the banner waited in the pty): whatever was sent before may
      // have been lost in the boot, so the stream begins again. After an ok, the board
      // reset and lost its buffer, planner and position: nothing more may be sent.
      if (stats_.oks == 0) {
        next_ = 0;
        in_flight_.clear();
        in_flight_bytes_ = 0;
        error_oks_expected_ = 0;
        stale_resends_expected_ = 0;
      } else {
        fail(
            fmt::format("the board reset (it printed 'start') after {} of {} lines were "
                        "confirmed; streaming stopped, nothing more was sent",
                        confirmed_lines(), total_lines()));
      }
      break;
    default:
      break;
  }
}

void LineStreamer::on_board_error(std::string_view text, std::optional<long> line) {
  ++stats_.board_errors;
  // The board answers the command it refused with its ok as usual after the error: the line
  // it is about is the oldest one in flight (or the one that ok names).
  if (!line && !in_flight_.empty() && in_flight_.front().number > 0) {
    line = in_flight_.front().number;
  }
  const bool known = line && *line > 0 && *line < static_cast<long>(commands_.size());
  const std::string where =
      known ? fmt::format("line {} (`{}`)", *line, commands_[static_cast<std::size_t>(*line)])
            : fmt::format("after line {}", std::max(0L, confirmed_));
  board_error_messages_.push_back(fmt::format("{}: {}", where, text));
  if (config_.stop_on_board_error) {
    fail(
        fmt::format("the board did not run {} as written: {}; nothing more was sent ({} of {} "
                    "lines confirmed)",
                    where, text, confirmed_lines(), total_lines()));
  }
}

std::string LineStreamer::describe() const {
  return fmt::format(
      "next line {}, confirmed {}, highest sent {}, {} transmissions in flight ({} bytes), "
      "poke {}, {} stale resends expected, {} error oks expected",
      next_, confirmed_, high_water_ - 1, in_flight_.size(), in_flight_bytes_,
      poke_in_flight() ? "in flight" : (poke_due_ ? "due" : "none"), stale_resends_expected_,
      error_oks_expected_);
}

std::optional<Seconds> LineStreamer::deadline() const {
  if (state_ != StreamState::streaming || holding_) return std::nullopt;
  const bool awaiting = !in_flight_.empty() || confirmed_ + 1 < next_;
  if (!awaiting) return std::nullopt;
  // Klipper too is silent while it homes, dwells or waits for the moves.
  if ((rrf() || klipper()) && !in_flight_.empty() && in_flight_.front().number >= 0 &&
      command_waits(commands_[static_cast<std::size_t>(in_flight_.front().number)])) {
    return last_activity_ + std::max(config_.reply_timeout_s, config_.waiting_reply_timeout_s);
  }
  return last_activity_ + config_.reply_timeout_s;
}

void LineStreamer::on_time(Seconds now) {
  const std::optional<Seconds> due = deadline();
  if (!due || now < *due) return;
  ++stats_.timeouts;
  last_activity_ = now;
  if (pokes_unanswered_ >= config_.max_pokes) {
    fail(
        fmt::format("no reply from the board for {:.1f} s after {} pokes with M105; {} of {} "
                    "lines confirmed",
                    config_.reply_timeout_s * (config_.max_pokes + 1), config_.max_pokes,
                    confirmed_lines(), total_lines()));
    return;
  }
  ++pokes_unanswered_;
  poke_due_ = true;
}

}  // namespace trunnion::drivers
