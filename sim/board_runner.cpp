#include "sim/board_runner.hpp"

#include <boost/asio/error.hpp>

namespace trunnion::sim {

BoardRunner::BoardRunner(SimulatedBoard& board, hal::ByteStream& stream, hal::Clock& clock)
    : board_(board), stream_(&stream), clock_(clock) {}

BoardRunner::~BoardRunner() {
  *alive_ = false;
  if (timer_) clock_.cancel(*timer_);
}

void BoardRunner::start() {
  read();
  flush();
  schedule();
}

void BoardRunner::attach(hal::ByteStream& stream) {
  stream_ = &stream;
  write_busy_ = false;
  writing_.clear();
  start();
}

void BoardRunner::read() {
  std::weak_ptr<bool> alive = alive_;
  hal::ByteStream* stream = stream_;
  stream->async_read_some(
      buffer_, [this, alive, stream](const boost::system::error_code& ec, std::size_t n) {
        if (alive.expired() || stream != stream_) return;
        if (ec) return;  // closed or gone: a real board just waits for the next host
        board_.receive(std::string_view(reinterpret_cast<const char*>(buffer_.data()), n),
                       clock_.now());
        flush();
        schedule();
        read();
      });
}

void BoardRunner::flush() {
  waiting_ += board_.take_output();
  if (board_.wants_disconnect()) {
    // The disconnect fault: the link goes away with whatever was still to be said. Once:
    // later flushes (the board keeps running) must not close a reconnected link again.
    waiting_.clear();
    board_.acknowledge_disconnect();
    stream_->close();
    if (disconnected_) disconnected_();
    return;
  }
  if (!stream_->is_open()) {
    // Nobody listens: what the board says meanwhile is lost, as on a real unplugged link
    // (it must not reach the next host as a stale answer).
    waiting_.clear();
    return;
  }
  if (write_busy_ || waiting_.empty()) return;
  writing_.swap(waiting_);
  waiting_.clear();
  write_busy_ = true;
  std::weak_ptr<bool> alive = alive_;
  hal::ByteStream* stream = stream_;
  stream->async_write(
      std::span(reinterpret_cast<const std::uint8_t*>(writing_.data()), writing_.size()),
      [this, alive, stream](const boost::system::error_code&, std::size_t) {
        if (alive.expired() || stream != stream_) return;
        write_busy_ = false;
        writing_.clear();
        flush();
      });
}

void BoardRunner::schedule() {
  const std::optional<Seconds> next = board_.next_event();
  if (next == timer_at_) return;
  if (timer_) clock_.cancel(*timer_);
  timer_.reset();
  timer_at_ = next;
  if (!next) return;
  timer_ = clock_.call_at(*next, [this] {
    timer_.reset();
    timer_at_.reset();
    step();
  });
}

void BoardRunner::step() {
  board_.advance(clock_.now());
  flush();
  schedule();
}

}  // namespace trunnion::sim
