#include "operator_cli.hpp"

#include <unistd.h>

#include <atomic>
#include <csignal>
#include <iostream>
#include <memory>
#include <tuple>

#include "host/client.hpp"
#include "host/console_terminal.hpp"
#include "host/daemon.hpp"
#include "host/print_command.hpp"
#include "machine_profiles/profile.hpp"

namespace {

struct OperatorOptions {
  std::string socket, tcp, token_file;
  // Kept alive for CLI11's callbacks.
  std::string profile, port, virtual_port, state_dir, jobs_dir, job, axes, axis, frame = "machine",
                                                                                 tool, line;
  unsigned baud = 0;
  bool simulate = false;
  bool watch = false;
  bool trace = false;
  double journal_interval = 0.5;
  std::size_t chunk_lines = 32;
  double sim_speed = 1.0, distance = 0.0, speed = 0.0, celsius = 0.0;
  bool wait = false;
  bool resume = false;
  bool json_output = false;
  double timeout = 0.0;
};

// Ctrl-C presses during a standalone print (the handler only counts).
std::atomic<int> interrupts{0};

}  // namespace

void add_operator_commands(CLI::App& app, int& status) {
  auto o = std::make_shared<OperatorOptions>();
  const auto socket_option = [o](CLI::App* command) {
    command->add_option("--socket", o->socket,
                        "The daemon's socket ($XDG_RUNTIME_DIR/trunnion/trunnion.sock)");
    if (command->get_name() == "serve") return;
    command->add_option("--tcp", o->tcp,
                        "The daemon's TCP listener, [ADDRESS:]PORT, instead of the socket");
    command->add_option("--token-file", o->token_file,
                        "The TCP token ($TRUNNION_API_TOKEN, else the daemon's "
                        "STATE_DIR/api_token)");
    command
        ->add_option("--timeout", o->timeout,
                     "Seconds to wait for the daemon's answer (30; 900 for commands that wait "
                     "for the board or a validation)")
        ->check(CLI::PositiveNumber);
    if (command->get_name() == "console") return;
    command->add_flag("--json", o->json_output, "Print the daemon's answer as JSON, for scripts");
  };
  const auto endpoint = [o] {
    return trunnion::host::ApiEndpoint{o->socket, o->tcp, o->token_file, o->timeout};
  };
  const auto client = [o, &status, endpoint](CLI::App* command, std::string method,
                                             std::function<nlohmann::json()> params) {
    command->callback([o, &status, method, params, endpoint] {
      status = trunnion::host::run_client(endpoint(), method,
                                          params ? params() : nlohmann::json::object(), std::cout,
                                          std::cerr, o->json_output);
    });
  };

  CLI::App* serve = app.add_subcommand("serve", "Run the daemon that owns the printer");
  serve->add_option("--profile,-p", o->profile, "Machine profile")
      ->required()
      ->check(CLI::ExistingFile);
  serve->add_flag("--simulate", o->simulate, "The in-process simulated board instead of the port");
  serve->add_option("--sim-speed", o->sim_speed, "Simulated seconds per wall second (--simulate)")
      ->check(CLI::Range(0.01, 1000.0));
  serve->add_option("--port", o->port, "Serial port (the profile's unless given)");
  serve->add_option("--baud", o->baud, "Baud rate (the profile's unless given)");
  serve->add_option("--state-dir", o->state_dir, "Where the job journal lives");
  serve->add_option("--jobs-dir", o->jobs_dir, "print.start and job.list stay inside it");
  serve->add_option("--virtual-port", o->virtual_port,
                    "Create a pty linked here that speaks Marlin to OctoPrint/Printrun");
  serve
      ->add_option("--journal-interval", o->journal_interval,
                   "Seconds between journal syncs while printing (0.5)")
      ->check(CLI::PositiveNumber);
  serve
      ->add_option("--chunk-lines", o->chunk_lines,
                   "Job lines per batch (32): a pause waits for the batch in flight")
      ->check(CLI::Range(1, 4096));
  serve->add_flag("--trace", o->trace, "Log every line to and from the board");
  serve->add_option("--tcp", o->tcp,
                    "Also listen on TCP at [ADDRESS:]PORT (127.0.0.1 unless an address is "
                    "given); clients must send the token first");
  serve->add_option("--token-file", o->token_file,
                    "The TCP token's file ($TRUNNION_API_TOKEN, else STATE_DIR/api_token, "
                    "generated 0600)");
  socket_option(serve);
  serve->callback([o, &status] {
    trunnion::profile::LoadResult loaded = trunnion::profile::load_profile(o->profile);
    if (!loaded.profile) {
      std::cerr << trunnion::format_diagnostics(loaded.errors);
      status = 1;
      return;
    }
    trunnion::host::DaemonOptions options;
    options.profile_path = o->profile;
    options.simulate = o->simulate;
    options.sim_speed = o->sim_speed;
    options.trace = o->trace;
    options.journal_interval_s = o->journal_interval;
    options.chunk_lines = o->chunk_lines;
    if (!o->port.empty()) options.port = o->port;
    if (o->baud) options.baud = o->baud;
    options.socket_path = o->socket;
    options.state_dir = o->state_dir;
    options.jobs_dir = o->jobs_dir;
    if (!o->virtual_port.empty()) options.virtual_port = o->virtual_port;
    if (!o->tcp.empty()) options.tcp = o->tcp;
    if (!o->token_file.empty()) options.tcp_token_file = o->token_file;
    status = trunnion::host::serve(*loaded.profile, options, std::cerr);
  });

  CLI::App* status_command = app.add_subcommand("status", "The daemon's status");
  socket_option(status_command);
  status_command->add_flag("--watch,-w", o->watch, "Keep printing the status as it changes");
  status_command->callback([o, &status, endpoint] {
    status = o->watch
                 ? trunnion::host::watch_status(endpoint(), std::cout, std::cerr, o->json_output)
                 : trunnion::host::run_client(endpoint(), "status.query", nlohmann::json::object(),
                                              std::cout, std::cerr, o->json_output);
  });

  CLI::App* print = app.add_subcommand(
      "print",
      "Start a job on the daemon (a path inside its jobs directory); with --profile, print it "
      "without a daemon on --port");
  socket_option(print);
  print->add_option("job", o->job, "Job, relative to the daemon's jobs directory")->required();
  print->add_option("--profile,-p", o->profile, "Print without a daemon: the machine profile")
      ->check(CLI::ExistingFile);
  print->add_option("--port", o->port, "Without a daemon: the serial port (the profile's)");
  print->add_option("--baud", o->baud, "Without a daemon: the baud rate (the profile's)");
  print->add_option("--state-dir", o->state_dir,
                    "Without a daemon: where the journal lives ($XDG_STATE_HOME/trunnion/print)");
  print->add_flag("--resume", o->resume,
                  "Without a daemon: continue the job the journal holds (after a crash)");
  print->callback([o, &status, endpoint] {
    if (o->profile.empty()) {
      status = trunnion::host::run_client(endpoint(), "print.start", {{"job", o->job}}, std::cout,
                                          std::cerr, o->json_output);
      return;
    }
    trunnion::profile::LoadResult loaded = trunnion::profile::load_profile(o->profile);
    if (!loaded.profile) {
      std::cerr << trunnion::format_diagnostics(loaded.errors);
      status = 1;
      return;
    }
    trunnion::host::PrintRequest request;
    request.profile_path = o->profile;
    request.job = o->job;
    if (!o->port.empty()) request.port = o->port;
    if (o->baud) request.baud = o->baud;
    request.state_dir = o->state_dir;
    request.resume = o->resume;
    request.interrupts = &interrupts;
    request.stdin_fd = ::isatty(STDIN_FILENO) ? STDIN_FILENO : -1;
    request.progress_bar = ::isatty(STDOUT_FILENO);
    std::signal(SIGINT, [](int) { interrupts.fetch_add(1); });
    status = trunnion::host::print_standalone(*loaded.profile, request, std::cout, std::cerr);
  });

  CLI::App* jobs = app.add_subcommand(
      "jobs", "The daemon's jobs directory, each job's validation (valid, planned time, errors)");
  socket_option(jobs);
  client(jobs, "job.list", {});

  CLI::App* validate = app.add_subcommand(
      "validate",
      "Plan a job of the daemon's jobs directory completely, keep the result, so "
      "that print starts it at once");
  socket_option(validate);
  validate->add_option("job", o->job, "Job, relative to the daemon's jobs directory")->required();
  client(validate, "job.validate", [o] { return nlohmann::json{{"job", o->job}}; });

  for (const auto& [name, method, help] :
       {std::tuple{"pause", "print.pause", "Pause the job: park (retract, lift)"},
        std::tuple{"resume", "print.resume",
                   "Resume a paused job, or a job recovered from the journal after a crash"},
        std::tuple{"cancel", "print.cancel", "Cancel the job"},
        std::tuple{"estop", "emergency_stop", "Emergency stop: M112 ahead of everything"},
        std::tuple{"reset", "reset", "Reconnect after an error or an emergency stop"},
        std::tuple{"connect", "connect", "Open the board's port again after it was lost"}}) {
    CLI::App* command = app.add_subcommand(name, help);
    socket_option(command);
    client(command, method, {});
  }

  CLI::App* home = app.add_subcommand("home", "Home the axes (all unless given, e.g. XY)");
  socket_option(home);
  home->add_option("axes", o->axes, "Axes to home");
  client(home, "home", [o] {
    return o->axes.empty() ? nlohmann::json::object() : nlohmann::json{{"axes", o->axes}};
  });

  CLI::App* jog =
      app.add_subcommand("jog", "Move one axis by DIST (mm or degrees), within soft limits");
  socket_option(jog);
  jog->add_option("axis", o->axis, "X, Y, Z, the tilt axis (A or B) or C")->required();
  jog->add_option("distance", o->distance, "mm or degrees")->required();
  jog->add_option("--speed", o->speed, "mm/s or deg/s (a tenth of the joint's limit)");
  jog->add_option("--frame", o->frame, "machine (joints) or part (the tip, X Y Z)")
      ->check(CLI::IsMember({"machine", "part"}));
  client(jog, "jog", [o] {
    nlohmann::json p = {{"axis", o->axis}, {"distance", o->distance}, {"frame", o->frame}};
    if (o->speed > 0) p["speed"] = o->speed;
    return p;
  });

  CLI::App* temp = app.add_subcommand("temp", "Set a heater's target: temp T0|T1|bed C");
  socket_option(temp);
  temp->add_option("heater", o->tool, "T0, T1 or bed")
      ->required()
      ->check(CLI::IsMember({"T0", "T1", "bed"}));
  temp->add_option("celsius", o->celsius, "Target, °C (0 turns it off)")->required();
  temp->add_flag("--wait", o->wait, "Wait until it is reached");
  client(temp, "temperature.set", [o] {
    return nlohmann::json{{"heater", o->tool}, {"target", o->celsius}, {"wait", o->wait}};
  });

  CLI::App* gcode =
      app.add_subcommand("gcode", "Send G-code lines to the board and print the replies");
  socket_option(gcode);
  gcode->add_option("line", o->line, "G-code (lines separated by newlines)")->required();
  client(gcode, "gcode.script", [o] { return nlohmann::json{{"script", o->line}}; });

  CLI::App* console = app.add_subcommand("console", "Interactive prompt for the daemon");
  socket_option(console);
  console->callback([o, &status, endpoint] {
    // Line editing, history and live status on a terminal; plain lines from a pipe.
    status = ::isatty(STDIN_FILENO) && ::isatty(STDOUT_FILENO)
                 ? trunnion::host::run_terminal_console(endpoint(), std::cerr)
                 : trunnion::host::run_console(endpoint(), std::cin, std::cout, std::cerr);
  });
}
