#include "drivers/stream_session.hpp"

#include <boost/asio/error.hpp>

namespace trunnion::drivers {

StreamSession::StreamSession(hal::ByteStream& stream, hal::Clock& clock, LineStreamer& streamer)
    : stream_(&stream), clock_(clock), streamer_(streamer) {}

StreamSession::~StreamSession() {
  *alive_ = false;
  if (timer_) clock_.cancel(*timer_);
  if (retry_timer_) clock_.cancel(*retry_timer_);
}

void StreamSession::reconnect_with(std::function<hal::ByteStream*()> reopen, hal::Seconds retry_s,
                                   hal::Seconds give_up_s) {
  reopen_ = std::move(reopen);
  retry_s_ = retry_s;
  give_up_s_ = give_up_s;
}

void StreamSession::link_failed(const boost::system::error_code& ec) {
  if (ec == boost::asio::error::operation_aborted || streamer_.holding()) return;
  const std::string reason = hal::is_disconnect(ec) ? "the board's end closed" : ec.message();
  if (!reopen_ || !hal::is_disconnect(ec) || streamer_.state() != StreamState::streaming) {
    streamer_.link_lost(reason);
    return;
  }
  // Hold: the board may come back (a USB replug, trunnion-simboard's new pty).
  streamer_.hold_for_reconnect();
  stream_->close();
  write_busy_ = false;
  held_since_ = clock_.now();
  retry_timer_ = clock_.call_at(clock_.now() + retry_s_, [this] {
    retry_timer_.reset();
    retry_reconnect();
  });
}

void StreamSession::retry_reconnect() {
  if (hal::ByteStream* reopened = reopen_()) {
    stream_ = reopened;
    partial_line_.clear();
    held_since_.reset();
    streamer_.resume(clock_.now());
    read();
    pump();
    return;
  }
  if (clock_.now() - *held_since_ >= give_up_s_) {
    streamer_.link_lost("not back after " + std::to_string(static_cast<int>(give_up_s_)) + " s");
    check_finished();
    return;
  }
  retry_timer_ = clock_.call_at(clock_.now() + retry_s_, [this] {
    retry_timer_.reset();
    retry_reconnect();
  });
}

void StreamSession::start(std::function<void()> finished, std::function<void()> progress) {
  on_finished_ = std::move(finished);
  on_progress_ = std::move(progress);
  read();
  pump();
}

void StreamSession::emergency_stop(std::string_view reason) {
  streamer_.emergency_stop(reason);
  // What the kernel still holds for the wire would go first: at 115200 baud a full window
  // (255 bytes) is 22 ms. Dropped instead; the M112's leading newline ends the cut line.
  stream_->discard_output();
  pump();
}

void StreamSession::pause() {
  streamer_.pause();
}

void StreamSession::unpause() {
  streamer_.unpause();
  pump();
}

void StreamSession::read() {
  std::weak_ptr<bool> alive = alive_;
  hal::ByteStream* stream = stream_;
  stream->async_read_some(
      buffer_, [this, alive, stream](const boost::system::error_code& ec, std::size_t n) {
        if (alive.expired() || stream != stream_) return;  // replaced after a reconnect
        if (ec) {
          link_failed(ec);
          check_finished();
          return;
        }
        const hal::Seconds now = clock_.now();
        for (std::size_t i = 0; i < n; ++i) {
          const char c = static_cast<char>(buffer_[i]);
          if (c == '\n' || c == '\r') {
            if (!partial_line_.empty()) {
              if (trace_) trace_('<', now, partial_line_);
              streamer_.on_reply(partial_line_, now);
            }
            partial_line_.clear();
          } else if (partial_line_.size() < 4096) {  // a babbling board cannot exhaust memory
            partial_line_.push_back(c);
          }
        }
        if (on_progress_ && streamer_.confirmed_lines() != last_confirmed_) {
          last_confirmed_ = streamer_.confirmed_lines();
          on_progress_();
        }
        pump();
        if (streamer_.state() == StreamState::streaming || write_busy_) read();
      });
}

void StreamSession::pump() {
  if (!write_busy_ && !finished_) {
    writing_ = streamer_.next_bytes(clock_.now());
    if (!writing_.empty()) {
      if (trace_) trace_('>', clock_.now(), writing_);
      write_busy_ = true;
      std::weak_ptr<bool> alive = alive_;
      hal::ByteStream* stream = stream_;
      stream->async_write(
          std::span(reinterpret_cast<const std::uint8_t*>(writing_.data()), writing_.size()),
          [this, alive, stream](const boost::system::error_code& ec, std::size_t) {
            if (alive.expired() || stream != stream_) return;
            write_busy_ = false;
            if (ec) link_failed(ec);
            pump();
          });
    }
  }
  schedule();
  check_finished();
}

void StreamSession::schedule() {
  const std::optional<hal::Seconds> due = streamer_.deadline();
  if (due == timer_at_) return;
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_ = due;
  if (!due) return;
  timer_ = clock_.call_at(*due, [this] {
    timer_.reset();
    timer_at_.reset();
    streamer_.on_time(clock_.now());
    pump();
  });
}

void StreamSession::check_finished() {
  if (finished_ || write_busy_ || streamer_.state() == StreamState::streaming) return;
  finished_ = true;
  if (retry_timer_) clock_.cancel(*retry_timer_);
  retry_timer_.reset();
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_.reset();
  if (on_finished_) on_finished_();
}

}  // namespace trunnion::drivers
