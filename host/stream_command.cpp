#include "host/stream_command.hpp"

#include <fmt/format.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <csignal>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>
#include <vector>

#include "drivers/grbl_session.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/serial_port.hpp"
#include "host/command_checks.hpp"

namespace trunnion::host {

std::string stream_summary(const drivers::LineStreamer& streamer, double seconds) {
  const drivers::StreamerStatistics& s = streamer.statistics();
  return fmt::format(
      "{} of {} lines acknowledged in {:.1f} s; {} transmissions ({} resent), {} resend "
      "requests ({} stale ignored), {} line errors, {} timeouts, {} board errors, {}",
      streamer.confirmed_lines(), streamer.total_lines(), seconds, s.lines_sent, s.lines_resent,
      s.resend_requests, s.stale_resends_ignored, s.line_errors, s.timeouts, s.board_errors,
      streamer.uses_advanced_ok() ? "ADVANCED_OK window" : "ok-counting window");
}

std::string grbl_stream_summary(const drivers::GrblStreamer& streamer, double seconds) {
  const std::optional<drivers::GrblStatus>& status = streamer.last_status();
  std::string mpos;
  for (const double value : status ? status->machine_position : std::vector<double>{}) {
    mpos += fmt::format("{}{:.3f}", mpos.empty() ? "" : ",", value);
  }
  return fmt::format(
      "{} of {} lines acknowledged in {:.1f} s; {} refused by grbl (error:N); "
      "character counting against {} bytes; {} answers lost (found from status reports), {} "
      "reconnects, {} lines sent again; last status {} at MPos {}",
      streamer.acknowledged_lines(), streamer.total_lines(), seconds, streamer.line_errors().size(),
      streamer.bytes_in_flight_limit(), streamer.answers_lost(), streamer.reconnects(),
      streamer.lines_resent(), status ? status->state : "none", mpos.empty() ? "-" : mpos);
}

namespace {

// The board's port, reopened when it went away (a USB replug, trunnion-simboard's disconnect
// fault). Old ports stay alive until the end, for handlers still pending on them.
struct Port {
  boost::asio::io_context& io;
  std::string path;
  unsigned baud;
  std::ostream& err;
  std::unique_ptr<hal::SerialPort> serial;
  std::vector<std::unique_ptr<hal::SerialPort>> retired;

  bool open() {
    try {
      serial = hal::SerialPort::open(io, path, baud);
      return true;
    } catch (const std::exception& e) {
      err << "stream: " << e.what() << '\n';
      return false;
    }
  }
  hal::ByteStream* reopen() {
    try {
      auto reopened = hal::SerialPort::open(io, path, baud);
      retired.push_back(std::move(serial));
      serial = std::move(reopened);
      err << "stream: reconnected to " << path << '\n';
      return serial.get();
    } catch (const std::exception&) {
      return nullptr;
    }
  }
};

// Runs a session (StreamSession, GrblSession) to its end: it holds and continues on the
// reopened port when the link is lost, prints `progress_line()` once per interval, and
// stops the board (M112, Ctrl-X) on SIGINT/SIGTERM.
template <class Session>
void run_session(Port& port, hal::SteadyClock& clock, Session& session,
                 const StreamRequest& request, const std::function<std::string()>& progress_line) {
  session.reconnect_with([&]() -> hal::ByteStream* { return port.reopen(); });
  double last_progress = -request.progress_interval_s;
  const auto progress = [&] {
    const double now = clock.now();
    if (now - last_progress < request.progress_interval_s) return;
    last_progress = now;
    port.err << progress_line() << '\n';
  };
  boost::asio::signal_set interrupt(port.io, SIGINT, SIGTERM);
  interrupt.async_wait([&](const boost::system::error_code& ec, int) {
    if (!ec) session.emergency_stop("interrupted");
  });
  session.start([&] { port.io.stop(); }, progress);
  port.io.run();
}

double percent(std::size_t done, std::size_t total) {
  return 100.0 * static_cast<double>(done) / static_cast<double>(std::max<std::size_t>(1, total));
}

// The summary, the board's errors and the failure; 0 only when every line was acknowledged
// and the board reported no error.
int outcome(std::ostream& err, const std::string& summary, const std::vector<std::string>& errors,
            bool done, const std::string& failure) {
  err << "stream: " << summary << '\n';
  for (const std::string& e : errors) err << "stream: board error " << e << '\n';
  if (!done) {
    err << "stream: failed: " << failure << '\n';
    return 1;
  }
  return errors.empty() ? 0 : 1;
}

// grblHAL: character counting, status polls, numbered lines; after a lost link the streamer
// works out from the status report what grbl ran (drivers/grbl_streamer.hpp).
int stream_grbl(std::vector<std::string> commands, Port& port, hal::SteadyClock& clock,
                const StreamRequest& request) {
  drivers::GrblStreamerConfig config = request.grbl;
  config.handshake = true;
  config.number_lines = true;  // grblHAL's Ln: narrows down what ran after a reconnect
  drivers::GrblStreamer streamer(std::move(commands), config);
  drivers::GrblSession session(*port.serial, clock, streamer);
  run_session(port, clock, session, request, [&] {
    return fmt::format("stream: {}/{} lines ({:.1f}%)", streamer.acknowledged_lines(),
                       streamer.total_lines(),
                       percent(streamer.acknowledged_lines(), streamer.total_lines()));
  });
  return outcome(port.err, grbl_stream_summary(streamer, clock.now()), streamer.line_errors(),
                 streamer.state() == drivers::GrblState::done, streamer.failure());
}

int stream_lines(std::vector<std::string> commands, const drivers::StreamerConfig& config,
                 Port& port, hal::SteadyClock& clock, const StreamRequest& request) {
  drivers::LineStreamer streamer(std::move(commands), config);
  drivers::StreamSession session(*port.serial, clock, streamer);
  run_session(port, clock, session, request, [&] {
    return fmt::format("stream: {}/{} lines ({:.1f}%), {} resent", streamer.confirmed_lines(),
                       streamer.total_lines(),
                       percent(streamer.confirmed_lines(), streamer.total_lines()),
                       streamer.statistics().lines_resent);
  });
  return outcome(port.err, stream_summary(streamer, clock.now()), streamer.board_errors(),
                 streamer.state() == drivers::StreamState::done, streamer.failure());
}

}  // namespace

std::vector<std::string> check_stream_commands(const profile::MachineProfile& profile,
                                               const std::filesystem::path& file,
                                               const drivers::PreparedGcode& prepared, bool homed) {
  // A job's tolerance: a planned file's words are rounded (the planner checked its beads).
  const CommandChecker checks(profile, 0.25);
  GcodePositionTracker at(profile::tilt_letter(profile));
  if (homed) at.feed("G28");  // homed, and where the axes are still unknown
  std::vector<std::string> errors;
  for (std::size_t i = 0; i < prepared.commands.size() && errors.size() < 20; ++i) {
    const std::string why = checks.check_and_follow(prepared.commands[i], at);
    if (why.empty()) continue;
    errors.push_back(fmt::format("{}:{}: {}", file.string(), prepared.source_lines[i], why));
  }
  return errors;
}

int stream_gcode(const profile::MachineProfile& profile, const StreamRequest& request,
                 std::ostream& err) {
  const profile::Dialect dialect = request.dialect.value_or(profile.board.dialect);
  const bool rrf = dialect == profile::Dialect::reprapfirmware;
  drivers::StreamerConfig streamer_config = request.streamer;
  if (rrf) {
    streamer_config = drivers::reprapfirmware_streamer(streamer_config);
  } else if (dialect == profile::Dialect::klipper) {
    streamer_config = drivers::klipper_streamer(streamer_config);
  } else if (streamer_config.protocol == drivers::LineProtocol::reprapfirmware) {
    // A RepRapFirmware profile streamed as Marlin (--dialect marlin).
    streamer_config.protocol = drivers::LineProtocol::marlin;
    streamer_config.window = drivers::StreamerConfig{}.window;
  }
  std::ifstream file(request.gcode, std::ios::binary);
  if (!file) {
    err << "stream: cannot read " << request.gcode.string() << '\n';
    return 1;
  }
  std::stringstream text;
  text << file.rdbuf();
  drivers::PreparedGcode prepared = drivers::prepare_gcode(
      text.str(), rrf                                    ? drivers::kReprapfirmwareMaxLine
                  : dialect == profile::Dialect::klipper ? drivers::kKlipperMaxLine
                                                         : drivers::kMarlinMaxLine);
  if (!prepared.errors.empty()) {
    for (const std::string& e : prepared.errors) err << request.gcode.string() << ":" << e << '\n';
    return 1;
  }
  const std::vector<std::string> refused =
      check_stream_commands(profile, request.gcode, prepared, request.homed);
  if (!refused.empty()) {
    for (const std::string& e : refused) err << e << '\n';
    err << "stream: nothing sent"
        << (request.homed
                ? ""
                : "; a file moves only after its own G28 (--homed: the board was homed before)")
        << '\n';
    return 1;
  }
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  Port port{io,
            request.port.value_or(profile.board.port),
            request.baud.value_or(profile.board.baud),
            err,
            nullptr,
            {}};
  if (!port.open()) return 1;
  if (dialect == profile::Dialect::grblhal) {
    return stream_grbl(std::move(prepared.commands), port, clock, request);
  }
  return stream_lines(std::move(prepared.commands), streamer_config, port, clock, request);
}

}  // namespace trunnion::host
