// E-stop latency: a simulated GPIO edge to the M112 bytes read at the board's end of a real
// pseudo-terminal, while the host streams as fast as a board answers (every line `ok` at
// once, so a write is usually in progress when the edge comes). Prints the distribution;
// the target is under 5 ms (issue 5). Both stamps are CLOCK_MONOTONIC: the edge's, taken by
// the simulated chip as the level changes, and the one taken when read() returns the M112.
//
//   estop_latency_bench [TRIALS]     (default 200)
#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <chrono>
#include <cstdio>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "drivers/gpio_devices.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/pty.hpp"
#include "hal/sim_gpio.hpp"

namespace {

using namespace trunnion;

struct Trial {
  double edge_to_callback_ms;
  double edge_to_wire_ms;
  std::uint64_t lines_before;
};

// The board end: answers `ok` to every line at once and stamps the arrival of M112.
std::int64_t answer_until_m112(int fd, std::atomic<std::uint64_t>& lines) {
  std::string line;
  char buffer[4096];
  for (;;) {
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n <= 0) return 0;
    const std::int64_t now = hal::monotonic_ns();
    for (ssize_t i = 0; i < n; ++i) {
      if (buffer[i] != '\n') {
        line.push_back(buffer[i]);
        continue;
      }
      if (line == "M112") return now;
      if (!line.empty()) {
        ++lines;
        (void)!::write(fd, "ok\n", 3);
      }
      line.clear();
    }
  }
}

Trial run_trial(std::mt19937& random) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0 || ::grantpt(master) != 0 || ::unlockpt(master) != 0) std::abort();
  const std::string slave = ::ptsname(master);

  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<hal::DescriptorStream> port = hal::open_terminal(io, slave);
  std::vector<std::string> commands;
  for (int i = 0; i < 200000; ++i) commands.push_back(i % 2 ? "G1 X50 F3000" : "G1 X-50 F3000");
  drivers::LineStreamer streamer(commands);
  drivers::StreamSession session(*port, clock, streamer);
  hal::SimulatedGpioChip chip(io, "gpiochip0");
  chip.set_level(17, true);  // active low, released
  io.poll();
  io.restart();
  std::int64_t callback_ns = 0;
  drivers::EmergencyStopInput estop(chip.request_input({17, true, "estop"}),
                                    [&](const std::string& reason) {
                                      callback_ns = hal::monotonic_ns();
                                      session.emergency_stop(reason);
                                    });

  std::atomic<std::uint64_t> lines{0};
  std::int64_t m112_ns = 0;
  std::thread board([&] { m112_ns = answer_until_m112(master, lines); });
  const int delay_ms = std::uniform_int_distribution<int>(20, 40)(random);
  std::thread press([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
    chip.set_level(17, false);
  });
  session.start([&] { io.stop(); });
  io.run();
  press.join();
  board.join();
  ::close(master);
  const auto ms = [](std::int64_t ns) { return static_cast<double>(ns) / 1e6; };
  return {ms(callback_ns - estop.triggered_at_ns()), ms(m112_ns - estop.triggered_at_ns()),
          lines.load()};
}

double percentile(std::vector<double> values, double p) {
  std::sort(values.begin(), values.end());
  const std::size_t k = std::min(values.size() - 1, static_cast<std::size_t>(p * values.size()));
  return values[k];
}

}  // namespace

int main(int argc, char** argv) {
  const int trials = argc > 1 ? std::atoi(argv[1]) : 200;
  std::mt19937 random(1);
  std::vector<double> to_callback, to_wire;
  std::uint64_t lines = 0;
  for (int i = 0; i < trials; ++i) {
    const Trial t = run_trial(random);
    to_callback.push_back(t.edge_to_callback_ms);
    to_wire.push_back(t.edge_to_wire_ms);
    lines += t.lines_before;
  }
  std::printf("%d trials, %.0f lines streamed before each edge on average\n", trials,
              static_cast<double>(lines) / trials);
  for (const auto& [name, v] : {std::pair{"edge -> e-stop callback", &to_callback},
                                std::pair{"edge -> M112 read on the pty", &to_wire}}) {
    std::printf("%-30s ms: min %.3f  p50 %.3f  p90 %.3f  p99 %.3f  max %.3f\n", name,
                percentile(*v, 0.0), percentile(*v, 0.5), percentile(*v, 0.9), percentile(*v, 0.99),
                *std::max_element(v->begin(), v->end()));
  }
  const long over =
      std::count_if(to_wire.begin(), to_wire.end(), [](double ms) { return ms >= 5.0; });
  std::printf("at or over 5 ms: %ld of %d\n", over, trials);
  return 0;
}
