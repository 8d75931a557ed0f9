#include "drivers/grbl_streamer.hpp"

#include <fmt/format.h>

#include <charconv>

#include "machine_profiles/line_numbers.hpp"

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
    : commands_(std::move(commands)), config_(config), handshake_done_(!config.handshake) {}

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
      status_ = reply.status;
      status_requested_ = false;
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
  switch (reply.kind) {
    case GrblReplyKind::ok:
    case GrblReplyKind::error:
      // grbl answers every line, in order: the oldest line in flight leaves its buffer.
      if (in_flight_.empty()) {
        fail(fmt::format("grbl answered '{}' with no line in flight", reply.text));
        return;
      }
      if (reply.kind == GrblReplyKind::error) {
        line_errors_.push_back(fmt::format("line {}: {}", in_flight_.front() + 1, reply.text));
      }
      in_flight_bytes_ -= commands_[in_flight_.front()].size() + 1;
      in_flight_.pop_front();
      ++acknowledged_;
      if (acknowledged_ == commands_.size()) state_ = GrblState::done;
      break;
    case GrblReplyKind::alarm:
      fail(fmt::format("grbl raised {} after {} of {} lines; it is locked until unlocked ($X)",
                       reply.text, acknowledged_, commands_.size()));
      break;
    case GrblReplyKind::status:
      status_ = reply.status;
      status_requested_ = false;
      break;
    case GrblReplyKind::welcome:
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
  if (state_ != GrblState::streaming || reset_sent_) return bytes;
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
  while (next_ < commands_.size()) {
    const std::size_t length = commands_[next_].size() + 1;
    if (in_flight_bytes_ + length > config_.receive_buffer_bytes) {
      if (in_flight_.empty()) {
        fail(fmt::format("line {} has {} characters; grbl's buffer takes {}", next_ + 1, length,
                         config_.receive_buffer_bytes));
      }
      break;
    }
    if (in_flight_.empty()) last_reply_ = now;  // the timeout counts from the first line out
    bytes += commands_[next_];
    bytes += '\n';
    in_flight_.push_back(next_);
    in_flight_bytes_ += length;
    ++next_;
  }
  return bytes;
}

std::optional<Seconds> GrblStreamer::deadline() const {
  if (state_ != GrblState::streaming) return std::nullopt;
  // No polls after a reset nor during the handshake: only the reply timeout.
  if (reset_sent_ || !handshake_done_) return last_reply_ + config_.reply_timeout_s;
  const Seconds poll = status_requested_ ? last_reply_ + config_.reply_timeout_s : next_status_;
  if (in_flight_.empty()) return poll;
  return std::min(poll, last_reply_ + config_.reply_timeout_s);
}

void GrblStreamer::on_time(Seconds now) {
  if (state_ != GrblState::streaming) return;
  const bool awaiting = !in_flight_.empty() || status_requested_ || reset_sent_;
  if (awaiting && now >= last_reply_ + config_.reply_timeout_s) {
    fail(
        fmt::format("no reply from grbl for {:.1f} s (status polls unanswered); {} of {} lines "
                    "acknowledged",
                    config_.reply_timeout_s, acknowledged_, commands_.size()));
  }
}

}  // namespace trunnion::drivers
