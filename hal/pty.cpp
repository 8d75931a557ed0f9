#include "hal/pty.hpp"

#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <system_error>

namespace trunnion::hal {
namespace {

[[noreturn]] void fail(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

}  // namespace

std::unique_ptr<PtyMaster> PtyMaster::open(boost::asio::io_context& io, bool hold_slave_open) {
  const int master = posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0) fail("posix_openpt");
  if (grantpt(master) != 0 || unlockpt(master) != 0) {
    ::close(master);
    fail("grantpt/unlockpt");
  }
  char name[128];
  if (ptsname_r(master, name, sizeof name) != 0) {
    ::close(master);
    fail("ptsname_r");
  }
  // The line discipline lives on the slave side: raw there, or the board's replies would be
  // echoed back to it and CR/LF rewritten.
  const int slave = ::open(name, O_RDWR | O_NOCTTY);
  if (slave < 0) {
    ::close(master);
    fail(std::string("open ") + name);
  }
  try {
    make_raw(slave);
  } catch (...) {
    ::close(slave);
    ::close(master);
    throw;
  }
  int held = -1;
  if (hold_slave_open) {
    held = slave;
  } else {
    ::close(slave);
  }
  return std::unique_ptr<PtyMaster>(new PtyMaster(io, master, name, held));
}

PtyMaster::PtyMaster(boost::asio::io_context& io, int master_fd, std::string slave_path,
                     int held_slave_fd)
    : DescriptorStream(io, master_fd),
      slave_path_(std::move(slave_path)),
      held_slave_fd_(held_slave_fd) {}

PtyMaster::~PtyMaster() {
  close();
  if (held_slave_fd_ >= 0) ::close(held_slave_fd_);
}

void PtyMaster::hang_up() {
  close();
  if (held_slave_fd_ >= 0) ::close(held_slave_fd_);
  held_slave_fd_ = -1;
}

std::unique_ptr<DescriptorStream> open_terminal(boost::asio::io_context& io,
                                                const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY);
  if (fd < 0) fail("open " + path);
  try {
    make_raw(fd);
  } catch (...) {
    ::close(fd);
    throw;
  }
  return std::make_unique<DescriptorStream>(io, fd);
}

}  // namespace trunnion::hal
