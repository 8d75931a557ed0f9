#include "host/stream_command.hpp"

#include <fmt/format.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <csignal>
#include <fstream>
#include <sstream>

#include "drivers/grbl_session.hpp"
#include "drivers/stream_session.hpp"
#include "hal/clock.hpp"
#include "hal/serial_port.hpp"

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
  return fmt::format(
      "{} of {} lines acknowledged in {:.1f} s; {} refused by grbl (error:N); "
      "character counting against {} bytes",
      streamer.acknowledged_lines(), streamer.total_lines(), seconds, streamer.line_errors().size(),
      streamer.bytes_in_flight_limit());
}

namespace {

// grblHAL: character counting, status polls, Ctrl-X on SIGINT/SIGTERM. No reconnect: grbl
// loses its buffer with the link (drivers/grbl_session.hpp).
int stream_grbl(std::vector<std::string> commands, const std::string& port, unsigned baud,
                const StreamRequest& request, std::ostream& err) {
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<hal::SerialPort> serial;
  try {
    serial = hal::SerialPort::open(io, port, baud);
  } catch (const std::exception& e) {
    err << "stream: " << e.what() << '\n';
    return 1;
  }
  drivers::GrblStreamerConfig config = request.grbl;
  config.handshake = true;
  drivers::GrblStreamer streamer(std::move(commands), config);
  drivers::GrblSession session(*serial, clock, streamer);
  double last_progress = -request.progress_interval_s;
  const auto progress = [&] {
    const double now = clock.now();
    if (now - last_progress < request.progress_interval_s) return;
    last_progress = now;
    const std::size_t total = std::max<std::size_t>(1, streamer.total_lines());
    err << fmt::format("stream: {}/{} lines ({:.1f}%)\n", streamer.acknowledged_lines(),
                       streamer.total_lines(), 100.0 * streamer.acknowledged_lines() / total);
  };
  boost::asio::signal_set interrupt(io, SIGINT, SIGTERM);
  interrupt.async_wait([&](const boost::system::error_code& ec, int) {
    if (!ec) session.emergency_stop("interrupted");
  });
  session.start([&] { io.stop(); }, progress);
  io.run();
  err << "stream: " << grbl_stream_summary(streamer, clock.now()) << '\n';
  for (const std::string& e : streamer.line_errors()) err << "stream: board error " << e << '\n';
  if (streamer.state() != drivers::GrblState::done) {
    err << "stream: failed: " << streamer.failure() << '\n';
    return 1;
  }
  return streamer.line_errors().empty() ? 0 : 1;
}

}  // namespace

int stream_gcode(const profile::MachineProfile& profile, const StreamRequest& request,
                 std::ostream& err) {
  const profile::Dialect dialect = request.dialect.value_or(profile.board.dialect);
  const bool rrf = dialect == profile::Dialect::reprapfirmware;
  drivers::StreamerConfig streamer_config = request.streamer;
  if (rrf) {
    streamer_config = drivers::reprapfirmware_streamer(streamer_config);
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
      text.str(), rrf ? drivers::kReprapfirmwareMaxLine : drivers::kMarlinMaxLine);
  if (!prepared.errors.empty()) {
    for (const std::string& e : prepared.errors) err << request.gcode.string() << ":" << e << '\n';
    return 1;
  }
  const std::string port = request.port.value_or(profile.board.port);
  const unsigned baud = request.baud.value_or(profile.board.baud);
  if (dialect == profile::Dialect::grblhal) {
    return stream_grbl(std::move(prepared.commands), port, baud, request, err);
  }

  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<hal::SerialPort> serial;
  try {
    serial = hal::SerialPort::open(io, port, baud);
  } catch (const std::exception& e) {
    err << "stream: " << e.what() << '\n';
    return 1;
  }
  drivers::LineStreamer streamer(std::move(prepared.commands), streamer_config);
  drivers::StreamSession session(*serial, clock, streamer);
  // A board that goes away (USB replugged, trunnion-simboard's disconnect fault) is waited
  // for: the stream holds and continues on the reopened port. Old ports stay alive until
  // the end, for handlers still pending on them.
  std::vector<std::unique_ptr<hal::SerialPort>> retired;
  session.reconnect_with([&]() -> hal::ByteStream* {
    try {
      auto reopened = hal::SerialPort::open(io, port, baud);
      retired.push_back(std::move(serial));
      serial = std::move(reopened);
      err << "stream: reconnected to " << port << '\n';
      return serial.get();
    } catch (const std::exception&) {
      return nullptr;
    }
  });
  double last_progress = -request.progress_interval_s;
  const auto progress = [&] {
    const double now = clock.now();
    if (now - last_progress < request.progress_interval_s) return;
    last_progress = now;
    const std::size_t total = std::max<std::size_t>(1, streamer.total_lines());
    err << fmt::format("stream: {}/{} lines ({:.1f}%), {} resent\n", streamer.confirmed_lines(),
                       streamer.total_lines(), 100.0 * streamer.confirmed_lines() / total,
                       streamer.statistics().lines_resent);
  };
  boost::asio::signal_set interrupt(io, SIGINT, SIGTERM);
  interrupt.async_wait([&](const boost::system::error_code& ec, int) {
    if (!ec) session.emergency_stop();
  });
  session.start([&] { io.stop(); }, progress);
  io.run();
  err << "stream: " << stream_summary(streamer, clock.now()) << '\n';
  for (const std::string& e : streamer.board_errors()) err << "stream: board error " << e << '\n';
  if (streamer.state() != drivers::StreamState::done) {
    err << "stream: failed: " << streamer.failure() << '\n';
    return 1;
  }
  return streamer.board_errors().empty() ? 0 : 1;
}

}  // namespace trunnion::host
