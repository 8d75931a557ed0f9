// E-stop latency: a simulated GPIO edge to the M112 bytes read at the board's end of a real
// pseudo-terminal, while the host streams as fast as a board answers (every line `ok` at
// once, so a write is usually in progress when the edge comes). Prints the distribution;
// the target is under 5 ms (issue 5). Every stamp is CLOCK_MONOTONIC: the edge's, taken by
// the simulated chip as the level changes; the e-stop callback's; the M112's write to the pty
// (our latency); and the far end's read() returning it (plus that reader's wake-up).
// With --daemon the host is `trunnion serve` itself (host::Daemon on the pty, the profile's
// gpio.estop on the simulated chip, a gcode.script streaming): edge to the far end's read.
//
//   estop_latency_bench [TRIALS] [--daemon]     (default 200)
#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "drivers/gpio_devices.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/pty.hpp"
#include "hal/sim_gpio.hpp"
#include "host/client.hpp"
#include "host/daemon.hpp"
#include "machine_profiles/profile.hpp"

namespace {

using namespace trunnion;

struct Trial {
  double edge_to_callback_ms;
  double edge_to_written_ms;
  double edge_to_read_ms;
  std::uint64_t lines_before;
};

// The host's port, stamping when the write of the M112 has been issued: asio writes a
// descriptor speculatively in async_write when nothing is queued, so on return the bytes
// are in the pty (else the stamp is the completion's).
class StampingStream final : public hal::ByteStream {
 public:
  explicit StampingStream(hal::ByteStream& inner) : inner_(inner) {}
  boost::asio::any_io_executor executor() override { return inner_.executor(); }
  void async_read_some(std::span<std::uint8_t> buffer, hal::IoHandler handler) override {
    inner_.async_read_some(buffer, std::move(handler));
  }
  void async_write(std::span<const std::uint8_t> bytes, hal::IoHandler handler) override {
    const bool stop =
        std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()).find("M112") !=
        std::string_view::npos;
    inner_.async_write(bytes, [this, stop, handler = std::move(handler)](
                                  const boost::system::error_code& ec, std::size_t n) {
      if (stop && written_ns == 0) written_ns = hal::monotonic_ns();
      handler(ec, n);
    });
    if (stop && written_ns == 0) written_ns = hal::monotonic_ns();
  }
  void close() override { inner_.close(); }
  bool is_open() const override { return inner_.is_open(); }
  void discard_output() override { inner_.discard_output(); }
  std::int64_t written_ns = 0;

 private:
  hal::ByteStream& inner_;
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
  std::unique_ptr<hal::DescriptorStream> terminal = hal::open_terminal(io, slave);
  StampingStream port(*terminal);
  std::vector<std::string> commands;
  for (int i = 0; i < 200000; ++i) commands.push_back(i % 2 ? "G1 X50 F3000" : "G1 X-50 F3000");
  drivers::LineStreamer streamer(commands);
  drivers::StreamSession session(port, clock, streamer);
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
  const std::int64_t edge = estop.triggered_at_ns();
  return {ms(callback_ns - edge), ms(port.written_ns - edge), ms(m112_ns - edge), lines.load()};
}

// The daemon's path: the profile's gpio.estop (gpiochip0 line 17, active low) on a simulated
// chip, the board on a pty answering `ok`, a long gcode.script streaming when the edge comes.
// Only the far end's read is stamped beside the edge: the rest happens inside the daemon.
Trial run_daemon_trial(std::mt19937& random, const profile::MachineProfile& base, int index) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0 || ::grantpt(master) != 0 || ::unlockpt(master) != 0) std::abort();
  const std::string slave = ::ptsname(master);
  const std::filesystem::path scratch =
      std::filesystem::temp_directory_path() /
      ("trunnion_estop_bench_" + std::to_string(::getpid()) + "_" + std::to_string(index));
  std::filesystem::create_directories(scratch);

  boost::asio::io_context io;
  hal::SimulatedGpioChip chip(io, "gpiochip0");
  chip.set_level(17, true);  // active low, released
  profile::MachineProfile profile = base;
  profile.gpio = {};
  profile.gpio.estop = profile::GpioLine{"gpiochip0", 17, true};
  host::DaemonOptions options;
  options.port = slave;
  options.state_dir = scratch / "state";
  options.jobs_dir = scratch / "jobs";
  options.socket_path = scratch / "trunnion.sock";
  options.job_scan_s = 0;
  options.gpio_opener = [&chip](const std::string&) -> std::unique_ptr<hal::GpioChip> {
    return std::make_unique<hal::SimulatedGpioChip>(chip);
  };
  std::ostringstream log;
  host::Daemon daemon(io, profile, options, log);
  std::atomic<std::uint64_t> lines{0};
  std::int64_t m112_ns = 0;
  // The board: `ok` to every line, the M114 answered first so that the daemon connects.
  std::thread board([&] {
    std::string line;
    char buffer[4096];
    for (;;) {
      const ssize_t n = ::read(master, buffer, sizeof buffer);
      if (n <= 0) return;
      const std::int64_t now = hal::monotonic_ns();
      for (ssize_t i = 0; i < n; ++i) {
        if (buffer[i] != '\n') {
          line.push_back(buffer[i]);
          continue;
        }
        if (line == "M112") {
          m112_ns = now;
          return;
        }
        if (line.find("M114") != std::string::npos) {
          const char* at = "X:0.000 Y:0.000 Z:0.000 B:0.0000 C:0.0000 E:0.00000\n";
          (void)!::write(master, at, std::strlen(at));
        }
        if (!line.empty()) {
          ++lines;
          (void)!::write(master, "ok\n", 3);
        }
        line.clear();
      }
    }
  });
  if (!daemon.start()) {
    std::fprintf(stderr, "%s", log.str().c_str());
    std::abort();
  }
  std::thread loop([&io] { io.run(); });
  host::ApiClient client;
  std::string error;
  if (!client.connect(options.socket_path, error)) std::abort();
  for (;;) {
    const std::optional<nlohmann::json> s =
        client.call("status.query", nlohmann::json::object(), error);
    if (s && s->contains("result") && s->at("result").value("state", "") == "idle") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::string script;
  for (int i = 0; i < 8000; ++i) script += "G4 P0\n";  // 48 KB: a request line holds 64 KiB
  std::thread streaming([&] {
    host::ApiClient c;
    std::string e;
    if (c.connect(options.socket_path, e)) c.call("gcode.script", {{"script", script}}, e);
  });
  const int delay_ms = std::uniform_int_distribution<int>(40, 80)(random);
  std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
  const std::uint64_t before = lines.load();
  const std::int64_t edge = hal::monotonic_ns();
  chip.set_level(17, false);
  board.join();
  streaming.join();
  boost::asio::post(io, [&daemon] { daemon.stop(); });
  loop.join();
  ::close(master);
  std::error_code ignored;
  std::filesystem::remove_all(scratch, ignored);
  const double ms = static_cast<double>(m112_ns - edge) / 1e6;
  return {0.0, 0.0, ms, before};
}

double percentile(std::vector<double> values, double p) {
  std::sort(values.begin(), values.end());
  const std::size_t k = std::min(values.size() - 1, static_cast<std::size_t>(p * values.size()));
  return values[k];
}

}  // namespace

int daemon_main(int trials) {
  const profile::LoadResult loaded = profile::load_profile(
      std::string(TRUNNION_SOURCE_DIR) + "/machine_profiles/bc-table-reference.yaml");
  if (!loaded.profile) return 1;
  std::mt19937 random(1);
  std::vector<double> to_read;
  std::uint64_t lines = 0;
  for (int i = 0; i < trials; ++i) {
    const Trial t = run_daemon_trial(random, *loaded.profile, i);
    to_read.push_back(t.edge_to_read_ms);
    lines += t.lines_before;
  }
  std::printf("trunnion serve: %d trials, %.0f script lines answered before each edge on average\n",
              trials, static_cast<double>(lines) / trials);
  std::printf("%-33s ms: min %.3f  p50 %.3f  p90 %.3f  p99 %.3f  max %.3f\n",
              "edge -> M112 read at the far end", percentile(to_read, 0.0),
              percentile(to_read, 0.5), percentile(to_read, 0.9), percentile(to_read, 0.99),
              *std::max_element(to_read.begin(), to_read.end()));
  std::printf("at or over 5 ms: %ld of %d\n",
              std::count_if(to_read.begin(), to_read.end(), [](double ms) { return ms >= 5.0; }),
              trials);
  return 0;
}

int main(int argc, char** argv) {
  int trials = 200;
  bool through_daemon = false;
  for (int i = 1; i < argc; ++i) {
    if (std::string_view(argv[i]) == "--daemon") {
      through_daemon = true;
    } else {
      trials = std::atoi(argv[i]);
    }
  }
  if (through_daemon) return daemon_main(trials);
  std::mt19937 random(1);
  std::vector<double> to_callback, to_written, to_read;
  std::uint64_t lines = 0;
  for (int i = 0; i < trials; ++i) {
    const Trial t = run_trial(random);
    to_callback.push_back(t.edge_to_callback_ms);
    to_written.push_back(t.edge_to_written_ms);
    to_read.push_back(t.edge_to_read_ms);
    lines += t.lines_before;
  }
  std::printf("%d trials, %.0f lines streamed before each edge on average\n", trials,
              static_cast<double>(lines) / trials);
  for (const auto& [name, v] : {std::pair{"edge -> e-stop callback", &to_callback},
                                std::pair{"edge -> M112 written to the pty", &to_written},
                                std::pair{"edge -> M112 read at the far end", &to_read}}) {
    std::printf("%-33s ms: min %.3f  p50 %.3f  p90 %.3f  p99 %.3f  max %.3f\n", name,
                percentile(*v, 0.0), percentile(*v, 0.5), percentile(*v, 0.9), percentile(*v, 0.99),
                *std::max_element(v->begin(), v->end()));
  }
  const auto over = [](const std::vector<double>& v) {
    return std::count_if(v.begin(), v.end(), [](double ms) { return ms >= 5.0; });
  };
  std::printf("at or over 5 ms: %ld written, %ld read, of %d\n", over(to_written), over(to_read),
              trials);
  return 0;
}
