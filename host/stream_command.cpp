#include "host/stream_command.hpp"

#include <fmt/format.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <csignal>
#include <fstream>
#include <sstream>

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

int stream_gcode(const profile::MachineProfile& profile, const StreamRequest& request,
                 std::ostream& err) {
  const profile::Dialect dialect = request.dialect.value_or(profile.board.dialect);
  if (dialect != profile::Dialect::marlin) {
    err << "stream: the " << profile::dialect_name(dialect)
        << " dialect is not streamed yet; only marlin is\n";
    return 1;
  }
  std::ifstream file(request.gcode, std::ios::binary);
  if (!file) {
    err << "stream: cannot read " << request.gcode.string() << '\n';
    return 1;
  }
  std::stringstream text;
  text << file.rdbuf();
  drivers::PreparedGcode prepared = drivers::prepare_gcode(text.str());
  if (!prepared.errors.empty()) {
    for (const std::string& e : prepared.errors) err << request.gcode.string() << ":" << e << '\n';
    return 1;
  }
  const std::string port = request.port.value_or(profile.board.port);
  const unsigned baud = request.baud.value_or(profile.board.baud);

  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<hal::SerialPort> serial;
  try {
    serial = hal::SerialPort::open(io, port, baud);
  } catch (const std::exception& e) {
    err << "stream: " << e.what() << '\n';
    return 1;
  }
  drivers::LineStreamer streamer(std::move(prepared.commands), request.streamer);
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
