// A serial port: opened and configured by libserialport (baud, 8N1, no flow control), then
// its descriptor driven by asio like any other. Pseudo-terminals (/dev/pts/N, or a symlink to
// one such as trunnion-simboard's) get the same settings through termios: libserialport 0.1.1
// looks every port up in sysfs, where ptys have no entry, and refuses them.
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <string>

#include "hal/descriptor_stream.hpp"

struct sp_port;

namespace trunnion::hal {

class SerialPort final : public DescriptorStream {
 public:
  // Throws std::runtime_error with libserialport's message when the port cannot be opened
  // or configured.
  static std::unique_ptr<SerialPort> open(boost::asio::io_context& io, const std::string& path,
                                          unsigned baud);
  ~SerialPort() override;

 private:
  SerialPort(boost::asio::io_context& io, sp_port* port, int fd);
  sp_port* port_;  // null for a pty, whose descriptor this object owns
};

}  // namespace trunnion::hal
