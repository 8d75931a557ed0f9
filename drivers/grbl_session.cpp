#include "drivers/grbl_session.hpp"

#include <boost/asio/error.hpp>

namespace trunnion::drivers {

GrblSession::GrblSession(hal::ByteStream& stream, hal::Clock& clock, GrblStreamer& streamer)
    : stream_(stream), clock_(clock), streamer_(streamer) {}

GrblSession::~GrblSession() {
  *alive_ = false;
  if (timer_) clock_.cancel(*timer_);
}

void GrblSession::start(std::function<void()> finished, std::function<void()> progress) {
  on_finished_ = std::move(finished);
  on_progress_ = std::move(progress);
  read();
  pump();
}

void GrblSession::pause() {
  streamer_.feed_hold();
  pump();
}

void GrblSession::unpause() {
  streamer_.resume();
  pump();
}

void GrblSession::reset() {
  streamer_.reset();
  pump();
}

void GrblSession::emergency_stop(std::string_view reason) {
  streamer_.emergency_stop(reason);
  // What the kernel still holds for the wire would reach the board first; the reset makes
  // it moot anyway, so it is dropped and the Ctrl-X goes next.
  stream_.discard_output();
  pump();
}

void GrblSession::read() {
  std::weak_ptr<bool> alive = alive_;
  stream_.async_read_some(
      buffer_, [this, alive](const boost::system::error_code& ec, std::size_t n) {
        if (alive.expired()) return;
        if (ec) {
          if (ec != boost::asio::error::operation_aborted) {
            streamer_.link_lost(hal::is_disconnect(ec) ? "the board's end closed" : ec.message());
          }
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
        if (on_progress_ && streamer_.acknowledged_lines() != last_acknowledged_) {
          last_acknowledged_ = streamer_.acknowledged_lines();
          on_progress_();
        }
        pump();
        if (streamer_.state() == GrblState::streaming || write_busy_) read();
      });
}

void GrblSession::pump() {
  if (!write_busy_ && !finished_) {
    writing_ = streamer_.next_bytes(clock_.now());
    if (!writing_.empty()) {
      if (trace_) trace_('>', clock_.now(), writing_);
      write_busy_ = true;
      std::weak_ptr<bool> alive = alive_;
      stream_.async_write(
          std::span(reinterpret_cast<const std::uint8_t*>(writing_.data()), writing_.size()),
          [this, alive](const boost::system::error_code& ec, std::size_t) {
            if (alive.expired()) return;
            write_busy_ = false;
            if (ec && ec != boost::asio::error::operation_aborted) {
              streamer_.link_lost(hal::is_disconnect(ec) ? "the board's end closed" : ec.message());
            }
            pump();
          });
    }
  }
  schedule();
  check_finished();
}

void GrblSession::schedule() {
  std::optional<hal::Seconds> due = streamer_.deadline();
  // A status poll due while a write is under way waits for it (its completion pumps):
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
    streamer_.on_time(clock_.now());
    pump();
  });
}

void GrblSession::check_finished() {
  if (finished_ || write_busy_ || streamer_.state() == GrblState::streaming) return;
  finished_ = true;
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_.reset();
  if (on_finished_) on_finished_();
}

}  // namespace trunnion::drivers
