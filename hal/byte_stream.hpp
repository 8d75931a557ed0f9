// What a byte stream to a board must do — the one interface the simulated link, the
// pseudo-terminal and the serial port implement (grblHAL's hal.stream idea), so the drivers
// above never know which one they talk to.
//
// Contract:
// - All operations are asynchronous on the stream's executor; handlers never run inside
//   the call that started them.
// - async_read_some: at most one outstanding; completes with at least one byte, or with an
//   error. `boost::asio::error::eof` means the other end went away (see on_disconnect).
// - async_write: at most one outstanding; completes when every byte has been handed to the
//   link (for the simulated link: when the last byte has crossed the wire at the baud
//   rate), or with an error.
// - close(): idempotent; pending operations complete with operation_aborted.
// - on_disconnect(handler): called once, from the event loop, when the link is lost (the
//   peer closed, the device vanished, the pty's other side hung up). Not called for close().
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <boost/system/error_code.hpp>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>

namespace trunnion::hal {

using IoHandler = std::function<void(const boost::system::error_code&, std::size_t)>;

class ByteStream {
 public:
  virtual ~ByteStream() = default;
  virtual boost::asio::any_io_executor executor() = 0;
  // The caller keeps `buffer` alive until the handler runs.
  virtual void async_read_some(std::span<std::uint8_t> buffer, IoHandler handler) = 0;
  // The caller keeps `bytes` alive until the handler runs.
  virtual void async_write(std::span<const std::uint8_t> bytes, IoHandler handler) = 0;
  virtual void close() = 0;
  virtual bool is_open() const = 0;
  // Drops bytes written but not yet sent (a terminal's output queue: tcflush TCOFLUSH), so
  // an emergency stop does not wait behind them. Links without such a queue do nothing.
  virtual void discard_output() {}

  void on_disconnect(std::function<void()> handler) { disconnect_handler_ = std::move(handler); }

 protected:
  // Backends call this when they find the link lost; it reports once.
  void report_disconnect() {
    if (disconnect_reported_) return;
    disconnect_reported_ = true;
    if (disconnect_handler_) disconnect_handler_();
  }

 private:
  std::function<void()> disconnect_handler_;
  bool disconnect_reported_ = false;
};

// True for the errors that mean the link is gone rather than a transient failure.
bool is_disconnect(const boost::system::error_code& ec);

}  // namespace trunnion::hal
