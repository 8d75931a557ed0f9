// The daemon's link to its board: the serial port or, under --simulate, the in-process
// simulated board on a simulated link; and the BoardPort over it that the daemon's operations
// share. Opening again (a reset, a reconnect) shuts the old port down and replaces the link;
// what they were stays alive for handlers still pending on them. The simulated board comes
// from a factory (the default: the dialect's LineBoard or GrblBoard from the profile).
#pragma once

#include <boost/asio/io_context.hpp>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hal/byte_stream.hpp"
#include "hal/clock.hpp"
#include "host/board_port.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::hal {
class SimulatedLink;
}
namespace trunnion::sim {
class SimulatedBoard;
class BoardRunner;
}  // namespace trunnion::sim

namespace trunnion::host {

using SimulatedBoardFactory =
    std::function<std::unique_ptr<sim::SimulatedBoard>(const profile::MachineProfile&)>;

// The profile dialect's simulated board: GrblBoard for grblhal, else LineBoard (answering
// as RepRapFirmware where the dialect says so).
std::unique_ptr<sim::SimulatedBoard> default_simulated_board(
    const profile::MachineProfile& profile);

struct BoardLinkOptions {
  bool simulate = false;
  std::string port;  // the serial port (not simulated)
  unsigned baud = 115200;
  SimulatedBoardFactory simulated_board;  // unset: default_simulated_board
  // The simulated board outlives a reopening, as a real one outlives its link (grbl: an
  // alarm it raised is still there after a reset); otherwise a new one boots.
  bool keep_simulated_board = false;
};

class BoardLink {
 public:
  BoardLink(boost::asio::io_context& io, const profile::MachineProfile& profile,
            BoardLinkOptions options);
  ~BoardLink();
  BoardLink(const BoardLink&) = delete;
  BoardLink& operator=(const BoardLink&) = delete;

  // Opens the link (again) on `clock`; the port, not yet started, or nullptr with `error`.
  BoardPort* open(hal::Clock& clock, std::string& error);
  BoardPort* port() const { return port_.get(); }

 private:
  boost::asio::io_context& io_;
  const profile::MachineProfile& profile_;
  BoardLinkOptions options_;
  std::unique_ptr<hal::SimulatedLink> sim_link_;
  std::unique_ptr<sim::SimulatedBoard> sim_board_;
  std::unique_ptr<sim::BoardRunner> sim_runner_;
  std::unique_ptr<hal::ByteStream> serial_;
  std::unique_ptr<BoardPort> port_;
  std::vector<std::shared_ptr<void>> retired_;
};

}  // namespace trunnion::host
