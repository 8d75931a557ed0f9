#include "hal/descriptor_stream.hpp"

#include <termios.h>

#include <boost/asio/error.hpp>
#include <boost/asio/write.hpp>
#include <system_error>

namespace trunnion::hal {

bool is_disconnect(const boost::system::error_code& ec) {
  // A pty master reads EIO once its slave side is closed; a vanished USB serial device
  // gives EIO or ENXIO; the simulated link reports eof.
  return ec == boost::asio::error::eof || ec == boost::system::errc::io_error ||
         ec == boost::system::errc::no_such_device_or_address ||
         ec == boost::system::errc::no_such_device || ec == boost::asio::error::connection_reset ||
         ec == boost::asio::error::broken_pipe;
}

DescriptorStream::DescriptorStream(boost::asio::io_context& io, int fd, bool release_on_close)
    : descriptor_(io, fd), release_on_close_(release_on_close) {}

DescriptorStream::~DescriptorStream() {
  close();
}

void DescriptorStream::discard_output() {
  // Not a terminal (a pipe in a test): nothing to discard, and tcflush says so harmlessly.
  if (descriptor_.is_open()) ::tcflush(descriptor_.native_handle(), TCOFLUSH);
}

void DescriptorStream::async_read_some(std::span<std::uint8_t> buffer, IoHandler handler) {
  descriptor_.async_read_some(
      boost::asio::buffer(buffer.data(), buffer.size()),
      [this, handler = std::move(handler)](const boost::system::error_code& ec, std::size_t n) {
        if (ec && is_disconnect(ec)) {
          handler(boost::asio::error::eof, n);
          report_disconnect();
          return;
        }
        handler(ec, n);
      });
}

void DescriptorStream::async_write(std::span<const std::uint8_t> bytes, IoHandler handler) {
  boost::asio::async_write(
      descriptor_, boost::asio::buffer(bytes.data(), bytes.size()),
      [this, handler = std::move(handler)](const boost::system::error_code& ec, std::size_t n) {
        if (ec && is_disconnect(ec)) {
          handler(boost::asio::error::eof, n);
          report_disconnect();
          return;
        }
        handler(ec, n);
      });
}

void DescriptorStream::close() {
  if (!descriptor_.is_open()) return;
  boost::system::error_code ignored;
  descriptor_.cancel(ignored);
  if (release_on_close_) {
    descriptor_.release();
  } else {
    descriptor_.close(ignored);
  }
}

void make_raw(int fd) {
  termios settings{};
  if (tcgetattr(fd, &settings) != 0)
    throw std::system_error(errno, std::generic_category(), "tcgetattr");
  cfmakeraw(&settings);
  settings.c_cc[VMIN] = 1;
  settings.c_cc[VTIME] = 0;
  if (tcsetattr(fd, TCSANOW, &settings) != 0)
    throw std::system_error(errno, std::generic_category(), "tcsetattr");
}

}  // namespace trunnion::hal
