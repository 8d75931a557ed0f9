// A board and a host on a simulated serial link, on simulated time: what `trunnion sim`
// prints on, and what the link tests stream through.
#pragma once

#include <boost/asio/io_context.hpp>
#include <optional>
#include <string>
#include <vector>

#include "drivers/grbl_session.hpp"
#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/sim_link.hpp"
#include "sim/board_runner.hpp"
#include "sim/grbl_board.hpp"
#include "sim/line_board.hpp"
#include "sim/profile_boards.hpp"

namespace trunnion::host {

// A board (LineBoard, GrblBoard) behind a BoardRunner and a host streamer with its session
// on the two ends of one simulated link.
template <class Board, class BoardConfig, class Streamer, class StreamerConfig, class Session>
struct BasicSimulatedRig {
  BasicSimulatedRig(BoardConfig board_config, std::vector<std::string> commands,
                    StreamerConfig streamer_config = {}, unsigned baud = 115200)
      : baud(baud),
        link(io, clock, baud),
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
  // After the stream: lets the board run the moves left in its planner.
  void finish_moves(hal::Seconds limit) {
    hal::run_simulation(
        io, clock, [this] { return !board.next_event(); }, clock.now() + limit);
  }
  // The board's disconnect fault: a new link `delay` after the old one went (a new cable,
  // the same board), which the session reopens.
  void reconnect_after_disconnect(hal::Seconds delay) {
    runner.on_fault_disconnect([this, delay] {
      clock.call_at(clock.now() + delay, [this] {
        second_link.emplace(io, clock, baud);
        runner.attach(second_link->b());
      });
    });
    session.reconnect_with(
        [this]() -> hal::ByteStream* { return second_link ? &second_link->a() : nullptr; });
  }

  unsigned baud;
  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedLink link;
  std::optional<hal::SimulatedLink> second_link;
  Board board;
  sim::BoardRunner runner;
  Streamer streamer;
  Session session;
  bool finished = false;
};

using SimulatedRig =
    BasicSimulatedRig<sim::LineBoard, sim::BoardConfig, drivers::LineStreamer,
                      drivers::StreamerConfig, drivers::StreamSession>;
// The same for a grblHAL board: GrblStreamer and GrblSession against GrblBoard.
using SimulatedGrblRig =
    BasicSimulatedRig<sim::GrblBoard, sim::GrblBoardConfig, drivers::GrblStreamer,
                      drivers::GrblStreamerConfig, drivers::GrblSession>;

}  // namespace trunnion::host
