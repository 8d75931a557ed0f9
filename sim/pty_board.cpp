#include "sim/pty_board.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <csignal>
#include <fstream>
#include <memory>
#include <system_error>

#include "hal/clock.hpp"
#include "hal/pty.hpp"
#include "sim/board_runner.hpp"

namespace trunnion::sim {
namespace {

// Points link_path at the pty slave, replacing an earlier symlink (not a real file).
bool point_link(const std::filesystem::path& link_path, const std::string& target,
                std::ostream& err) {
  std::error_code ec;
  if (std::filesystem::is_symlink(link_path, ec)) std::filesystem::remove(link_path, ec);
  std::filesystem::create_symlink(target, link_path, ec);
  if (ec) {
    err << "trunnion-simboard: cannot create " << link_path.string() << " -> " << target << ": "
        << ec.message() << '\n';
    return false;
  }
  return true;
}

}  // namespace

int serve_board_on_pty(const PtyBoardOptions& options, std::ostream& err) {
  boost::asio::io_context io;
  hal::SteadyClock clock(io);
  std::unique_ptr<SimulatedBoard> simulated;
  if (options.dialect == PtyBoardOptions::Dialect::grblhal) {
    simulated = std::make_unique<GrblBoard>(options.grbl);
  } else {
    simulated = std::make_unique<LineBoard>(options.board);
  }
  SimulatedBoard& board = *simulated;
  const char tilt_letter = options.dialect == PtyBoardOptions::Dialect::grblhal
                               ? options.grbl.tilt_letter
                               : options.board.tilt_letter;
  std::ofstream log;
  if (options.log_path) {
    log.open(*options.log_path);
    if (!log) {
      err << "trunnion-simboard: cannot write the log " << options.log_path->string() << '\n';
      return 1;
    }
    // Flushed per line: the log is read while the board runs, or after it was killed.
    board.on_log(
        [&](const LogEntry& entry) { log << format_log_entry(entry, tilt_letter) << std::endl; });
  }
  std::unique_ptr<hal::PtyMaster> pty;
  try {
    // Holding the slave open keeps the board alive between clients, as a USB board is.
    pty = hal::PtyMaster::open(io, /*hold_slave_open=*/true);
  } catch (const std::system_error& e) {
    err << "trunnion-simboard: cannot create a pty: " << e.what() << '\n';
    return 1;
  }
  if (!point_link(options.link_path, pty->slave_path(), err)) return 1;
  BoardRunner runner(board, *pty, clock);
  std::unique_ptr<hal::PtyMaster> retired;
  runner.on_fault_disconnect([&] {
    // The pty goes away; a new one appears at the same path after the delay.
    std::error_code ec;
    std::filesystem::remove(options.link_path, ec);
    pty->hang_up();
    clock.call_at(clock.now() + options.reconnect_delay_s, [&] {
      try {
        retired = std::move(pty);
        pty = hal::PtyMaster::open(io, true);
      } catch (const std::system_error& e) {
        err << "trunnion-simboard: cannot recreate the pty: " << e.what() << '\n';
        io.stop();
        return;
      }
      if (!point_link(options.link_path, pty->slave_path(), err)) {
        io.stop();
        return;
      }
      runner.attach(*pty);
    });
  });
  boost::asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](const boost::system::error_code&, int) { io.stop(); });
  runner.start();
  io.run();
  std::error_code ec;
  std::filesystem::remove(options.link_path, ec);
  return 0;
}

}  // namespace trunnion::sim
