// The virtual serial port's session: a pty, linked where the operator asked, on which
// VirtualMarlin (virtual_port.hpp) answers a host such as OctoPrint and hands its G-code to
// the daemon. The daemon is seen only through VirtualPortSession::Daemon: the machine model
// for M105/M114, a checked submit of a command, the emergency stop.
#pragma once

#include <array>
#include <boost/asio/io_context.hpp>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "hal/pty.hpp"
#include "host/virtual_port.hpp"

namespace trunnion::host {

class VirtualPortSession {
 public:
  // What the board made of a submitted command.
  struct BoardAnswer {
    bool done = false;                // the board acknowledged it
    std::string failure;              // why not, when not done
    std::vector<std::string> output;  // the board's lines, its ok included
  };
  using Answered = std::function<void(const BoardAnswer&)>;

  struct Daemon {
    // The machine model, which answers M105 and M114.
    std::function<VirtualBoardState()> model;
    // Checks `command` and queues it for the board: the reason when it is refused (nothing
    // queued, `answered` never called), else empty and `answered` is called once the board
    // answered. `query`: M105/M114, asked of the board only to refresh the model.
    std::function<std::string(const std::string& command, bool query, Answered answered)> submit;
    std::function<void(const std::string& reason)> emergency_stop;
  };

  VirtualPortSession(boost::asio::io_context& io, std::ostream& log, Daemon daemon);
  VirtualPortSession(const VirtualPortSession&) = delete;
  VirtualPortSession& operator=(const VirtualPortSession&) = delete;

  // Opens the pty, links `link` to its slave (replacing a symlink there) and greets with
  // Marlin's `start`. False with `error`.
  bool open(const std::filesystem::path& link, std::string& error);
  // Hangs the pty up (its host sees the port go away) and removes the link.
  void close();

 private:
  void read();
  void on_line(const std::string& line);
  void write(std::string line);
  void flush();

  boost::asio::io_context& io_;
  std::ostream& log_;
  Daemon daemon_;
  std::filesystem::path link_;
  std::unique_ptr<hal::PtyMaster> pty_;
  VirtualMarlin marlin_;
  std::array<std::uint8_t, 1024> buffer_{};
  std::string partial_;
  std::deque<std::string> writes_;
  bool writing_ = false;
};

}  // namespace trunnion::host
