// A pseudo-terminal: the board side holds the master, any serial client opens the slave
// path (or a symlink to it) as if it were /dev/ttyACM0.
#pragma once

#include <boost/asio/io_context.hpp>
#include <memory>
#include <string>

#include "hal/descriptor_stream.hpp"

namespace trunnion::hal {

class PtyMaster final : public DescriptorStream {
 public:
  // Opens a new pty (posix_openpt, grantpt, unlockpt) with the slave in raw mode. With
  // `hold_slave_open`, this side keeps a descriptor of the slave so the master does not
  // read EIO between clients (a board that outlives its hosts). Throws std::system_error.
  static std::unique_ptr<PtyMaster> open(boost::asio::io_context& io, bool hold_slave_open);
  ~PtyMaster() override;

  const std::string& slave_path() const { return slave_path_; }
  // Closes the master and the held slave: clients see a hangup and cannot reopen this pty.
  void hang_up();

 private:
  PtyMaster(boost::asio::io_context& io, int master_fd, std::string slave_path, int held_slave_fd);
  std::string slave_path_;
  int held_slave_fd_;
};

// Opens a terminal device path (a pty slave) directly, raw, without libserialport.
std::unique_ptr<DescriptorStream> open_terminal(boost::asio::io_context& io,
                                                const std::string& path);

}  // namespace trunnion::hal
