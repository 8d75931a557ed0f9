#include "host/board_link.hpp"

#include "hal/serial_port.hpp"
#include "hal/sim_link.hpp"
#include "sim/board_runner.hpp"
#include "sim/grbl_board.hpp"
#include "sim/line_board.hpp"
#include "sim/profile_boards.hpp"

namespace trunnion::host {

std::unique_ptr<sim::SimulatedBoard> default_simulated_board(
    const profile::MachineProfile& profile) {
  if (profile.board.dialect == profile::Dialect::grblhal) {
    return std::make_unique<sim::GrblBoard>(sim::grbl_board_config(profile));
  }
  return std::make_unique<sim::LineBoard>(sim::board_config(profile));
}

BoardLink::BoardLink(boost::asio::io_context& io, const profile::MachineProfile& profile,
                     BoardLinkOptions options)
    : io_(io), profile_(profile), options_(std::move(options)) {}

BoardLink::~BoardLink() = default;

BoardPort* BoardLink::open(hal::Clock& clock, std::string& error) {
  if (port_) {
    port_->shut_down();
    retired_.push_back(std::shared_ptr<BoardPort>(std::move(port_)));
  }
  if (options_.simulate) {
    if (sim_runner_) {
      retired_.push_back(std::shared_ptr<sim::BoardRunner>(std::move(sim_runner_)));
    }
    if (sim_board_ && !options_.keep_simulated_board) {
      retired_.push_back(std::shared_ptr<sim::SimulatedBoard>(std::move(sim_board_)));
    }
    if (sim_link_) retired_.push_back(std::shared_ptr<hal::SimulatedLink>(std::move(sim_link_)));
    sim_link_ = std::make_unique<hal::SimulatedLink>(io_, clock, options_.baud);
    if (!sim_board_) {
      sim_board_ = options_.simulated_board ? options_.simulated_board(profile_)
                                            : default_simulated_board(profile_);
    }
    sim_runner_ = std::make_unique<sim::BoardRunner>(*sim_board_, sim_link_->b(), clock);
    sim_runner_->start();
    port_ = std::make_unique<BoardPort>(sim_link_->a());
    return port_.get();
  }
  if (serial_) retired_.push_back(std::shared_ptr<hal::ByteStream>(std::move(serial_)));
  try {
    serial_ = hal::SerialPort::open(io_, options_.port, options_.baud);
  } catch (const std::exception& e) {
    error = e.what();
    return nullptr;
  }
  port_ = std::make_unique<BoardPort>(*serial_);
  return port_.get();
}

}  // namespace trunnion::host
