// A board and a host on a simulated serial link, on simulated time: what `trunnion sim`
// prints on, and what the link tests stream through.
#pragma once

#include <boost/asio/io_context.hpp>
#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/sim/board_runner.hpp"
#include "hal/sim/marlin_board.hpp"
#include "hal/sim_link.hpp"

namespace trunnion::host {

struct SimulatedRig {
  SimulatedRig(hal::sim::BoardConfig board_config, std::vector<std::string> commands,
               drivers::StreamerConfig streamer_config = {}, unsigned baud = 115200)
      : link(io, clock, baud),
        board(std::move(board_config)),
        runner(board, link.b(), clock),
        streamer(std::move(commands), streamer_config),
        session(link.a(), clock, streamer) {}

  // Runs until the stream finishes or `limit` simulated seconds pass; true when finished.
  bool run(hal::Seconds limit) {
    runner.start();
    session.start([this] { finished = true; });
    return hal::run_simulation(
        io, clock, [this] { return finished; }, limit);
  }

  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedLink link;
  hal::sim::MarlinBoard board;
  hal::sim::BoardRunner runner;
  drivers::LineStreamer streamer;
  drivers::StreamSession session;
  bool finished = false;
};

}  // namespace trunnion::host
