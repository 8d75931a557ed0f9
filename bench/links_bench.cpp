// Host cost of streaming: the Marlin line streamer alone (numbering, checksums, window
// bookkeeping) per line, and a whole stream over the simulated link with the simulated
// board, per line, with the bytes each move takes on the wire.
#include <benchmark/benchmark.h>

#include <boost/asio/io_context.hpp>
#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/sim_link.hpp"
#include "sim/board_runner.hpp"
#include "sim/line_board.hpp"

namespace {

// Moves shaped like the model_1 plan's: five joints, extrusion, feed.
std::vector<std::string> plan_like_moves(int count) {
  std::vector<std::string> commands;
  for (int i = 0; i < count; ++i) {
    commands.push_back("G1 X-" + std::to_string(20 + i % 7) + ".549 Y-7.978 Z38.749 B-5.5189 C" +
                       std::to_string(i % 360) + ".1028 E0.17432 F1612.6");
  }
  return commands;
}

// The streamer fed the ok a board would send for each line: host CPU per line, no I/O.
void BM_StreamerPerLine(benchmark::State& state) {
  const std::vector<std::string> commands = plan_like_moves(4096);
  for (auto _ : state) {
    trunnion::drivers::LineStreamer streamer(commands);
    std::size_t bytes = 0;
    while (streamer.state() == trunnion::drivers::StreamState::streaming) {
      bytes += streamer.next_bytes(0.0).size();
      streamer.on_reply("ok N" + std::to_string(streamer.confirmed_lines() + 1) + " P15 B3", 0.0);
    }
    benchmark::DoNotOptimize(bytes);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(commands.size()));
}
BENCHMARK(BM_StreamerPerLine);

// Host, link and board together on simulated time at 115200 baud.
void BM_SimulatedStreamPerLine(benchmark::State& state) {
  const std::vector<std::string> commands = plan_like_moves(2048);
  double bytes_per_line = 0.0;
  for (auto _ : state) {
    boost::asio::io_context io;
    trunnion::hal::ManualClock clock;
    trunnion::hal::SimulatedLink link(io, clock, 115200);
    trunnion::sim::LineBoard board({});
    trunnion::sim::BoardRunner runner(board, link.b(), clock);
    trunnion::drivers::LineStreamer streamer(commands);
    trunnion::drivers::StreamSession session(link.a(), clock, streamer);
    bool finished = false;
    runner.start();
    session.start([&] { finished = true; });
    trunnion::hal::run_simulation(
        io, clock, [&] { return finished; }, 1e6);
    bytes_per_line = static_cast<double>(link.statistics().bytes_a_to_b) / commands.size();
  }
  state.counters["bytes_per_move"] = bytes_per_line;
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(commands.size()));
}
BENCHMARK(BM_SimulatedStreamPerLine);

}  // namespace
