#include "drivers/grbl_streamer.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <charconv>
#include <cmath>

#include "gcode/words.hpp"
#include "io/line_numbers.hpp"

namespace trunnion::drivers {
namespace {

std::optional<long> whole_number(std::string_view text) {
  long value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc{} || end != text.data() + text.size()) return std::nullopt;
  return value;
}

std::vector<std::string_view> split(std::string_view text, char separator) {
  std::vector<std::string_view> parts;
  for (;;) {
    const std::size_t at = text.find(separator);
    parts.push_back(text.substr(0, at));
    if (at == std::string_view::npos) return parts;
    text.remove_prefix(at + 1);
  }
}

}  // namespace

std::string_view grbl_error_meaning(long code) {
  switch (code) {
    case 1:
      return "a word without its letter";
    case 2:
      return "a bad number";
    case 9:
      return "G-code locked out in alarm or jog state";
    case 11:
      return "line too long";
    case 15:
      return "travel exceeded";
    case 20:
      return "unsupported command";
    case 22:
      return "undefined feed rate";
    case 24:
      return "axis command conflict";
    case 25:
      return "a word repeated";
    case 26:
      return "no axis words: an axis this build lacks";
    case 33:
      return "invalid target";
    case 36:
      return "unused words: a letter this build has no axis or use for";
    default:
      return {};
  }
}

GrblReply parse_grbl_reply(std::string_view line) {
  GrblReply reply;
  const std::string_view text = trim_whitespace(line);
  reply.text = std::string(text);
  if (text == "ok") {
    reply.kind = GrblReplyKind::ok;
  } else if (text.rfind("error:", 0) == 0) {
    reply.kind = GrblReplyKind::error;
    reply.code = whole_number(text.substr(6));
  } else if (text.rfind("ALARM:", 0) == 0) {
    reply.kind = GrblReplyKind::alarm;
    reply.code = whole_number(text.substr(6));
  } else if (text.size() >= 2 && text.front() == '<' && text.back() == '>') {
    reply.kind = GrblReplyKind::status;
    const std::vector<std::string_view> fields = split(text.substr(1, text.size() - 2), '|');
    reply.status.state = std::string(fields.front());
    for (std::size_t i = 1; i < fields.size(); ++i) {
      const std::string_view field = fields[i];
      if (field.rfind("MPos:", 0) == 0) {
        for (std::string_view value : split(field.substr(5), ',')) {
          double number = 0.0;
          const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), number);
          if (ec == std::errc{} && end == value.data() + value.size()) {
            reply.status.machine_position.push_back(number);
          }
        }
      } else if (field.rfind("Bf:", 0) == 0) {
        const std::vector<std::string_view> counts = split(field.substr(3), ',');
        reply.status.planner_free = whole_number(counts.front());
        if (counts.size() > 1) reply.status.buffer_free = whole_number(counts[1]);
      } else if (field.rfind("Ln:", 0) == 0) {
        reply.status.line_number = whole_number(field.substr(3));
      }
    }
  } else if (text.rfind("Grbl", 0) == 0) {
    reply.kind = GrblReplyKind::welcome;  // Grbl 1.1h / GrblHAL 1.1f: it (re)started
  } else if (!text.empty() && text.front() == '[') {
    reply.kind = GrblReplyKind::message;
  }
  return reply;
}

GrblStreamer::GrblStreamer(std::vector<std::string> commands, GrblStreamerConfig config)
    : commands_(std::move(commands)),
      config_(config),
      handshake_done_(!config.handshake),
      settings_checked_(config_.settings_needed.empty()) {
  track_positions(std::vector<double>(config_.mpos_axes.size(), 0.0));
  if (commands_.empty() && config_.status_at_end) awaiting_final_status_ = true;
}

void GrblStreamer::all_answered() {
  if (config_.status_at_end) {
    awaiting_final_status_ = true;  // a report asked for from now on says where it stopped
    status_requested_ = false;
    next_status_ = 0.0;
    return;
  }
  state_ = GrblState::done;
}

void GrblStreamer::track_positions(const std::vector<double>& start) {
  std::vector<double> position(config_.mpos_axes.size(), 0.0);
  std::copy_n(start.begin(), std::min(start.size(), position.size()), position.begin());
  positions_.assign(1, position);
  positions_.reserve(commands_.size() + 1);
  bool absolute = true;
  for (const std::string& command : commands_) {
    const gcode::Words words = gcode::parse_words(command);
    if (words.letter == 'G') {
      if (words.code == 90) absolute = true;
      if (words.code == 91) absolute = false;
      if (words.code == 28) std::fill(position.begin(), position.end(), 0.0);
      const bool move = words.code == 0 || words.code == 1;
      if (move || words.code == 92) {
        for (std::size_t k = 0; k < position.size(); ++k) {
          if (!words.has(config_.mpos_axes[k])) continue;
          const double value = words.get(config_.mpos_axes[k], 0.0);
          position[k] = move && !absolute ? position[k] + value : value;
        }
      }
    }
    positions_.push_back(position);
  }
}

bool GrblStreamer::at(std::size_t count, const std::vector<double>& mpos) const {
  // A build with fewer axes than mpos_axes (no extruder axes) reports fewer: those compare.
  const std::vector<double>& expected = positions_[count];
  if (mpos.empty()) return false;
  for (std::size_t k = 0; k < std::min(expected.size(), mpos.size()); ++k) {
    if (std::abs(mpos[k] - expected[k]) > config_.position_tolerance) return false;
  }
  return true;
}

std::string GrblStreamer::line_text(std::size_t index) const {
  const std::string& command = commands_[index];
  if (!config_.number_lines) return command;
  std::string numbered = fmt::format("N{} {}", index + 1, command);
  // grbl's line buffer holds 80 characters with the terminator: no N where it would not fit.
  return numbered.size() + 1 <= 80 ? numbered : command;
}

bool GrblStreamer::drained(const GrblStatus& status) const {
  return status.state == "Idle" && status.buffer_free && empty_buffer_free_ &&
         *status.buffer_free >= *empty_buffer_free_;
}

void GrblStreamer::hold_for_reconnect() {
  if (state_ != GrblState::streaming) return;
  holding_ = true;
  realtime_.clear();
  status_requested_ = false;
}

void GrblStreamer::reconnected(Seconds now) {
  if (state_ != GrblState::streaming || !holding_) return;
  holding_ = false;
  recovering_ = true;
  recovery_floor_ = acknowledged_;
  recovery_fragment_reports_ = 0;
  ++reconnects_;
  status_requested_ = false;
  next_status_ = now;
  last_reply_ = now;
}

// `executed` lines have run, in order: the unanswered ones before it ran with their answers
// lost; those after it never reached grbl and go again.
void GrblStreamer::settle(std::size_t executed) {
  while (!in_flight_.empty() && in_flight_.front() < executed) {
    in_flight_bytes_ -= line_text(in_flight_.front()).size() + 1;
    in_flight_.pop_front();
    ++acknowledged_;
    ++answers_lost_;
  }
  if (recovering_ && !in_flight_.empty()) {  // after a reconnect: never received
    lines_resent_ += next_ - executed;
    in_flight_.clear();
    in_flight_bytes_ = 0;
    next_ = executed;
  }
  if (acknowledged_ == commands_.size() && !awaiting_final_status_) all_answered();
}

void GrblStreamer::on_status(const GrblReply& reply) {
  const GrblStatus& status = reply.status;
  status_ = status;
  status_requested_ = false;
  if (awaiting_final_status_ && in_flight_.empty() && next_ == commands_.size()) {
    const std::string& s = status.state;
    const bool moving = s == "Run" || s == "Jog" || s == "Home" || s.rfind("Hold", 0) == 0;
    if (!moving) state_ = GrblState::done;
    return;
  }
  if (status.buffer_free && status.state == "Idle" &&
      (!empty_buffer_free_ || *status.buffer_free > *empty_buffer_free_) && in_flight_.empty()) {
    empty_buffer_free_ = status.buffer_free;
  }
  if (!positions_from_status_ && next_ == 0 && status.machine_position.size() >= 1) {
    // Where the axes start: the G-code says where each line leaves them from there.
    positions_from_status_ = true;
    track_positions(status.machine_position);
  }
  if (config_.number_lines && status.line_number && *status.line_number >= 1) {
    // The block running came from line Ln: it and every line before it reached grbl.
    const std::size_t line = static_cast<std::size_t>(*status.line_number);
    if (recovering_ && line <= next_) recovery_floor_ = std::max(recovery_floor_, line);
  }
  if (recovering_) {
    if (status.state.rfind("Alarm", 0) == 0) {
      fail(fmt::format("grbl is in alarm ('{}') after the reconnect; {} of {} lines acknowledged",
                       reply.text, acknowledged_, commands_.size()));
      return;
    }
    if (status.state != "Idle") return;  // still running what it received
    if (!drained(status)) {
      // Idle with bytes in the buffer: a line cut by the disconnect, waiting for a newline
      // that would run its first half. Nothing safe can follow it.
      if (++recovery_fragment_reports_ >= 3) {
        fail(fmt::format(
            "after the reconnect grbl holds {} bytes of a line cut by the "
            "disconnect; {} of {} lines acknowledged; reset it (Ctrl-X) and resume "
            "by hand",
            *empty_buffer_free_ - status.buffer_free.value_or(0), acknowledged_, commands_.size()));
      }
      return;
    }
    // All it received has run: the lines it ran are a prefix of those sent; MPos says which.
    std::vector<std::size_t> candidates;
    for (std::size_t k = std::max(acknowledged_, recovery_floor_); k <= next_; ++k) {
      if (at(k, status.machine_position)) candidates.push_back(k);
    }
    if (candidates.empty()) {
      fail(
          fmt::format("after the reconnect grbl stands at '{}', where none of lines {} to {} "
                      "leaves the axes: a line was lost or changed on the way; {} of {} lines "
                      "acknowledged",
                      reply.text, acknowledged_ + 1, next_, acknowledged_, commands_.size()));
      return;
    }
    if (candidates.size() > 1) {
      fail(fmt::format(
          "after the reconnect grbl cannot be told to have run lines {} to {} or "
          "not: they leave the axes where they were; {} of {} lines acknowledged",
          candidates.front() + 1, candidates.back(), candidates.front(), commands_.size()));
      return;
    }
    settle(candidates.front());
    recovering_ = false;
    return;
  }
}

void GrblStreamer::answered(bool refused, const GrblReply& reply, Seconds now) {
  const std::size_t index = in_flight_.front();
  last_answer_ = now;
  if (refused) {
    if (!error_line_) {
      error_line_ = index;
      error_text_ = reply.text;
      line_errors_.push_back(fmt::format("line {}: {}", index + 1, reply.text));
      refused_lines_.push_back(index);
    } else {
      refused_lines_.push_back(index);
      ++refused_by_lock_;
      line_errors_.push_back(
          fmt::format("line {}: {} (refused by the error lock)", index + 1, reply.text));
    }
  }
  in_flight_bytes_ -= line_text(index).size() + 1;
  in_flight_.pop_front();
  ++acknowledged_;
  if (error_line_ && in_flight_.empty()) {
    const std::size_t line = *error_line_;
    const std::string_view meaning = grbl_error_meaning(reply.code.value_or(-1));
    fail(fmt::format(
        "grbl refused line {} ('{}'): {}{}{}{}; it refuses every later G-code line the same way "
        "until '$X' (its error lock), so nothing more was sent{}; {} of {} lines answered; fix "
        "the line, unlock with '$X' and resume from line {}",
        line + 1, commands_[line], error_text_, meaning.empty() ? "" : " (", meaning,
        meaning.empty() ? "" : ")",
        refused_by_lock_
            ? fmt::format(" and the {} line(s) it already had were refused", refused_by_lock_)
            : std::string(),
        acknowledged_, commands_.size(), line + 1));
    return;
  }
  if (acknowledged_ == commands_.size() && !error_line_) all_answered();
}

void GrblStreamer::on_settings_reply(const GrblReply& reply) {
  if (reply.kind == GrblReplyKind::error) {
    fail(fmt::format("grbl answered '$$' (its settings) with {}", reply.text));
    return;
  }
  if (reply.kind != GrblReplyKind::ok) {
    // `$110=6000.000`
    const std::size_t equals = reply.text.find('=');
    if (reply.text.rfind('$', 0) != 0 || equals == std::string::npos) return;
    const std::optional<long> number =
        whole_number(std::string_view(reply.text).substr(1, equals - 1));
    double value = 0.0;
    const std::string_view digits = std::string_view(reply.text).substr(equals + 1);
    const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (number && ec == std::errc{}) settings_.emplace_back(static_cast<int>(*number), value);
    return;
  }
  std::vector<std::string> problems;
  for (const GrblSettingNeed& need : config_.settings_needed) {
    const auto found = std::find_if(settings_.begin(), settings_.end(),
                                    [&](const auto& s) { return s.first == need.number; });
    if (found == settings_.end()) {
      problems.push_back(fmt::format("${} ({}) is missing: does the build have this axis?",
                                     need.number, need.what));
    } else if (found->second < need.minimum * (1.0 - 1e-9)) {
      problems.push_back(fmt::format("${}={:.3f} is below {:.3f}: {}; set ${}={:.3f}", need.number,
                                     found->second, need.minimum, need.what, need.number,
                                     need.minimum));
    }
  }
  if (!problems.empty()) {
    std::string message =
        fmt::format("grbl's settings are too low for this profile ({}):", problems.size());
    for (const std::string& problem : problems) message += "\n  " + problem;
    fail(message);
    return;
  }
  settings_checked_ = true;
  if (commands_.empty()) state_ = GrblState::done;  // only the check was asked for
}

Seconds GrblStreamer::dwell_in_flight() const {
  Seconds total = 0.0;
  for (std::size_t index : in_flight_) {
    const gcode::Words words = gcode::parse_words(commands_[index]);
    if (words.letter == 'G' && words.code == 4) total += std::max(0.0, words.get('P', 0.0));
  }
  return total;
}

void GrblStreamer::fail(std::string message) {
  if (state_ != GrblState::streaming) return;
  state_ = GrblState::failed;
  failure_ = std::move(message);
}

void GrblStreamer::reset() {
  realtime_ += '\x18';
  reset_sent_ = true;
}

void GrblStreamer::emergency_stop(std::string_view reason) {
  if (state_ != GrblState::streaming) return;
  realtime_ += '\x18';
  reset_sent_ = true;
  fail(fmt::format("emergency stop (Ctrl-X) sent{}{}; {} of {} lines acknowledged",
                   reason.empty() ? "" : ": ", reason, acknowledged_, commands_.size()));
}

void GrblStreamer::link_lost(std::string_view reason) {
  fail(fmt::format("the link to grbl was lost ({}) after {} of {} lines", reason, acknowledged_,
                   commands_.size()));
}

void GrblStreamer::on_reply(std::string_view line, Seconds now) {
  if (state_ != GrblState::streaming) return;
  const GrblReply reply = parse_grbl_reply(line);
  last_reply_ = now;
  if (!handshake_done_) {
    if (reply.kind == GrblReplyKind::status) {
      on_status(reply);
      if (reply.status.state.rfind("Alarm", 0) == 0) {
        fail(fmt::format("grbl is in alarm ('{}') before streaming; unlock it ($X) first",
                         reply.text));
      } else {
        handshake_done_ = true;
      }
    } else if (reply.kind == GrblReplyKind::welcome) {
      status_requested_ = false;  // it (re)booted and may have lost the `?`: ask again
    } else if (reply.kind == GrblReplyKind::alarm) {
      fail(fmt::format("grbl raised {} before streaming; unlock it ($X) first", reply.text));
    }
    return;
  }
  if (!settings_checked_ && settings_requested_ &&
      (reply.kind != GrblReplyKind::status && reply.kind != GrblReplyKind::welcome &&
       reply.kind != GrblReplyKind::alarm)) {
    on_settings_reply(reply);
    return;
  }
  if (recovering_ && (reply.kind == GrblReplyKind::ok || reply.kind == GrblReplyKind::error)) {
    // An answer to a line grbl still had in its buffer at the reconnect; which line is not
    // known yet (earlier answers were lost), so it waits for the Idle report.
    if (reply.kind == GrblReplyKind::error) {
      line_errors_.push_back(fmt::format("a line sent before the link was lost: {}", reply.text));
    }
    return;
  }
  switch (reply.kind) {
    case GrblReplyKind::ok:
    case GrblReplyKind::error:
      // A status read alone: answers still coming for lines another stream sent (a host
      // that died, a link reopened) are not this stream's.
      if (commands_.empty()) break;
      // grbl answers every line, in order: the oldest line in flight leaves its buffer.
      if (in_flight_.empty()) {
        fail(fmt::format("grbl answered '{}' with no line in flight", reply.text));
        return;
      }
      answered(reply.kind == GrblReplyKind::error, reply, now);
      break;
    case GrblReplyKind::alarm:
      fail(fmt::format("grbl raised {} after {} of {} lines; it is locked until unlocked ($X)",
                       reply.text, acknowledged_, commands_.size()));
      break;
    case GrblReplyKind::status:
      on_status(reply);
      break;
    case GrblReplyKind::welcome:
      if (commands_.empty() && !reset_sent_) {
        status_requested_ = false;  // booted before the one report asked for: ask again
        next_status_ = now;
        break;
      }
      // The banner means grbl restarted and lost its buffer; after our own Ctrl-X it is
      // the expected answer.
      fail(reset_sent_ ? fmt::format("reset (Ctrl-X) sent after {} of {} lines", acknowledged_,
                                     commands_.size())
                       : fmt::format("grbl restarted ('{}') after {} of {} lines; streaming "
                                     "stopped",
                                     reply.text, acknowledged_, commands_.size()));
      break;
    default:
      break;
  }
}

std::string GrblStreamer::next_bytes(Seconds now) {
  std::string bytes;
  bytes.swap(realtime_);
  if (state_ != GrblState::streaming || reset_sent_ || holding_) return bytes;
  if (!handshake_done_) {
    if (!status_requested_) {
      bytes += '?';
      status_requested_ = true;
      next_status_ = now + config_.status_interval_s;
      last_reply_ = now;
    }
    return bytes;
  }
  if (!status_requested_ && now >= next_status_) {
    bytes += '?';  // realtime: answered between lines, needs no buffer room
    status_requested_ = true;
    next_status_ = now + config_.status_interval_s;
  }
  // No line until it is known what grbl ran, nor after an error (grblHAL's error lock).
  if (recovering_ || error_line_) return bytes;
  if (!settings_checked_) {
    if (!settings_requested_) {
      bytes += "$$\n";
      settings_requested_ = true;
      last_reply_ = now;
    }
    return bytes;
  }
  while (next_ < commands_.size()) {
    const std::string line = line_text(next_);
    const std::size_t length = line.size() + 1;
    if (in_flight_bytes_ + length > config_.receive_buffer_bytes) {
      if (in_flight_.empty()) {
        fail(fmt::format("line {} has {} characters; grbl's buffer takes {}", next_ + 1, length,
                         config_.receive_buffer_bytes));
      }
      break;
    }
    if (in_flight_.empty()) {  // the timeouts count from the first line out
      last_reply_ = now;
      last_answer_ = now;
    }
    bytes += line;
    bytes += '\n';
    in_flight_.push_back(next_);
    in_flight_bytes_ += length;
    ++next_;
  }
  return bytes;
}

std::optional<Seconds> GrblStreamer::deadline() const {
  if (state_ != GrblState::streaming || holding_) return std::nullopt;
  // No polls after a reset nor during the handshake: only the reply timeout.
  if (reset_sent_ || !handshake_done_) return last_reply_ + config_.reply_timeout_s;
  const Seconds poll = status_requested_ ? last_reply_ + config_.reply_timeout_s : next_status_;
  if (in_flight_.empty()) return poll;
  const Seconds reply = last_reply_ + config_.reply_timeout_s;
  if (recovering_ || !status_ || status_->state != "Idle") return std::min(poll, reply);
  return std::min({poll, reply, idle_answer_deadline()});
}

Seconds GrblStreamer::idle_answer_deadline() const {
  return last_answer_ + config_.reply_timeout_s + dwell_in_flight();
}

void GrblStreamer::on_time(Seconds now) {
  if (state_ != GrblState::streaming || holding_) return;
  const bool awaiting = !in_flight_.empty() || status_requested_ || reset_sent_;
  if (awaiting && now >= last_reply_ + config_.reply_timeout_s) {
    fail(
        fmt::format("no reply from grbl for {:.1f} s (status polls unanswered); {} of {} lines "
                    "acknowledged",
                    config_.reply_timeout_s, acknowledged_, commands_.size()));
    return;
  }
  // Idle, yet lines unanswered past their dwell and the timeout. A report alone says only
  // that grbl took a line (it may report before it answers); this long after, with its buffer
  // empty, every line sent taken (Ln:) and the axes where the last leaves them, the answers
  // were lost. Anything else: a line never arrived, or grbl stopped answering.
  if (in_flight_.empty() || recovering_ || !status_ || status_->state != "Idle" ||
      now < idle_answer_deadline()) {
    return;
  }
  const bool took_all =
      !config_.number_lines ||
      (status_->line_number && static_cast<std::size_t>(*status_->line_number) == next_);
  if (drained(*status_) && took_all) {
    if (!at(next_, status_->machine_position)) {
      fail(fmt::format(
          "grbl is idle at MPos {}, not where line {} leaves the axes, with lines {} "
          "to {} unanswered: a line was lost or changed on the way; streaming "
          "stopped",
          fmt::join(status_->machine_position, ","), next_, in_flight_.front() + 1, next_));
      return;
    }
    last_answer_ = now;
    settle(next_);
    return;
  }
  if (drained(*status_) && config_.number_lines && status_->line_number &&
      static_cast<std::size_t>(*status_->line_number) < next_) {
    fail(
        fmt::format("grbl is idle with its buffer empty, having taken lines up to {} of the {} "
                    "sent, with lines {} to {} unanswered: a line was lost or changed on the "
                    "way; streaming stopped",
                    *status_->line_number, next_, in_flight_.front() + 1, next_));
    return;
  }
  fail(fmt::format(
      "line {} unanswered for {:.1f} s while grbl reports '{}': its answer was "
      "lost or the line never arrived; {} of {} lines acknowledged",
      in_flight_.front() + 1, now - last_answer_, status_->state, acknowledged_, commands_.size()));
}

}  // namespace trunnion::drivers
