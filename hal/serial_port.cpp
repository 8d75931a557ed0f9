#include "hal/serial_port.hpp"

#include <libserialport.h>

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

}  // namespace

std::unique_ptr<SerialPort> SerialPort::open(boost::asio::io_context& io, const std::string& path,
                                             unsigned baud) {
  sp_port* port = nullptr;
  check(sp_get_port_by_name(path.c_str(), &port), nullptr, path, "cannot find");
  check(sp_open(port, SP_MODE_READ_WRITE), port, path, "cannot open");
  check(sp_set_baudrate(port, static_cast<int>(baud)), port, path, "cannot set baud rate");
  check(sp_set_bits(port, 8), port, path, "cannot set 8 data bits");
  check(sp_set_parity(port, SP_PARITY_NONE), port, path, "cannot set no parity");
  check(sp_set_stopbits(port, 1), port, path, "cannot set 1 stop bit");
  check(sp_set_flowcontrol(port, SP_FLOWCONTROL_NONE), port, path, "cannot disable flow control");
  int fd = -1;
  check(sp_get_port_handle(port, &fd), port, path, "no descriptor");
  return std::unique_ptr<SerialPort>(new SerialPort(io, port, fd));
}

// libserialport owns the descriptor: asio releases it, sp_close closes it.
SerialPort::SerialPort(boost::asio::io_context& io, sp_port* port, int fd)
    : DescriptorStream(io, fd, /*release_on_close=*/true), port_(port) {}

SerialPort::~SerialPort() {
  close();
  sp_close(port_);
  sp_free_port(port_);
}

}  // namespace trunnion::hal
