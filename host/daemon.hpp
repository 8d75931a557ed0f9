// `trunnion serve`: the daemon that owns the printer. One Boost.Asio io_context runs the
// board link, the API socket and the timers; planning runs on a worker thread and feeds the
// streamer through a bounded LineQueue. docs/api.md lists the methods, docs/operator.md the
// behaviour (pause parks, resume returns, the journal).
#pragma once

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>

#include "hal/gpio.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::sim {
class SimulatedBoard;
}

namespace trunnion::host {

struct DaemonOptions {
  std::filesystem::path profile_path;
  bool simulate = false;            // the in-process simulated board instead of a serial port
  double sim_speed = 1.0;           // simulated seconds per wall second (--simulate only)
  // Makes the simulated board (--simulate); unset: the profile dialect's LineBoard or
  // GrblBoard. A test hands in one it watches. Called from the daemon's loop.
  std::function<std::unique_ptr<sim::SimulatedBoard>(const profile::MachineProfile&)>
      simulated_board;
  std::optional<std::string> port;  // the profile's board port unless given
  std::optional<unsigned> baud;
  std::filesystem::path socket_path;  // default_socket_path() unless given
  std::filesystem::path state_dir;    // the journal; $XDG_STATE_HOME/trunnion unless given
  std::filesystem::path jobs_dir;     // print.start and job.list stay inside it
  std::size_t queue_lines = 4096;     // planned lines held ahead of the streamer
  std::size_t chunk_lines = 32;       // job lines per streamed batch (pause granularity)
  double journal_interval_s = 0.5;
  double park_retract_mm = 1.0;
  double park_lift_mm = 5.0;
  // SIGTERM during a job waits this long (wall seconds) for the pause and park before it
  // stops anyway (a heat-up in flight finishes first).
  double shutdown_timeout_s = 60.0;
  // Opens the GPIO chips the profile names instead of libgpiod (or, under --simulate, the
  // daemon's own simulated chips): a bench or test hands in its SimulatedGpioChip handles.
  std::function<std::unique_ptr<hal::GpioChip>(const std::string& chip)> gpio_opener;
  // A pty linked here speaks Marlin to OctoPrint or Printrun and forwards their G-code.
  std::optional<std::filesystem::path> virtual_port;
  bool trace = false;  // log every line to and from the board
  // The TCP listener, off unless given: "[ADDRESS:]PORT" (127.0.0.1 unless an address is
  // given). Clients authenticate with the token: $TRUNNION_API_TOKEN, else tcp_token_file,
  // else STATE_DIR/api_token (generated, 0600, when missing). docs/api.md.
  std::optional<std::string> tcp;
  std::optional<std::filesystem::path> tcp_token_file;
  // A client that has not sent its first request by then (over TCP: authenticated) is
  // closed, so silent connections cannot pile up (the other limits: host/api_server.hpp).
  double tcp_auth_timeout_s = 10.0;
  // The jobs directory is looked at this often; a job added or changed there is validated in
  // the background (docs/operator.md, "Validated jobs"). 0: only job.list and job.validate.
  double job_scan_s = 2.0;
};

// $XDG_RUNTIME_DIR/trunnion/trunnion.sock, else /run/trunnion/trunnion.sock.
std::filesystem::path default_socket_path();
// $XDG_STATE_HOME/trunnion, else ~/.local/state/trunnion.
std::filesystem::path default_state_dir();

class Daemon {
 public:
  Daemon(boost::asio::io_context& io, profile::MachineProfile profile, DaemonOptions options,
         std::ostream& log);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // Opens the board link and the API socket; false, with the reason logged, when either fails.
  bool start();
  // Closes the socket and the link; the loop then runs out.
  void stop();
  // SIGTERM: a job printing is paused and parked, the heaters set as the profile's
  // board.shutdown_heaters says, the journal synced; then stop(). Without a job, stop() now.
  void shut_down();

  // Entry points for devices (GPIO e-stop, filament runout): call from the loop's thread,
  // or from any thread through post_emergency_stop/post_pause.
  void emergency_stop(const std::string& reason);
  void pause(const std::string& reason);
  void post_emergency_stop(std::string reason);
  void post_pause(std::string reason);

  nlohmann::json status() const;
  // Where the TCP listener is bound (the port chosen when 0 was asked); nullopt when off.
  std::optional<boost::asio::ip::tcp::endpoint> tcp_endpoint() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// Runs the daemon until SIGINT/SIGTERM (shut_down(); a second signal stops at once).
// Returns the exit status.
int serve(const profile::MachineProfile& profile, const DaemonOptions& options, std::ostream& log);

}  // namespace trunnion::host
