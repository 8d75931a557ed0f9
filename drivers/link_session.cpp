#include "drivers/link_session.hpp"

#include <boost/asio/error.hpp>

namespace trunnion::drivers {

LinkSession::LinkSession(hal::ByteStream& stream, hal::Clock& clock)
    : stream_(&stream), clock_(clock) {}

LinkSession::~LinkSession() {
  *alive_ = false;
  if (timer_) clock_.cancel(*timer_);
  if (retry_timer_) clock_.cancel(*retry_timer_);
}

void LinkSession::reconnect_with(std::function<hal::ByteStream*()> reopen, hal::Seconds retry_s,
                                 hal::Seconds give_up_s) {
  reopen_ = std::move(reopen);
  retry_s_ = retry_s;
  give_up_s_ = give_up_s;
}

void LinkSession::link_failed(const boost::system::error_code& ec) {
  if (ec == boost::asio::error::operation_aborted || holding()) return;
  const std::string reason = hal::is_disconnect(ec) ? "the board's end closed" : ec.message();
  if (!reopen_ || !hal::is_disconnect(ec) || !streaming()) {
    link_lost(reason);
    return;
  }
  // Hold: the board may come back (a USB replug, trunnion-simboard's new pty).
  hold_for_reconnect();
  stream_->close();
  write_busy_ = false;
  if (!streaming()) return;  // the protocol cannot continue safely on a new link
  held_since_ = clock_.now();
  retry_timer_ = clock_.call_at(clock_.now() + retry_s_, [this] {
    retry_timer_.reset();
    retry_reconnect();
  });
}

void LinkSession::retry_reconnect() {
  if (hal::ByteStream* reopened = reopen_()) {
    stream_ = reopened;
    partial_line_.clear();
    held_since_.reset();
    resume(clock_.now());
    read();
    pump();
    return;
  }
  if (clock_.now() - *held_since_ >= give_up_s_) {
    link_lost("not back after " + std::to_string(static_cast<int>(give_up_s_)) + " s");
    check_finished();
    return;
  }
  retry_timer_ = clock_.call_at(clock_.now() + retry_s_, [this] {
    retry_timer_.reset();
    retry_reconnect();
  });
}

void LinkSession::start(std::function<void()> finished, std::function<void()> progress) {
  on_finished_ = std::move(finished);
  on_progress_ = std::move(progress);
  read();
  pump();
}

void LinkSession::read() {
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
              on_reply(partial_line_, now);
            }
            partial_line_.clear();
          } else if (partial_line_.size() < 4096) {  // a babbling board cannot exhaust memory
            partial_line_.push_back(c);
          }
        }
        if (on_progress_ && confirmed() != last_confirmed_) {
          last_confirmed_ = confirmed();
          on_progress_();
        }
        pump();
        if (streaming() || write_busy_) read();
      });
}

void LinkSession::pump() {
  if (!write_busy_ && !finished_) {
    writing_ = next_bytes(clock_.now());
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

void LinkSession::schedule() {
  std::optional<hal::Seconds> due = deadline();
  // A deadline already due while a write is under way waits for it (its completion pumps):
  // a timer in the past would fire again and again at the same instant.
  if (due && write_busy_ && *due <= clock_.now()) due.reset();
  if (due == timer_at_) return;
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_ = due;
  if (!due) return;
  timer_ = clock_.call_at(*due, [this] {
    timer_.reset();
    timer_at_.reset();
    on_time(clock_.now());
    pump();
  });
}

void LinkSession::check_finished() {
  if (finished_ || write_busy_ || streaming()) return;
  finished_ = true;
  if (retry_timer_) clock_.cancel(*retry_timer_);
  retry_timer_.reset();
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_.reset();
  if (on_finished_) on_finished_();
}

}  // namespace trunnion::drivers
