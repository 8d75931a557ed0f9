#include "host/board_port.hpp"

#include <boost/asio/error.hpp>
#include <boost/asio/post.hpp>

namespace trunnion::host {

BoardPort::BoardPort(hal::ByteStream& link) : link_(link) {}

BoardPort::~BoardPort() {
  *alive_ = false;
}

void BoardPort::start(std::function<void(std::string_view)> monitor, std::function<void()> lost) {
  monitor_ = std::move(monitor);
  lost_ = std::move(lost);
  read_link();
}

void BoardPort::attach() {
  attached_ = true;
  unread_.clear();
}

void BoardPort::detach() {
  attached_ = false;
  unread_.clear();
  read_handler_ = nullptr;
  pending_read_ = {};
  // Writes of the session are all complete (a session finishes only then); drop any left.
  std::erase_if(writes_, [](const Write& w) { return static_cast<bool>(w.handler); });
}

void BoardPort::shut_down() {
  monitor_ = nullptr;
  lost_ = nullptr;
  detach();
  close();
}

void BoardPort::emergency_stop(std::string bytes) {
  writes_.push_front(Write{std::move(bytes), nullptr});
  write_next();
}

void BoardPort::read_link() {
  std::weak_ptr<bool> alive = alive_;
  link_.async_read_some(buffer_, [this, alive](const boost::system::error_code& ec, std::size_t n) {
    if (alive.expired()) return;
    if (ec) {
      open_ = false;
      if (read_handler_) {
        auto handler = std::move(read_handler_);
        read_handler_ = nullptr;
        handler(ec, 0);
      }
      if (lost_) {
        auto lost = std::move(lost_);
        lost_ = nullptr;
        lost();
      }
      return;
    }
    for (std::size_t i = 0; i < n; ++i) {
      const char c = static_cast<char>(buffer_[i]);
      if (c == '\n' || c == '\r') {
        if (!partial_line_.empty() && monitor_) monitor_(partial_line_);
        partial_line_.clear();
      } else if (partial_line_.size() < 4096) {
        partial_line_.push_back(c);
      }
    }
    if (attached_) unread_.insert(unread_.end(), buffer_.begin(), buffer_.begin() + n);
    deliver();
    read_link();
  });
}

void BoardPort::deliver() {
  if (!read_handler_ || unread_.empty()) return;
  const std::size_t n = std::min(unread_.size(), pending_read_.size());
  std::copy_n(unread_.begin(), n, pending_read_.begin());
  unread_.erase(unread_.begin(), unread_.begin() + static_cast<std::ptrdiff_t>(n));
  auto handler = std::move(read_handler_);
  read_handler_ = nullptr;
  pending_read_ = {};
  handler({}, n);
}

void BoardPort::async_read_some(std::span<std::uint8_t> buffer, hal::IoHandler handler) {
  if (!open_) {
    boost::asio::post(link_.executor(),
                      [handler = std::move(handler)] { handler(boost::asio::error::eof, 0); });
    return;
  }
  pending_read_ = buffer;
  read_handler_ = std::move(handler);
  // Never inside the call: deliver from the loop.
  std::weak_ptr<bool> alive = alive_;
  boost::asio::post(link_.executor(), [this, alive] {
    if (!alive.expired()) deliver();
  });
}

void BoardPort::async_write(std::span<const std::uint8_t> bytes, hal::IoHandler handler) {
  writes_.push_back(Write{std::string(bytes.begin(), bytes.end()), std::move(handler)});
  write_next();
}

void BoardPort::write_next() {
  if (writing_ || writes_.empty()) return;
  if (!open_) {
    Write w = std::move(writes_.front());
    writes_.pop_front();
    if (w.handler) {
      boost::asio::post(link_.executor(),
                        [h = std::move(w.handler)] { h(boost::asio::error::eof, 0); });
    }
    return;
  }
  writing_ = true;
  Write w = std::move(writes_.front());
  writes_.pop_front();
  in_flight_ = std::move(w.bytes);
  if (before_write_ && w.handler) before_write_(in_flight_);
  std::weak_ptr<bool> alive = alive_;
  link_.async_write(
      std::span(reinterpret_cast<const std::uint8_t*>(in_flight_.data()), in_flight_.size()),
      [this, alive, handler = std::move(w.handler)](const boost::system::error_code& ec,
                                                    std::size_t n) {
        if (alive.expired()) return;
        writing_ = false;
        if (handler) handler(ec, n);
        write_next();
      });
}

void BoardPort::close() {
  open_ = false;
  link_.close();
}

}  // namespace trunnion::host
