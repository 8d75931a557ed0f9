// One board link shared by the daemon's successive stream sessions: the daemon streams each
// operation (a job chunk, a script, a jog) with its own LineStreamer and StreamSession, one
// at a time, over this ByteStream, which keeps the single read on the real link going, hands
// the bytes to whichever session is attached, shows every reply line to a monitor (position,
// temperatures, halts) and sends M112 ahead of everything.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <string_view>

#include "hal/byte_stream.hpp"

namespace trunnion::host {

class BoardPort final : public hal::ByteStream {
 public:
  explicit BoardPort(hal::ByteStream& link);
  ~BoardPort() override;
  BoardPort(const BoardPort&) = delete;
  BoardPort& operator=(const BoardPort&) = delete;

  // Starts reading the link. `monitor` sees every reply line; `lost` runs once when the
  // link fails.
  void start(std::function<void(std::string_view)> monitor, std::function<void()> lost);
  // A session begins: bytes from now on are its to read.
  void attach();
  // The session is done: its pending read is dropped (never called) and unread bytes
  // discarded, so the next session does not see answers meant for this one.
  void detach();
  // Done with this link (a reset replaces it): no more callbacks, and the link is closed.
  void shut_down();
  // The board's emergency stop (M112; grbl's Ctrl-X) on the wire as the next write,
  // whatever is queued.
  void emergency_stop(std::string bytes = "M112\n");
  // Sees each write's bytes just before they go to the link (the daemon's write-ahead
  // journal: what may have reached the board).
  void before_write(std::function<void(std::string_view)> hook) { before_write_ = std::move(hook); }

  boost::asio::any_io_executor executor() override { return link_.executor(); }
  void async_read_some(std::span<std::uint8_t> buffer, hal::IoHandler handler) override;
  void async_write(std::span<const std::uint8_t> bytes, hal::IoHandler handler) override;
  void close() override;
  bool is_open() const override { return open_; }

 private:
  void read_link();
  void deliver();
  void write_next();

  hal::ByteStream& link_;
  std::array<std::uint8_t, 1024> buffer_{};
  std::string partial_line_;
  std::function<void(std::string_view)> monitor_;
  std::function<void()> lost_;
  std::function<void(std::string_view)> before_write_;
  bool open_ = true;
  bool attached_ = false;
  std::deque<std::uint8_t> unread_;
  std::span<std::uint8_t> pending_read_;
  hal::IoHandler read_handler_;
  struct Write {
    std::string bytes;
    hal::IoHandler handler;  // empty for the daemon's own M112
  };
  std::deque<Write> writes_;
  bool writing_ = false;
  std::string in_flight_;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

}  // namespace trunnion::host
