// A ByteStream over a POSIX file descriptor (pty master, tty, serial device) under asio.
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/posix/stream_descriptor.hpp>

#include "hal/byte_stream.hpp"

namespace trunnion::hal {

class DescriptorStream : public ByteStream {
 public:
  // Takes ownership of `fd` (closes it) unless release_on_close is set, for descriptors
  // another library owns (libserialport's).
  DescriptorStream(boost::asio::io_context& io, int fd, bool release_on_close = false);
  ~DescriptorStream() override;

  boost::asio::any_io_executor executor() override { return descriptor_.get_executor(); }
  void async_read_some(std::span<std::uint8_t> buffer, IoHandler handler) override;
  void async_write(std::span<const std::uint8_t> bytes, IoHandler handler) override;
  void close() override;
  bool is_open() const override { return descriptor_.is_open(); }
  void discard_output() override;

 private:
  boost::asio::posix::stream_descriptor descriptor_;
  bool release_on_close_;
};

// Puts a terminal descriptor in raw mode: no echo, no line editing, no CR/LF mapping,
// 8 data bits. Throws std::system_error.
void make_raw(int fd);

}  // namespace trunnion::hal
