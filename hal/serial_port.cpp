#include "hal/serial_port.hpp"

#include <fcntl.h>
#include <libserialport.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>

namespace trunnion::hal {
namespace {

void check(sp_return result, sp_port* port, const std::string& path, const char* what) {
  if (result == SP_OK) return;
  char* message = sp_last_error_message();
  std::string text = "serial port " + path + ": " + what + ": " + (message ? message : "error");
  sp_free_error_message(message);
  if (port) {
    sp_close(port);
    sp_free_port(port);
  }
  throw std::runtime_error(text);
}

speed_t termios_speed(unsigned baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    default:
      return B0;
  }
}

// What libserialport would set, for a pty: raw, 8N1, no hardware or software flow control.
// A pty carries bytes at any rate: a baud termios has no constant for (250000) leaves the
// speed as it is.
int open_pty_like_serial(const std::string& path, unsigned baud) {
  const speed_t speed = termios_speed(baud);
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY);
  if (fd < 0) {
    throw std::runtime_error("serial port " + path + ": cannot open: " + std::strerror(errno));
  }
  termios settings{};
  if (tcgetattr(fd, &settings) == 0) {
    cfmakeraw(&settings);
    settings.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | PARENB | CRTSCTS | CSIZE);
    settings.c_cflag |= CS8 | CLOCAL | CREAD;
    settings.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
    settings.c_cc[VMIN] = 1;
    settings.c_cc[VTIME] = 0;
    if (speed != B0) {
      cfsetispeed(&settings, speed);
      cfsetospeed(&settings, speed);
    }
    // Bytes from before we opened (a stale boot banner) belong to no one: discard them.
    if (tcsetattr(fd, TCSANOW, &settings) == 0 && tcflush(fd, TCIOFLUSH) == 0) return fd;
  }
  const std::string reason = std::strerror(errno);
  ::close(fd);
  throw std::runtime_error("serial port " + path + ": cannot configure: " + reason);
}

}  // namespace

std::unique_ptr<SerialPort> SerialPort::open(boost::asio::io_context& io, const std::string& path,
                                             unsigned baud) {
  std::error_code ec;
  const std::filesystem::path device = std::filesystem::canonical(path, ec);
  if (!ec && device.string().rfind("/dev/pts/", 0) == 0) {
    return std::unique_ptr<SerialPort>(
        new SerialPort(io, nullptr, open_pty_like_serial(path, baud)));
  }
  sp_port* port = nullptr;
  check(sp_get_port_by_name(path.c_str(), &port), nullptr, path, "cannot find");
  check(sp_open(port, SP_MODE_READ_WRITE), port, path, "cannot open");
  check(sp_set_baudrate(port, static_cast<int>(baud)), port, path, "cannot set baud rate");
  check(sp_set_bits(port, 8), port, path, "cannot set 8 data bits");
  check(sp_set_parity(port, SP_PARITY_NONE), port, path, "cannot set no parity");
  check(sp_set_stopbits(port, 1), port, path, "cannot set 1 stop bit");
  check(sp_set_flowcontrol(port, SP_FLOWCONTROL_NONE), port, path, "cannot disable flow control");
  check(sp_flush(port, SP_BUF_BOTH), port, path, "cannot flush");
  int fd = -1;
  check(sp_get_port_handle(port, &fd), port, path, "no descriptor");
  return std::unique_ptr<SerialPort>(new SerialPort(io, port, fd));
}

// libserialport owns the descriptor: asio releases it, sp_close closes it.
SerialPort::SerialPort(boost::asio::io_context& io, sp_port* port, int fd)
    : DescriptorStream(io, fd, /*release_on_close=*/port != nullptr), port_(port) {}

SerialPort::~SerialPort() {
  close();
  if (port_) {
    sp_close(port_);
    sp_free_port(port_);
  }
}

}  // namespace trunnion::hal
