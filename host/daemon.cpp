#include "host/daemon.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/generic/stream_protocol.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <list>
#include <stdexcept>
#include <streambuf>
#include <thread>

#include "drivers/board_profile.hpp"
#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "drivers/marlin_reply.hpp"
#include "hal/clock.hpp"
#include "host/api.hpp"
#include "host/api_methods.hpp"
#include "host/api_server.hpp"
#include "host/api_token.hpp"
#include "host/board_link.hpp"
#include "host/board_op.hpp"
#include "host/board_port.hpp"
#include "host/command_checks.hpp"
#include "host/daemon_gpio.hpp"
#include "host/job_records.hpp"
#include "host/job_validation.hpp"
#include "host/journal.hpp"
#include "host/line_queue.hpp"
#include "host/machine_position.hpp"
#include "host/plan_command.hpp"
#include "host/printer_state.hpp"
#include "host/virtual_port.hpp"
#include "host/virtual_port_session.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"
#include "planner/gcode_writer.hpp"
#include "planner/plan.hpp"
#include "planner/timing.hpp"

namespace trunnion::host {

namespace asio = boost::asio;
using nlohmann::json;
using local = asio::local::stream_protocol;
using generic = asio::generic::stream_protocol;
using tcp = asio::ip::tcp;

std::filesystem::path default_socket_path() {
  if (const char* runtime = std::getenv("XDG_RUNTIME_DIR"); runtime && *runtime) {
    return std::filesystem::path(runtime) / "trunnion" / "trunnion.sock";
  }
  return "/run/trunnion/trunnion.sock";
}

std::filesystem::path default_state_dir() {
  if (const char* state = std::getenv("XDG_STATE_HOME"); state && *state) {
    return std::filesystem::path(state) / "trunnion";
  }
  if (const char* home = std::getenv("HOME"); home && *home) {
    return std::filesystem::path(home) / ".local" / "state" / "trunnion";
  }
  return "/var/lib/trunnion";
}

namespace {

// Steady time scaled by `speed`: the in-process board runs faster than real time while the
// API stays on the wall clock.
class ScaledClock final : public hal::Clock {
 public:
  ScaledClock(asio::io_context& io, double speed) : inner_(io), speed_(speed) {}
  hal::Seconds now() const override { return inner_.now() * speed_; }
  hal::TimerId call_at(hal::Seconds when, std::function<void()> callback) override {
    return inner_.call_at(when / speed_, std::move(callback));
  }
  void cancel(hal::TimerId id) override { inner_.cancel(id); }

 private:
  hal::SteadyClock inner_;
  double speed_;
};

// An ostream buffer that hands each complete line to the queue (blocking while it is full).
class QueueLineBuf final : public std::streambuf {
 public:
  explicit QueueLineBuf(LineQueue& queue) : queue_(queue) {}
  bool cancelled() const { return cancelled_; }

 protected:
  int_type overflow(int_type c) override {
    if (cancelled_) return traits_type::eof();
    if (c == traits_type::eof()) return traits_type::not_eof(c);
    if (c == '\n') {
      if (!queue_.push(std::move(line_))) cancelled_ = true;
      line_.clear();
    } else {
      line_.push_back(static_cast<char>(c));
    }
    return cancelled_ ? traits_type::eof() : c;
  }

 private:
  LineQueue& queue_;
  std::string line_;
  bool cancelled_ = false;
};

// Between the trajectory timing and the writer: `;TIME:<s>` comments with the planned time
// so far, at every layer and every 20 moves, so the daemon can tell progress by planned time.
class TimeMarks final : public planner::MoveSink {
 public:
  TimeMarks(planner::MoveSink& next, std::ostream& out) : next_(next), out_(out) {}
  void layer_started(const planner::Layer& layer) override {
    mark();
    next_.layer_started(layer);
  }
  void move(const planner::Move& move) override {
    next_.move(move);
    time_s_ += move.duration_s;
    if (++moves_ % 20 == 0) mark();
  }
  double time_s() const { return time_s_; }

 private:
  void mark() { out_ << fmt::format(";TIME:{:.3f}\n", time_s_); }
  planner::MoveSink& next_;
  std::ostream& out_;
  double time_s_ = 0.0;
  std::uint64_t moves_ = 0;
};

// One pass of the planner over the whole job into `out`; false with `errors` when it does
// not plan, or when `stop` says so between layers (then `errors` stays empty).
bool plan_pass(const profile::MachineProfile& profile, const std::filesystem::path& job_path,
               std::ostream& out, const std::function<bool()>& stop,
               std::vector<Diagnostic>& errors) {
  PlanRequest request;
  request.job = job_path;
  std::unique_ptr<planner::JobSource> job = open_job(profile, request, errors);
  if (!job) return false;
  planner::GcodeWriter writer(profile, out);
  TimeMarks marks(writer, out);
  planner::TrajectoryTiming timing(profile, marks);
  planner::Planner planner(profile, timing);
  writer.begin(job_path.filename().string());
  planner::Layer layer;
  for (std::size_t i = 0; i < job->layer_count(); ++i) {
    if (stop()) return false;
    if (!job->next(layer, errors) || !planner.plan_layer(layer, errors)) return false;
  }
  if (stop()) return false;
  planner.finish();
  timing.finish();
  writer.end();
  out.flush();
  return true;
}

// The planning thread. Unless the job's record says it validated (job_validation.hpp), the
// whole job is first planned into a sink that only sums time, so that a job that breaks a
// limit in its last layer is refused before the board hears a line of it (the result is
// kept through `keep`); then it is planned (deterministically the same) layer by layer into
// the queue, which holds only a window.
void plan_into(const profile::MachineProfile& profile, std::filesystem::path job_path,
               LineQueue& queue, std::optional<ValidationRecord> validated,
               const std::function<void(ValidationRecord)>& keep,
               const std::function<void(const ValidationRecord&)>& known) {
  if (!validated) {
    validated = validate_job(profile, job_path, [&queue] { return queue.cancelled(); });
    if (!validated) return;  // cancelled
    keep(*validated);
    if (!validated->valid) {
      queue.close(validated->diagnostics);
      return;
    }
  }
  // Known before the first line is queued: progress has its layer count and total time.
  known(*validated);
  QueueLineBuf buffer(queue);
  std::ostream out(&buffer);
  std::vector<Diagnostic> errors;
  if (!plan_pass(
          profile, job_path, out, [&buffer] { return buffer.cancelled(); }, errors)) {
    if (!errors.empty()) {
      std::string text = format_diagnostics(errors);
      while (!text.empty() && text.back() == '\n') text.pop_back();
      queue.close(text);
    }
    return;
  }
  queue.close();
}

double wall_seconds() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

}  // namespace

struct Daemon::Impl {
  Impl(asio::io_context& io_, profile::MachineProfile profile_, DaemonOptions options_,
       std::ostream& log_)
      : io(io_),
        profile(std::move(profile_)),
        options(std::move(options_)),
        log(log_),
        link(io_, profile, board_link_options(profile, options)),
        tracker(board_tracker(profile)),
        vexpected(board_tracker(profile)),
        vport(io_, log_, virtual_port_daemon()),
        api(std::make_unique<ApiServer>(
            io_, log_, api_limits(options),
            [this](ApiConnection& c, const ApiRequest& r, ApiServer::Reply reply) {
              dispatch(r, c, std::move(reply));
            })),
        tick(io_) {
    bind_methods();
    if (const std::vector<std::string> missing = methods.unbound(); !missing.empty()) {
      throw std::logic_error("serve: API methods without a handler: " + missing.front());
    }
  }

  static BoardLinkOptions board_link_options(const profile::MachineProfile& profile,
                                             const DaemonOptions& options) {
    BoardLinkOptions o;
    o.simulate = options.simulate;
    o.port = options.port.value_or(profile.board.port);
    o.baud = options.baud.value_or(profile.board.baud);
    o.simulated_board = options.simulated_board;
    o.keep_simulated_board = profile.board.dialect == profile::Dialect::grblhal;
    return o;
  }

  static ApiServerLimits api_limits(const DaemonOptions& options) {
    ApiServerLimits limits;
    limits.greeting_timeout_s = options.tcp_auth_timeout_s;
    return limits;
  }

  // ---- what runs on the board -------------------------------------------------------------
  struct Op {
    std::string label;
    std::function<std::vector<std::string>()> make;  // the commands, computed when it starts
    std::function<void(const BoardOp&, std::vector<std::string> output)> done;
    bool job_chunk = false;
  };

  struct Job {
    std::filesystem::path path;
    std::unique_ptr<LineQueue> queue;
    std::thread worker;
    std::atomic<std::size_t> layers{0};
    std::atomic<double> planned_total_s{0.0};  // set once the whole job validated
    std::atomic<bool> validated{false};        // layers and planned_total_s are known
    // Heating (HeaterModel): the first M109's target, the estimate of the later ones, how
    // many M109s the job has (its tool changes) and how many the board has finished.
    std::atomic<double> first_target_c{0.0};
    std::atomic<double> later_heating_s{0.0};
    std::atomic<std::uint64_t> heat_ups{0};
    std::uint64_t heat_ups_done = 0;
    std::optional<double> heating_started;  // board time the chunk with the first M109 began
    double first_heating_estimate_s = 0.0;  // for that M109, from the temperature then
    std::optional<double> heating_total_s;  // the whole job's, fixed at its first status
    bool prevalidated = false;              // by its record: no validation pass at start
    double planned_time_s = 0.0;            // planned time of the lines sent
    std::uint64_t lines_sent = 0;
    std::uint64_t lines_acknowledged = 0;
    std::uint64_t lines_hash = fnv1a("");
    // Written to the journal before each batch goes out (write-ahead): the commands that may
    // have reached the board once the batch in flight is counted, and their hash.
    std::uint64_t sent_bound = 0;
    std::uint64_t sent_hash = fnv1a("");
    // A recovered job whose board reset: once the skipped lines check out, the full approach
    // (modes, tool, heat, lift, over, descend, prime) from wherever homing left the head.
    bool approach_after_skip = false;
    // The board kept its modes, tool and heaters (the host died, the board did not): the
    // approach only reheats, lifts, comes over and primes.
    bool approach_board_kept_state = false;
    std::uint64_t layer = 0;
    bool layer_seen = false;
    std::string feature;
    bool pause_requested = false;
    bool parked = false;           // paused, and the park moves were acknowledged
    std::uint64_t skip_lines = 0;  // a recovered job: lines the board already has
    // A recovered job: where the board said it was (M114) when the daemon came back. Lines
    // after the journal's count are skipped while they lead up to it (the journal is synced
    // at an interval, so the board may have taken more than it records).
    std::optional<AxesPosition> board_at;
    // The journal's write-ahead bound: lines after it never reached the board, so matching
    // the board's position stops there.
    std::optional<std::uint64_t> reconcile_bound;
    std::uint64_t skip_reconciled_from = 0;      // the journal's acknowledged lines
    // The journal is a lost link's: lines up to its bound may never have reached the board
    // (their writes failed), so one that moves nothing is sent again, not assumed run.
    bool reconcile_keeps_unmoved = false;
    std::optional<std::uint64_t> expected_hash;  // the journal's hash of the skipped lines
    std::vector<std::string> carry;              // job lines taken from the queue, not sent yet
    std::uint64_t reconciled = 0;
    double started_wall = 0.0;
    ~Job() {
      if (queue) queue->cancel();
      if (worker.joinable()) worker.join();
    }
  };

  asio::io_context& io;
  profile::MachineProfile profile;
  DaemonOptions options;
  std::ostream& log;
  std::uint64_t profile_hash = 0;

  std::unique_ptr<hal::Clock> clock;
  // The serial port, or under --simulate the simulated board (a grbl one kept across
  // reconnects: an alarm it raised is still there after `reset`); `port` is the link's.
  BoardLink link;
  BoardPort* port = nullptr;
  DaemonGpio gpio;  // the profile's e-stop input, runout sensor and PSU relay

  PrinterStateMachine machine;
  GcodePositionTracker tracker;
  std::optional<GcodePositionTracker> parked_at;    // where the job was when it paused
  std::array<std::optional<double>, 3> measured{};  // T0, T1, bed (°C) the board reported
  std::array<double, 3> measured_wall{};            // when it did (wall seconds)
  double last_temperature_poll = -1e9;
  // What every command passes before the wire (command_checks.hpp): the operator's exactly,
  // a job's with room for its rounded words (the planner checked its beads exactly).
  CommandChecker checks{profile};
  CommandChecker job_checks{profile, 0.25};
  // Indices into current_commands of the lines the board refused (an error before its ok).
  std::vector<std::size_t> refused_lines;

  std::deque<Op> ops;
  std::unique_ptr<BoardOp> link_op;  // the operation on the wire, with the dialect's streamer
  std::optional<Op> current;
  std::vector<std::string> current_commands;
  std::vector<std::string> current_output;
  std::vector<std::string> chunk_raw;  // the job lines of the chunk in flight, with comments
  std::unique_ptr<Job> job;
  std::optional<JobJournal> recovered;  // a journal found at start
  AxesPosition connected_at;            // the board's M114 answer when it connected
  std::vector<std::string> board_errors;    // the latest 100 messages
  std::uint64_t board_error_count = 0;      // every one since the daemon started
  std::optional<std::string> board_halted;  // the board's own word that it halted (M112, kill)
  bool board_booted = false;  // Marlin's `start`, grbl's welcome, seen since the port opened
  // grblHAL: its latest status report (state Idle/Run/Hold/Alarm, MPos); lines written in
  // the operation on the wire; its error lock, on after a refused line until an empty line.
  std::optional<drivers::GrblStatus> grbl_status;
  std::uint64_t op_lines_written = 0;
  bool grbl_error_lock = false;
  // A journal was found and the board has no memory of the job: it reset (the banner, or it
  // reports the power-on origin where the journal's position is not). Resume needs homing.
  bool position_lost = false;
  bool feeding_scheduled = false;

  // The virtual serial port.
  GcodePositionTracker vexpected;  // the board once it took the host's lines forwarded
  VirtualPortSession vport;

  // The unix socket, and TCP with options.tcp: listeners, connections, their limits.
  std::unique_ptr<ApiServer> api;
  ApiMethodTable methods;  // what each API method runs (bind_methods)
  asio::steady_timer tick;

  // The journal and the jobs validated before print.start, in the state directory. Made
  // once the options are complete (Daemon's constructor); the validator runs from start().
  std::unique_ptr<JobRecords> records;
  using Lookup = JobRecords::Lookup;

  // ---- state --------------------------------------------------------------------------------
  double now() const { return clock ? clock->now() : 0.0; }
  bool grbl() const { return profile.board.dialect == profile::Dialect::grblhal; }
  // board.heaters: none (grblHAL): nothing heats, so no heater command reaches the board.
  bool no_heaters() const { return profile.board.heaters == profile::Board::Heaters::none; }

  bool event(PrinterEvent e, const std::string& reason) {
    const PrinterState from = machine.state();
    if (!machine.handle(e, reason, wall_seconds())) return false;
    log << "serve: " << describe(machine.history().back()) << std::endl;
    push_status();  // subscribers see every state, however short
    (void)from;
    return true;
  }

  // What the job's M109s still wait for (HeaterModel): the first from the temperature the
  // board reported (less the board time since it began), the later ones from the record's
  // estimate, in proportion to those not finished yet. The first call fixes the job's total.
  double heating_remaining_s(Job& j) const {
    const HeaterModel heater;
    const std::uint64_t n = j.heat_ups.load();
    if (n == 0 || no_heaters()) return 0.0;  // none: nothing here waits for them
    double first = 0.0;
    if (j.heat_ups_done == 0) {
      first = j.heating_started
                  ? std::max(0.0, j.first_heating_estimate_s - (now() - *j.heating_started))
                  : heater.seconds(measured[0].value_or(heater.ambient_c), j.first_target_c);
    }
    const std::uint64_t later_total = n - 1;
    const std::uint64_t later_done =
        std::min(later_total, j.heat_ups_done > 1 ? j.heat_ups_done - 1 : 0);
    const double later = later_total == 0 ? 0.0
                                          : j.later_heating_s.load() *
                                                static_cast<double>(later_total - later_done) /
                                                static_cast<double>(later_total);
    if (!j.heating_total_s) j.heating_total_s = first + later;
    return first + later;
  }

  json status() const {
    const AxesPosition& p = tracker.position();
    const char tilt = tracker.tilt_letter();
    // What the board reported, or "unknown" until it has (after a reset, an e-stop, a
    // refused move, a G28): never a position nobody measured.
    const auto joint = [&](std::size_t k) {
      return tracker.joint_known(k) ? json(p.joints[k]) : json("unknown");
    };
    json position = {{"X", joint(0)}, {"Y", joint(1)},
                     {"Z", joint(2)}, {std::string(1, tilt), joint(3)},
                     {"C", joint(4)}, {"E", tracker.e_known() ? json(p.e) : json("unknown")}};
    json homed_axes = json::array();
    const char letters[5] = {'X', 'Y', 'Z', tilt, 'C'};
    for (std::size_t k = 0; k < 5; ++k) {
      if (tracker.axis_homed(k)) homed_axes.push_back(std::string(1, letters[k]));
    }
    json temps = json::object();
    const char* names[3] = {"T0", "T1", "bed"};
    if (no_heaters()) temps = nullptr;  // absent: status says `heaters: none`
    const std::array<double, 3> targets = {tracker.hotend_targets()[0], tracker.hotend_targets()[1],
                                           tracker.bed_target()};
    for (int i = 0; i < 3 && !no_heaters(); ++i) {
      const std::size_t k = static_cast<std::size_t>(i);
      temps[names[i]] = {
          {"target", targets[k]},
          {"actual", measured[k] ? json(*measured[k]) : json(nullptr)},
          {"age_s",
           measured[k] ? json(std::max(0.0, wall_seconds() - measured_wall[k])) : json(nullptr)}};
    }
    json transitions = json::array();
    const auto& h = machine.history();
    for (std::size_t i = h.size() > 8 ? h.size() - 8 : 0; i < h.size(); ++i) {
      transitions.push_back(describe(h[i]));
    }
    json out = {{"state", state_name(machine.state())},
                {"reason", machine.reason()},
                {"transitions", transitions},
                {"position", position},
                {"position_known", tracker.position_known()},
                {"tool", tracker.tool()},
                {"temperatures", temps},
                {"heaters", no_heaters() ? "none" : "board"},
                {"homed", tracker.homed()},
                {"homed_axes", homed_axes},
                {"board_errors", board_error_count},
                {"board_halted", board_halted ? json(*board_halted) : json(nullptr)}};
    if (grbl()) {
      // grbl's own word: Idle, Run, Hold:0, Alarm (locked until homed or `$X`).
      out["board_state"] = grbl_status ? json(grbl_status->state) : json(nullptr);
    }
    if (!gpio.lines().empty()) {
      out["gpio"] = {{"lines", gpio.lines()}, {"estop_latched", gpio.estop_latched()}};
    }
    if (job) {
      const std::size_t layers = job->layers.load();
      const bool planned = job->queue->closed() && !job->queue->error();
      json j = {{"path", job->path.string()},
                {"lines_sent", job->lines_sent},
                {"lines_acknowledged", job->lines_acknowledged},
                {"layer", job->layer_seen ? job->layer + 1 : 0},
                {"layers", layers},
                {"feature", job->feature},
                {"tool", tracker.tool()},
                {"planning", planned                 ? "done"
                             : job->validated.load() ? "running"
                                                     : "validating"},
                {"validation", job->prevalidated       ? "pre-validated"
                               : job->validated.load() ? "validated at start"
                                                       : "validating"},
                {"parked", job->parked}};
      if (layers > 0) {
        const double fraction =
            static_cast<double>(job->layer_seen ? job->layer : 0) / static_cast<double>(layers);
        j["percent_by_layer"] = 100.0 * fraction;
      }
      j["planned_time_s"] = job->planned_time_s;
      const double total = job->planned_total_s.load();
      if (job->validated.load() && total > 0) {
        // Once validated, the trajectory's own time and the heating estimate say how far
        // along and how long to go.
        const double heating = heating_remaining_s(*job);
        const double heating_total = job->heating_total_s.value_or(heating);
        const double motion_left = std::max(0.0, total - job->planned_time_s);
        j["planned_total_s"] = total;
        j["heating_s"] = heating;
        j["heating_total_s"] = heating_total;
        const double done = job->planned_time_s + std::max(0.0, heating_total - heating);
        j["percent"] = 100.0 * std::min(1.0, done / (total + heating_total));
        j["eta_s"] = motion_left + heating;
      } else if (layers > 0) {
        j["percent"] = j["percent_by_layer"];
      }
      out["job"] = j;
    } else {
      out["job"] = nullptr;
    }
    if (recovered) {
      out["recovered"] = {{"job", recovered->job},
                          {"resumes_after_line",
                           position_lost ? recovered->lines_sent : recovered->lines_acknowledged},
                          {"layer", recovered->layer + 1},
                          {"position_lost", position_lost},
                          {"needs_homing", position_lost && !tracker.homed()}};
    } else {
      out["recovered"] = nullptr;
    }
    return out;
  }

  // ---- the board link -----------------------------------------------------------------------
  bool open_board(std::string& error) {
    board_halted.reset();
    board_booted = false;
    if (!clock && options.simulate) clock = std::make_unique<ScaledClock>(io, options.sim_speed);
    if (!clock) clock = std::make_unique<hal::SteadyClock>(io);
    port = link.open(*clock, error);
    if (!port) return false;
    port->start([this](std::string_view line) { on_board_line(line); }, [this] { on_link_lost(); });
    port->before_write([this](std::string_view bytes) { before_board_write(bytes); });
    return true;
  }

  // Write-ahead: before a job line goes to the board, the journal says it may have (no fsync:
  // a process crash keeps it; the periodic synced write covers a power loss). Job command i
  // of a batch is line N(i+1): line 0 is the streamer's M110; a resent line raises nothing.
  void before_board_write(std::string_view bytes) {
    if (!job || !current || !current->job_chunk) return;
    if (grbl()) {
      // grbl's lines carry no number: each newline ends one (realtime bytes have none).
      op_lines_written += static_cast<std::uint64_t>(std::count(bytes.begin(), bytes.end(), '\n'));
      raise_sent_bound(op_lines_written);
      return;
    }
    std::uint64_t highest = 0;
    for (std::size_t at = 0; at < bytes.size();) {
      const std::size_t end = std::min(bytes.find('\n', at), bytes.size());
      const std::string_view line = bytes.substr(at, end - at);
      at = end + 1;
      if (line.empty() || line[0] != 'N') continue;
      std::uint64_t n = 0;
      for (std::size_t k = 1; k < line.size() && line[k] >= '0' && line[k] <= '9'; ++k) {
        n = n * 10 + static_cast<std::uint64_t>(line[k] - '0');
      }
      highest = std::max(highest, n);
    }
    raise_sent_bound(highest);
  }

  // The first `lines` commands of the batch in flight may have reached the board.
  void raise_sent_bound(std::uint64_t lines) {
    const std::uint64_t written = std::min<std::uint64_t>(lines, current_commands.size());
    const std::uint64_t bound = job->lines_acknowledged + written;
    if (bound <= job->sent_bound) return;
    for (std::uint64_t i = job->sent_bound - job->lines_acknowledged; i < written; ++i) {
      job->sent_hash = fnv1a(current_commands[i] + "\n", job->sent_hash);
    }
    job->sent_bound = bound;
    records->write_sent_bound(job->sent_bound, job->sent_hash);
  }

  void on_board_line(std::string_view line) {
    if (current) current_output.emplace_back(line);
    if (grbl()) {
      on_grbl_line(line);
      return;
    }
    tracker.take_m114(line);
    const drivers::MarlinReply reply = drivers::parse_marlin_reply(line);
    // An error about a command comes before its ok: it is the oldest line not confirmed.
    if (reply.kind == drivers::ReplyKind::error && current && link_op) {
      refused_lines.push_back(link_op->confirmed_lines());
    }
    if (reply.temperatures || reply.kind == drivers::ReplyKind::temperature) {
      parse_temperatures(line);
    }
    if (line == "start") {
      board_booted = true;
      if (recovered && !position_lost) note_position_lost("its boot banner (`start`)");
      // Not from inside the session's callback: the streamer sends nothing more meanwhile.
      if (job) asio::post(io, [this] { on_board_reset_under_job(); });
    }
    if (line.rfind("Error:", 0) == 0 && reply.halted) {
      board_halted = std::string(line);
    }
  }

  // grblHAL's replies: its status reports say what state it is in (an alarm locks it until
  // it is homed: nothing counts as homed then), an ALARM:N lost the position, the banner says
  // it reset (which also ends its error lock).
  void on_grbl_line(std::string_view line) {
    const drivers::GrblReply reply = drivers::parse_grbl_reply(line);
    if (reply.kind == drivers::GrblReplyKind::status) {
      grbl_status = reply.status;
      if (reply.status.state.rfind("Alarm", 0) == 0) tracker.forget_homing();
    } else if (reply.kind == drivers::GrblReplyKind::alarm) {
      forget_board_state();
      board_halted = std::string(line);
      if (grbl_status) grbl_status->state = "Alarm";
    } else if (reply.kind == drivers::GrblReplyKind::welcome) {
      board_booted = true;
      grbl_error_lock = false;
      if (recovered && !position_lost) note_position_lost("its welcome banner");
    }
  }

  void parse_temperatures(std::string_view line) {
    const auto value = [&](std::string_view key) -> std::optional<double> {
      std::size_t at = 0;
      while ((at = line.find(key, at)) != std::string_view::npos) {
        if (at == 0 || line[at - 1] == ' ') {
          const std::string rest(line.substr(at + key.size()));
          char* end = nullptr;
          const double v = std::strtod(rest.c_str(), &end);
          if (end != rest.c_str()) return v;
        }
        at += key.size();
      }
      return std::nullopt;
    };
    const double at = wall_seconds();
    const auto take = [&](std::size_t k, std::optional<double> v) {
      if (!v) return;
      measured[k] = v;
      measured_wall[k] = at;
    };
    if (auto t0 = value("T0:"))
      take(0, t0);
    else
      take(0, value("T:"));
    take(1, value("T1:"));
    take(2, value("B:"));
  }

  // The temperatures are at most a second old: a board that reports them unasked (M109's
  // progress, M155) is not asked; one that does not gets an M105 between operations.
  void poll_temperatures() {
    if (no_heaters()) return;
    const PrinterState s = machine.state();
    if (!port || !port->is_open() || s == PrinterState::disconnected ||
        s == PrinterState::connecting || s == PrinterState::error || s == PrinterState::e_stopped) {
      return;
    }
    const double wall = wall_seconds();
    const double newest = *std::max_element(measured_wall.begin(), measured_wall.end());
    if (wall - newest < 1.0 || wall - last_temperature_poll < 1.0) return;
    if (std::any_of(ops.begin(), ops.end(), [](const Op& o) { return o.label == "temperatures"; }))
      return;
    last_temperature_poll = wall;
    Op poll;
    poll.label = "temperatures";
    poll.make = [] { return std::vector<std::string>{"M105"}; };
    ops.push_back(std::move(poll));
    run_next();
  }

  // The board's position, asked again: after it refused a move or homed (M114).
  void queue_position_read() {
    if (std::any_of(ops.begin(), ops.end(), [](const Op& o) { return o.label == "position"; }))
      return;
    Op read;
    read.label = "position";
    read.make = [] { return std::vector<std::string>{"M114"}; };
    ops.push_front(std::move(read));
  }

  // Nothing the board knew before holds (a reset, an e-stop, a lost link, a new connection).
  void forget_board_state() {
    tracker.forget_position();
    tracker.forget_homing();
  }

  void on_link_lost() {
    abandon_session();
    ops.clear();
    if (job) {
      // The job becomes a recovered one, as after a crash: once the board is back
      // (`connect`), resume continues from what it ran. Its journal says the link went.
      write_journal(true, /*link_lost=*/true);
      drop_job();
      parked_at.reset();
      position_lost = false;
      load_journal();
    }
    forget_board_state();
    event(PrinterEvent::link_lost, "the link to the board was lost");
  }

  // The board rebooted under a job: it lost its position, modes, tool, heaters and every line
  // it had not confirmed (a line's ok comes once it ran). The job stops and becomes a
  // recovered one that continues after the confirmed lines once the board is homed.
  void on_board_reset_under_job() {
    if (!job) return;
    abandon_session();  // the batch in flight counts what the board confirmed
    ops.clear();
    const std::uint64_t confirmed = job->lines_acknowledged;
    job->sent_bound = confirmed;
    job->sent_hash = job->lines_hash;
    records->write_sent_bound(job->sent_bound, job->sent_hash);
    write_journal();
    drop_job();
    parked_at.reset();
    position_lost = false;
    load_journal();
    forget_board_state();
    if (recovered) note_position_lost("its boot banner (`start`) during the job");
    event(PrinterEvent::fault,
          fmt::format("the board reset during the job (it printed `start`) after it confirmed {} "
                      "lines: `trunnion reset`, `trunnion home`, then `trunnion resume` "
                      "continues with line {}",
                      confirmed, confirmed + 1));
  }

  void connect() {
    event(PrinterEvent::connect, options.simulate ? "the simulated board" : "the serial port");
    forget_board_state();
    std::string error;
    if (!open_board(error)) {
      event(PrinterEvent::fault, error);
      return;
    }
    Op hello;
    hello.label = "connect";
    hello.make = [] { return std::vector<std::string>{"M105", "M114"}; };
    hello.done = [this](const BoardOp& s, std::vector<std::string>) {
      if (s.state() == drivers::StreamState::done) {
        connected_at = tracker.position();
        if (recovered && !position_lost) {
          const auto at_origin = [](const std::array<double, 5>& p, double e) {
            return std::all_of(p.begin(), p.end(), [](double v) { return v == 0.0; }) && e == 0.0;
          };
          if (board_booted) {
            note_position_lost("its boot banner (`start`)");
          } else if (at_origin(connected_at.joints, connected_at.e) &&
                     // At the origin after job lines went to it: taken as reset, even if
                     // none had moved it yet (then homing is merely one too many).
                     (!at_origin(recovered->position, recovered->e) || recovered->lines_sent > 0)) {
            note_position_lost(std::string(grbl() ? "its status report" : "M114") +
                               " at the power-on origin, not where the journal's lines left it");
          }
        }
        // grbl may be in the error lock of a line sent before; an empty line ends it, sent
        // now that the board is idle and every answer of those lines has come.
        if (grbl()) grbl_error_lock = true;
        event(PrinterEvent::connected, "the board answered");
      } else {
        event(PrinterEvent::fault, "no answer from the board: " + s.failure());
      }
    };
    ops.push_front(std::move(hello));
    run_next();
  }

  // ---- operations ---------------------------------------------------------------------------
  void abandon_session() {
    if (port) port->detach();
    if (current && link_op) {
      // Whoever waits for the operation hears that it was cut short.
      link_op->abandon();
      Op op = std::move(*current);
      current.reset();
      if (op.done) op.done(*link_op, {});
    }
    // Never called from inside the session's own callbacks: it can go now (its pending
    // write completes into nothing, its read was dropped by detach()).
    link_op.reset();
    current.reset();
    chunk_raw.clear();
  }

  void run_next() {
    if (current || !port || !port->is_open()) return;
    if (grbl_error_lock && machine.state() != PrinterState::e_stopped) {
      // grbl refuses every G-code line after an error until an empty line: that first
      // (nothing follows an e-stop's Ctrl-X, though; its reset ends the lock anyway).
      Op unlock;
      unlock.label = "unlock";
      unlock.make = [] { return std::vector<std::string>{""}; };
      unlock.done = [this](const BoardOp& s, std::vector<std::string>) {
        if (s.state() == drivers::StreamState::done) grbl_error_lock = false;
      };
      start_op(std::move(unlock));
      return;
    }
    if (ops.empty()) {
      if (job && machine.state() == PrinterState::printing && !job->pause_requested) {
        feed_job();
      }
      return;
    }
    Op op = std::move(ops.front());
    ops.pop_front();
    start_op(std::move(op));
  }

  void start_op(Op op) {
    current_commands = op.make();
    current_output.clear();
    refused_lines.clear();
    op_lines_written = 0;
    // Timeouts in wall seconds: the simulated board's clock runs sim_speed times faster.
    const double scale = options.simulate ? options.sim_speed : 1.0;
    if (grbl()) {
      drivers::GrblStreamerConfig config = drivers::grbl_streamer_config(profile);
      config.reply_timeout_s = 5.0 * scale;
      config.status_interval_s = 0.1 * scale;
      if (!op.job_chunk) current_commands = grbl_commands(current_commands, config);
      link_op = BoardOp::grbl(current_commands, config, *port, *clock);
    } else {
      drivers::StreamerConfig config = drivers::streamer_config(profile);
      config.reply_timeout_s = 5.0 * scale;
      // A job stops at a line the board refused or did not know; a script runs to its end
      // and its reply lists the errors.
      config.stop_on_board_error = op.job_chunk;
      link_op = BoardOp::line_protocol(current_commands, config, *port, *clock);
    }
    current = std::move(op);
    if (options.trace) {
      link_op->trace([this](char direction, hal::Seconds t, std::string_view text) {
        log << fmt::format("serve: {:.3f} {} {}", t, direction, text) << std::endl;
      });
    }
    port->attach();
    link_op->start([this] {
      // Inside the session's callback: finish from the loop.
      asio::post(io, [this] { finish_op(); });
    });
  }

  // The daemon's own commands as grbl takes them: no heater or temperature command (it has
  // no heaters), and an M114 becomes the status report asked for once the lines before it
  // ran (`?` until grbl is no longer moving: its MPos is where they left the axes).
  std::vector<std::string> grbl_commands(const std::vector<std::string>& commands,
                                         drivers::GrblStreamerConfig& config) const {
    std::vector<std::string> out;
    for (const std::string& c : commands) {
      const std::string code = gcode_code(c);
      if (code == "M114") {
        config.status_at_end = true;
        continue;
      }
      if (code == "M105" || code == "M104" || code == "M109" || code == "M140" || code == "M190") {
        continue;
      }
      out.push_back(c);
    }
    // Nothing to send (a cancel's heaters off): the status report, so the stream ends.
    if (out.empty()) config.status_at_end = true;
    return out;
  }

  void finish_op() {
    if (!current || !link_op || !link_op->finished()) return;
    Op op = std::move(*current);
    current.reset();
    port->detach();
    const std::vector<std::string> output = std::move(current_output);
    const std::unique_ptr<BoardOp> done_op = std::move(link_op);
    if (grbl()) refused_lines = done_op->refused_lines();
    // What the board took (its ok without an error before it) moved the axes, whether or not
    // the rest failed; after a refusal or a G28 only its M114 answer (grbl: the status
    // report) says where they are.
    const bool read =
        follow_board(tracker, current_commands, done_op->confirmed_lines(), refused_lines);
    if (const std::optional<drivers::GrblStatus> at = done_op->final_status()) {
      tracker.take_machine_position(at->machine_position);
      if (at->state.rfind("Alarm", 0) == 0) tracker.forget_homing();
    }
    if (read && !tracker.position_known()) queue_position_read();
    // grbl ends a stream at a refused line; for the operator's commands that is an answer
    // (as Marlin's error is), not a fault of the printer.
    const bool operator_refusal = grbl() && !op.job_chunk && !refused_lines.empty();
    if (grbl() && !refused_lines.empty()) grbl_error_lock = true;
    refused_lines.clear();
    board_error_count += done_op->board_error_count();
    for (const std::string& e : done_op->board_errors()) {
      board_errors.push_back(e);
      if (board_errors.size() > 100) board_errors.erase(board_errors.begin());  // the latest
    }
    if (op.done) op.done(*done_op, output);
    if (done_op->state() == drivers::StreamState::failed && !operator_refusal &&
        machine.state() != PrinterState::e_stopped) {
      event(PrinterEvent::fault, op.label + ": " + done_op->failure());
      drop_job();
      ops.clear();
    }
    run_next();
  }

  void queue_op(std::string label, std::vector<std::string> commands,
                std::function<void(const BoardOp&, std::vector<std::string>)> done) {
    Op op;
    op.label = std::move(label);
    op.make = [commands = std::move(commands)] { return commands; };
    op.done = std::move(done);
    ops.push_back(std::move(op));
    run_next();
  }

  // ---- the job ------------------------------------------------------------------------------
  void feed_job() {
    std::vector<std::string> raw;
    if (!job->carry.empty()) {
      raw = std::move(job->carry);
      job->carry.clear();
    } else {
      raw = job->queue->take(options.chunk_lines);
    }
    if (raw.empty()) {
      if (const auto error = job->queue->error()) {
        event(PrinterEvent::fault, "planning failed: " + *error);
        drop_job();
        return;
      }
      if (job->queue->drained()) {
        event(PrinterEvent::finish,
              fmt::format("{} lines of {} printed", job->lines_acknowledged, job->path.string()));
        write_journal();
        remove_journal();
        drop_job();
        return;
      }
      // The planner is behind: look again shortly.
      if (!feeding_scheduled) {
        feeding_scheduled = true;
        auto timer = std::make_shared<asio::steady_timer>(io, std::chrono::milliseconds(5));
        timer->async_wait([this, timer](const boost::system::error_code&) {
          feeding_scheduled = false;
          run_next();
        });
      }
      return;
    }
    std::vector<std::string> commands;
    std::optional<GcodePositionTracker> expected;
    for (std::string& line : raw) {
      if (line.rfind(";TIME:", 0) == 0) {
        job->planned_time_s = std::strtod(line.c_str() + 6, nullptr);
        continue;
      }
      if (line.rfind(";LAYER:", 0) == 0) {
        job->layer = std::strtoull(line.c_str() + 7, nullptr, 10);
        job->layer_seen = true;
        const auto space = line.rfind(' ');
        job->feature = space == std::string::npos ? "" : line.substr(space + 1);
      }
      std::string command(drivers::gcode_command(line));
      if (command.empty()) continue;
      if (job->skip_lines > 0 || job->board_at) {  // recovered: the board may have it
        bool skip = job->skip_lines > 0;
        if (skip) {
          --job->skip_lines;
          if (job->skip_lines == 0 && job->expected_hash) {
            tracker.feed(command);
            job->lines_hash = fnv1a(command + "\n", job->lines_hash);
            ++job->lines_acknowledged;
            ++job->lines_sent;
            if (job->lines_hash != *job->expected_hash) {
              event(PrinterEvent::fault,
                    "the job's G-code differs from the journal's (the job "
                    "or the planner changed); not resumed");
              drop_job();
              return;
            }
            if (job->approach_after_skip) {
              job->approach_after_skip = false;
              const bool kept = job->approach_board_kept_state;
              log << fmt::format(
                         "serve: the board ran the first {} lines before {}; approaching and "
                         "continuing with line {}",
                         job->lines_acknowledged,
                         kept ? "the daemon stopped while the job was paused" : "it reset",
                         job->lines_acknowledged + 1)
                  << std::endl;
              job->carry.assign(std::make_move_iterator(raw.begin() + (&line - raw.data()) + 1),
                                std::make_move_iterator(raw.end()));
              recovery_approach(/*board_reset=*/!kept);
              return;
            }
            continue;
          }
        } else if (!same_position(tracker.position(), *job->board_at)) {
          if (job->reconcile_bound && job->lines_acknowledged >= *job->reconcile_bound) {
            // Past the write-ahead bound no line reached the board, and its position matched
            // none before it: which line it stopped at is unknown. Not guessed.
            event(PrinterEvent::fault,
                  fmt::format("not resumed: the board's position (M114 X{} Y{} Z{}) matches no "
                              "line of the job between the journal's {} and the {} that may "
                              "have reached it; check the part, then home and start again",
                              job->board_at->joints[0], job->board_at->joints[1],
                              job->board_at->joints[2], job->skip_reconciled_from,
                              *job->reconcile_bound));
            drop_job();
            return;
          } else {
            skip = true;
            if (++job->reconciled > 100000) {
              event(PrinterEvent::fault,
                    "the board's position (M114) matches no line of the job after the journal's");
              drop_job();
              return;
            }
          }
        } else if (job->reconcile_bound && job->lines_acknowledged < *job->reconcile_bound &&
                   !job->reconcile_keeps_unmoved) {
          // At the board's position: a line that moves nothing (a tool change, a heater) and
          // was written before the daemon died ran there too (the board drained its buffer).
          GcodePositionTracker after = tracker;
          after.feed(command);
          skip = same_position(after.position(), *job->board_at);
        }
        if (skip) {
          tracker.feed(command);
          job->lines_hash = fnv1a(command + "\n", job->lines_hash);
          ++job->lines_acknowledged;
          ++job->lines_sent;
          continue;
        }
        // The board has every line before this one: approach, then continue from here.
        job->board_at.reset();
        log << fmt::format(
                   "serve: the board has the first {} lines ({} past the journal); "
                   "approaching and continuing with line {}: {}",
                   job->lines_acknowledged, job->reconciled, job->lines_acknowledged + 1, command)
            << std::endl;
        job->carry.assign(std::make_move_iterator(raw.begin() + (&line - raw.data())),
                          std::make_move_iterator(raw.end()));
        recovery_approach();
        return;
      }
      // Checked from where the board is once it took the lines before (command_checks.hpp).
      if (!expected) expected = tracker;
      if (const std::string why = job_checks.check_and_follow(command, *expected); !why.empty()) {
        event(PrinterEvent::fault,
              fmt::format("{}: planned line {} ({}): {}; the job stops before the board hears it",
                          job->path.string(), job->lines_sent + commands.size() + 1, command, why));
        drop_job();
        return;
      }
      commands.push_back(std::move(command));
    }
    if (commands.empty()) {
      asio::post(io, [this] { run_next(); });
      return;
    }
    job->lines_sent += commands.size();
    job->sent_bound = job->lines_acknowledged;  // raised by before_board_write()
    if (job->heat_ups_done == 0 && !job->heating_started &&
        std::any_of(commands.begin(), commands.end(),
                    [](const std::string& c) { return c.rfind("M109", 0) == 0; })) {
      job->heating_started = now();
      job->first_heating_estimate_s =
          HeaterModel{}.seconds(measured[0].value_or(HeaterModel{}.ambient_c), job->first_target_c);
    }
    job->sent_hash = job->lines_hash;
    Op op;
    op.label = "job";
    op.job_chunk = true;
    op.make = [commands] { return commands; };
    op.done = [this](const BoardOp& s, std::vector<std::string>) {
      if (!job) return;
      const std::size_t taken = std::min(s.confirmed_lines(), current_commands.size());
      for (std::size_t i = 0; i < taken; ++i) {
        job->lines_hash = fnv1a(current_commands[i] + "\n", job->lines_hash);
        if (current_commands[i].rfind("M109", 0) == 0) ++job->heat_ups_done;
      }
      job->lines_acknowledged += taken;
      maybe_write_journal();
    };
    start_op(std::move(op));
  }

  static bool same_position(const AxesPosition& a, const AxesPosition& b) {
    for (std::size_t k = 0; k < 5; ++k) {
      if (std::abs(a.joints[k] - b.joints[k]) > 2e-3) return false;
    }
    return std::abs(a.e - b.e) <= 2e-3;
  }

  void note_position_lost(const std::string& how) {
    position_lost = true;
    log << fmt::format(
               "serve: the board reset since the journal was written ({}): its position, modes "
               "and heaters are lost. Home it (`trunnion home`); `trunnion resume` then "
               "continues after line {}, approaching from home, reheating and priming",
               how, recovered->lines_sent)
        << std::endl;
    push_status();
  }

  // After a crash: lift, rotate, descend over the point the board stopped at; reheat; prime.
  // After a board reset too (`board_reset`): first the modes, tool and heaters it forgot.
  void recovery_approach(bool board_reset = false) {
    Op approach;
    approach.label = "recover";
    approach.make = [this, board_reset] {
      std::vector<std::string> c;
      if (board_reset) {
        c.push_back("G21");
        // A board boots with T0 active.
        if (tracker.tool() != 0) c.push_back(fmt::format("T{}", tracker.tool()));
      }
      // The approach's feeds are per minute; G93 again below where the dialect prints in it.
      // Klipper knows neither word: its F is always a speed.
      const profile::Dialect dialect = profile.board.dialect;
      const bool inverse_time = profile::has_inverse_time(dialect);
      if (dialect != profile::Dialect::klipper && (board_reset || inverse_time)) {
        c.push_back("G94");
      }
      // Heaters the board may have turned off since (a shutdown, a reset): heated again.
      if (tracker.bed_target() > 0) {
        c.push_back(fmt::format("M190 S{}", planner::format_number(tracker.bed_target(), 1)));
      }
      const auto targets = tracker.hotend_targets();
      for (int t = 0; t < 2; ++t) {
        if (targets[static_cast<std::size_t>(t)] > 0) {
          // Word order unlike the planner's, so the board log tells them apart.
          c.push_back(fmt::format("M109 T{} S{}", t,
                                  planner::format_number(targets[static_cast<std::size_t>(t)], 1)));
        }
      }
      const double z_max = profile.limits.joint[2].max;
      const double lifted = std::min(tracker.position().joints[2] + options.park_lift_mm,
                                     std::isfinite(z_max) ? z_max : 1e9);
      c.push_back("G90");
      // From home (a reset board) the head may be far above: there at travel speed.
      const double lift_feed = board_reset ? 60.0 * std::min(profile.feeds.travel_mm_s,
                                                             profile.limits.joint[2].max_velocity)
                                           : 600.0;
      c.push_back(fmt::format("G1 Z{} F{}", planner::format_number(lifted, 3),
                              planner::format_number(lift_feed, 0)));
      for (std::string& u :
           unpark_commands(profile, tracker, options.park_retract_mm, options.park_lift_mm)) {
        c.push_back(std::move(u));
      }
      if (inverse_time) c.push_back("G93");
      return c;
    };
    ops.push_front(std::move(approach));
    asio::post(io, [this] { run_next(); });
  }

  void drop_job() {
    if (!job) return;
    job->queue->cancel();
    // Joining waits at most for the layer being planned.
    job.reset();
  }

  // ---- the journal --------------------------------------------------------------------------
  void maybe_write_journal() {
    if (records->journal_due()) write_journal();
  }

  void write_journal(bool sync = true, bool link_lost = false) {
    if (!job) return;
    JobJournal j;
    j.job = job->path.string();
    j.profile_hash = profile_hash;
    j.lines_hash = job->lines_hash;
    j.lines_acknowledged = job->lines_acknowledged;
    j.lines_executed = job->lines_acknowledged;
    const bool ahead = job->sent_bound > job->lines_acknowledged;
    j.lines_sent = ahead ? job->sent_bound : job->lines_acknowledged;
    j.sent_hash = ahead ? job->sent_hash : job->lines_hash;
    const GcodePositionTracker& at = parked_at ? *parked_at : tracker;
    j.position = at.position().joints;
    j.e = at.position().e;
    j.feed = at.feed_rate();
    j.tool = at.tool();
    j.relative_e = at.relative_extrusion();
    j.targets = {at.hotend_targets()[0], at.hotend_targets()[1], at.bed_target()};
    j.state = std::string(state_name(machine.state()));
    if (link_lost && machine.state() == PrinterState::printing) j.state = "disconnected";
    j.layer = job->layer;
    records->write_journal(j, sync);
  }

  void remove_journal() { records->remove_journal(); }

  void load_journal() {
    if (std::optional<JobJournal> j = records->load_journal()) recovered = j;
  }

  // ---- API dispatch -------------------------------------------------------------------------
  using Reply = std::function<void(json)>;

  bool ready() const { return accepts_commands(machine.state()); }

  json refuse(const ApiRequest& r, const std::string& why) const {
    return api_error(r.id, ApiError::refused,
                     fmt::format("{}: refused while {}{}", r.method, state_name(machine.state()),
                                 why.empty() ? "" : "; " + why));
  }

  void script_op(const ApiRequest& r, std::string label, std::vector<std::string> commands,
                 Reply reply, std::function<void(bool)> after = {}) {
    queue_op(
        std::move(label), std::move(commands),
        [id = r.id, reply, after](const BoardOp& s, std::vector<std::string> output) {
          const bool ok = s.state() == drivers::StreamState::done && s.board_errors().empty();
          if (after) after(ok);
          if (!ok) {
            std::string message = s.state() == drivers::StreamState::done ? std::string()
                                  : s.failure().empty() ? "interrupted (emergency stop)"
                                                        : s.failure();
            for (const std::string& e : s.board_errors()) {
              message += (message.empty() ? "" : "; ") + e;
            }
            reply(api_error(id, ApiError::failed, message));
            return;
          }
          json lines = json::array();
          for (const std::string& line : output) {
            if (line.rfind("ok", 0) != 0 || line.find("T:") != std::string::npos) {
              lines.push_back(line);
            }
          }
          reply(api_result(id, {{"ok", true}, {"output", lines}}));
        });
  }

  // A job named by a client: inside the jobs directory, and nothing it would read outside.
  std::optional<std::filesystem::path> requested_job(const std::string& requested,
                                                     std::string& error) const {
    std::optional<std::filesystem::path> path = job_path_inside(options.jobs_dir, requested, error);
    if (!path) return std::nullopt;
    if (const auto outside = job_leaves_jobs_dir(options.jobs_dir, *path)) {
      error = *outside;
      return std::nullopt;
    }
    return path;
  }

  void dispatch(const ApiRequest& r, ApiConnection& connection, Reply reply) {
    methods.dispatch(r, connection, std::move(reply));
  }

  // Each method of api_method_list() and its handler; docs/api.md describes them.
  using Handler = void (Impl::*)(const ApiRequest&, ApiConnection&, Reply);
  void bind_methods() {
    static const std::pair<const char*, Handler> handlers[] = {
        {"info", &Impl::api_info},
        {"status.query", &Impl::api_status_query},
        {"status.subscribe", &Impl::api_status_subscribe},
        {"status.unsubscribe", &Impl::api_status_unsubscribe},
        {"gcode.script", &Impl::api_gcode_script},
        {"print.start", &Impl::api_print_start},
        {"print.pause", &Impl::api_print_pause},
        {"print.resume", &Impl::api_print_resume},
        {"print.cancel", &Impl::api_print_cancel},
        {"jog", &Impl::api_jog},
        {"home", &Impl::api_home},
        {"temperature.set", &Impl::api_temperature_set},
        {"emergency_stop", &Impl::api_emergency_stop},
        {"reset", &Impl::api_reset},
        {"connect", &Impl::api_connect},
        {"gpio.trip", &Impl::api_gpio_trip},
        {"job.list", &Impl::api_job_list},
        {"job.validate", &Impl::api_job_validate},
        {"auth", &Impl::api_auth},
    };
    for (const auto& [name, handler] : handlers) {
      methods.on(name, [this, h = handler](const ApiRequest& r, ApiConnection& c, Reply reply) {
        (this->*h)(r, c, std::move(reply));
      });
    }
  }

  void api_print_start(const ApiRequest& r, ApiConnection&, Reply reply) { start_print(r, reply); }
  void api_print_resume(const ApiRequest& r, ApiConnection&, Reply reply) { resume(r, reply); }

  void api_info(const ApiRequest& r, ApiConnection&, Reply reply) {
    reply(api_result(r.id, {{"name", "trunnion"},
                            {"profile", profile.name},
                            {"tilt_letter", std::string(1, profile::tilt_letter(profile))},
                            {"simulated", options.simulate},
                            {"socket", options.socket_path.string()},
                            {"jobs_dir", options.jobs_dir.string()},
                            {"methods", api_methods()}}));
  }

  void api_auth(const ApiRequest& r, ApiConnection&, Reply reply) {
    // Already authenticated: over TCP by an earlier auth, on the unix socket by its mode.
    reply(api_result(r.id, {{"authenticated", true}}));
  }

  void api_status_query(const ApiRequest& r, ApiConnection&, Reply reply) {
    reply(api_result(r.id, status()));
  }

  void api_status_subscribe(const ApiRequest& r, ApiConnection& connection, Reply reply) {
    connection.subscribed = true;
    connection.last_status = status();
    reply(api_result(r.id, connection.last_status));
  }

  void api_status_unsubscribe(const ApiRequest& r, ApiConnection& connection, Reply reply) {
    connection.subscribed = false;
    reply(api_result(r.id, {{"subscribed", false}}));
  }

  void api_emergency_stop(const ApiRequest& r, ApiConnection&, Reply reply) {
    const bool board_there =
        port && port->is_open() && machine.state() != PrinterState::disconnected;
    emergency_stop(r.params.value("reason", std::string("requested over the API")));
    if (!board_there) {
      reply(api_error(r.id, ApiError::failed,
                      fmt::format("emergency_stop: no board is connected, so no {} reached one; "
                                  "the printer is e-stopped here. If the machine moves, cut its "
                                  "power",
                                  emergency_stop_name())));
      return;
    }
    reply(api_result(r.id,
                     {{"sent", emergency_stop_name()}, {"state", state_name(machine.state())}}));
  }

  void api_connect(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (machine.state() != PrinterState::disconnected) {
      reply(refuse(r, "only a disconnected printer connects (reset leaves an error)"));
      return;
    }
    abandon_session();
    ops.clear();
    connect();
    reply(api_result(r.id, {{"state", state_name(machine.state())}}));
  }

  void api_gpio_trip(const ApiRequest& r, ApiConnection&, Reply reply) {
    std::string error;
    if (!gpio.trip(r.params["input"].get<std::string>(), r.params.value("active", true), error)) {
      reply(api_error(r.id, ApiError::refused, "gpio.trip: " + error));
      return;
    }
    reply(api_result(r.id,
                     {{"input", r.params["input"]}, {"active", r.params.value("active", true)}}));
  }

  void api_reset(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (machine.state() == PrinterState::e_stopped && !gpio.rearm()) {
      reply(refuse(r, "the e-stop input is still active: release it first"));
      return;
    }
    if (!event(PrinterEvent::reset, "the operator reset the printer")) {
      reply(refuse(r, "only an error or an emergency stop is reset"));
      return;
    }
    abandon_session();
    ops.clear();
    drop_job();
    gpio.power(true);
    machine_reconnect();
    reply(api_result(r.id, {{"state", state_name(machine.state())}}));
  }

  void api_job_list(const ApiRequest& r, ApiConnection&, Reply reply) {
    json jobs = json::array();
    std::error_code ec;
    for (const auto& entry : std::filesystem::directory_iterator(options.jobs_dir, ec)) {
      const std::string name = entry.path().filename().string();
      json listed = {{"name", name}, {"directory", entry.is_directory()}};
      if (const auto outside = job_leaves_jobs_dir(options.jobs_dir, entry.path())) {
        listed.update({{"validation", "refused"}, {"error", *outside}});
        jobs.push_back(std::move(listed));
        continue;
      }
      // Listed is asked for: a job without a record for what it holds now is queued.
      JobValidator::JobState v = records->state_of(name, entry.path());
      if (v.state == "unvalidated") {
        records->request(name, entry.path());
        v = records->state_of(name, entry.path());
      }
      listed.update(JobRecords::validation_json(v));
      jobs.push_back(std::move(listed));
    }
    if (ec) {
      reply(api_error(r.id, ApiError::failed, options.jobs_dir.string() + ": " + ec.message()));
      return;
    }
    reply(api_result(r.id, {{"jobs_dir", options.jobs_dir.string()}, {"jobs", jobs}}));
  }

  void api_job_validate(const ApiRequest& r, ApiConnection&, Reply reply) {
    // Answers once the job's record for what it holds now is known: at once when it is.
    std::string error;
    const std::optional<std::filesystem::path> path =
        requested_job(r.params["job"].get<std::string>(), error);
    if (!path) {
      reply(api_error(r.id, ApiError::refused, "job.validate: " + error));
      return;
    }
    if (!std::filesystem::exists(*path)) {
      reply(api_error(r.id, ApiError::invalid_params,
                      "job.validate: " + path->string() + ": no such job"));
      return;
    }
    const std::string name = path->lexically_relative(options.jobs_dir).generic_string();
    const auto answer = [this, id = r.id, reply, name, p = *path](const ValidationRecord*) {
      JobValidator::JobState v = records->state_of(name, p);
      if (!v.record) {
        // Not readable, or changed again while it was validated: say what is known.
        reply(api_error(id, ApiError::failed,
                        "job.validate: " + p.string() + ": " + v.state +
                            " (the job changed while it was validated, or cannot be read)"));
        return;
      }
      json result = {{"job", name}};
      result.update(JobRecords::validation_json(v));
      reply(api_result(id, result));
    };
    records->when_validated(name, *path, answer);
  }

  void api_gcode_script(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (const std::string why =
            check_printer_state(machine.state(), CommandSource::operator_command);
        !why.empty()) {
      reply(refuse(r, why));
      return;
    }
    // Each line is checked where the lines before it leave the board.
    GcodePositionTracker expected = tracker;
    std::size_t line_number = 0;
    std::vector<std::string> commands;
    std::string text = r.params["script"].get<std::string>();
    std::size_t start = 0;
    while (start <= text.size()) {
      const std::size_t end = std::min(text.find('\n', start), text.size());
      std::string command(
          drivers::gcode_command(std::string_view(text).substr(start, end - start)));
      start = end + 1;
      ++line_number;
      if (command.empty()) continue;
      if (command == "M112") {
        emergency_stop("M112 in a script");
        reply(api_result(r.id, {{"sent", emergency_stop_name()}}));
        return;
      }
      if (command.size() > 80) {
        reply(api_error(r.id, ApiError::invalid_params,
                        "gcode.script: a line is longer than 80 characters"));
        return;
      }
      if (const std::string why = checks.check_and_follow(command, expected); !why.empty()) {
        reply(api_error(r.id, ApiError::refused,
                        fmt::format("gcode.script: line {}: {}; nothing sent", line_number, why)));
        return;
      }
      commands.push_back(std::move(command));
    }
    script_op(r, "gcode", std::move(commands), reply);
  }

  void api_home(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (!ready() || !event(PrinterEvent::home, grbl() ? "$H" : "G28")) {
      reply(refuse(r, ""));
      return;
    }
    std::string axes = r.params.value("axes", std::string());
    // grbl homes with `$H` (a G28 there goes to a stored position), `$H<axis>` for some.
    std::string command = grbl() ? "$H" : "G28";
    std::string named;
    for (const char c : axes) {
      const char u = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
      if (std::string("XYZABC").find(u) == std::string::npos) {
        event(PrinterEvent::command_done, "bad axes");
        reply(api_error(r.id, ApiError::invalid_params, "home: axes are letters of XYZABC"));
        return;
      }
      named += u;
      if (!grbl()) command += std::string(" ") + u;
    }
    std::vector<std::string> homing = {command};
    const std::string all = std::string("XYZ") + profile::tilt_letter(profile) + "C";
    if (grbl() && !named.empty() &&
        !std::all_of(all.begin(), all.end(),
                     [&](char a) { return named.find(a) != std::string::npos; })) {
      homing.clear();
      for (const char a : named) homing.push_back(std::string("$H") + a);
    }
    homing.push_back("M114");
    script_op(r, "home", std::move(homing), reply,
              [this](bool ok) {
                event(PrinterEvent::command_done, ok ? "homed" : "the board refused homing");
              });
  }

  void api_jog(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (const std::string why =
            check_printer_state(machine.state(), CommandSource::operator_command);
        !why.empty()) {
      reply(refuse(r, why));
      return;
    }
    JogRequest jog;
    const std::string axis = r.params["axis"].get<std::string>();
    if (axis.size() != 1) {
      reply(api_error(r.id, ApiError::invalid_params, "jog: axis is one letter"));
      return;
    }
    jog.axis = static_cast<char>(std::toupper(static_cast<unsigned char>(axis[0])));
    jog.distance = r.params["distance"].get<double>();
    jog.speed = r.params.value("speed", 0.0);
    const std::string frame = r.params.value("frame", std::string("machine"));
    if (frame != "machine" && frame != "part") {
      reply(api_error(r.id, ApiError::invalid_params, "jog: frame is machine or part"));
      return;
    }
    jog.frame = frame == "part" ? JogFrame::part : JogFrame::machine;
    if (!tracker.position_known()) {
      reply(api_error(r.id, ApiError::refused,
                      "jog: where the axes are is not known (the board has not reported it "
                      "since it connected, homed, reset or refused a move); home it or wait "
                      "for its M114 answer"));
      return;
    }
    JogPlan plan = plan_jog(profile, tracker.position(), jog);
    GcodePositionTracker expected = tracker;
    for (const std::string& c : plan.commands) {
      if (!plan.error.empty()) break;
      if (std::string why = checks.check_and_follow(c, expected); !why.empty()) {
        plan.error = "jog: " + why;
      }
    }
    if (!plan.error.empty()) {
      reply(api_error(r.id, ApiError::refused, plan.error));
      return;
    }
    script_op(r, "jog", std::move(plan.commands), reply);
  }

  void api_temperature_set(const ApiRequest& r, ApiConnection&, Reply reply) {
    const std::string heater = r.params["heater"].get<std::string>();
    const double target = r.params["target"].get<double>();
    const bool wait = r.params.value("wait", false);
    const PrinterState s = machine.state();
    if (no_heaters()) {
      reply(api_error(r.id, ApiError::refused,
                      "temperature.set: this board has no heaters (board.heaters: none); "
                      "heat them with their own controller"));
      return;
    }
    if (s == PrinterState::disconnected || s == PrinterState::connecting ||
        s == PrinterState::error || s == PrinterState::e_stopped || (wait && !ready())) {
      reply(refuse(r, ""));
      return;
    }
    if (!(target >= 0.0 && target <= 450.0)) {
      reply(api_error(r.id, ApiError::invalid_params, "temperature.set: target in [0, 450] °C"));
      return;
    }
    std::string command;
    const std::string value = planner::format_number(target, 1);
    if (heater == "T0" || heater == "T1") {
      command = fmt::format("{} S{} {}", wait ? "M109" : "M104", value, heater);
    } else if (heater == "bed") {
      command = fmt::format("{} S{}", wait ? "M190" : "M140", value);
    } else {
      reply(api_error(r.id, ApiError::invalid_params, "temperature.set: heater is T0, T1 or bed"));
      return;
    }
    if (wait) event(PrinterEvent::heat, command);
    script_op(r, "temperature", {command}, reply, [this, wait](bool) {
      if (wait) event(PrinterEvent::command_done, "at temperature");
    });
  }

  void api_print_pause(const ApiRequest& r, ApiConnection&, Reply reply) {
    if (machine.state() != PrinterState::printing) {
      reply(refuse(r, "only a printing job pauses"));
      return;
    }
    pause(r.params.value("reason", std::string("the operator paused")));
    reply(api_result(r.id, {{"state", state_name(machine.state())}}));
  }

  void api_print_cancel(const ApiRequest& r, ApiConnection&, Reply reply) {
    const PrinterState s = machine.state();
    if (s != PrinterState::printing && s != PrinterState::paused) {
      reply(refuse(r, "no job"));
      return;
    }
    const bool was_parked = s == PrinterState::paused;
    event(PrinterEvent::cancel, "the operator cancelled");
    if (job) job->queue->cancel();
    remove_journal();
    Op park;
    park.label = "cancel";
    park.make = [this, was_parked] {
      drop_job();
      parked_at.reset();
      if (was_parked) return std::vector<std::string>{"M104 S0 T0", "M104 S0 T1"};
      std::vector<std::string> c =
          park_commands(profile, tracker, options.park_retract_mm, options.park_lift_mm);
      c.push_back("M104 S0 T0");
      c.push_back("M104 S0 T1");
      return c;
    };
    ops.push_back(std::move(park));
    run_next();
    reply(api_result(r.id, {{"state", state_name(machine.state())}}));
  }

  void machine_reconnect() { connect(); }

  void start_print(const ApiRequest& r, const Reply& reply) {
    if (!ready()) {
      reply(refuse(r, ""));
      return;
    }
    std::string error;
    const std::optional<std::filesystem::path> path =
        requested_job(r.params["job"].get<std::string>(), error);
    if (!path) {
      reply(api_error(r.id, ApiError::refused, "print.start: " + error));
      return;
    }
    if (!std::filesystem::exists(*path)) {
      reply(api_error(r.id, ApiError::invalid_params,
                      "print.start: " + path->string() + ": no such job"));
      return;
    }
    // A job whose record says it does not plan is refused as it is, before the board hears
    // anything; one without a record is validated first (status: planning "validating").
    const Lookup lookup = records->validation_of(*path);
    if (lookup.record && !lookup.record->valid) {
      reply(api_error(
          r.id, ApiError::refused,
          "print.start: " + path->string() + " does not plan: " + lookup.record->diagnostics));
      return;
    }
    begin_job(*path, 0);
    reply(api_result(r.id,
                     {{"job", path->string()},
                      {"state", state_name(machine.state())},
                      {"validation", job && job->prevalidated ? "pre-validated" : "validating"}}));
  }

  void begin_job(const std::filesystem::path& path, std::uint64_t skip,
                 std::optional<AxesPosition> board_at = std::nullopt,
                 std::optional<std::uint64_t> expected_hash = std::nullopt) {
    recovered.reset();
    job = std::make_unique<Job>();
    job->path = path;
    job->skip_lines = skip;
    job->board_at = board_at;
    job->expected_hash = expected_hash;
    // A resumed job's journal keeps its bound until the skipped lines are counted again.
    job->sent_bound = skip;
    if (expected_hash) job->sent_hash = *expected_hash;
    job->started_wall = wall_seconds();
    job->queue = std::make_unique<LineQueue>(options.queue_lines);
    Job* j = job.get();
    const Lookup lookup = records->validation_of(path);
    std::optional<ValidationRecord> record = lookup.record;
    if (record && !record->valid) record.reset();  // start_print refuses those; resume retries
    j->prevalidated = record.has_value();
    const auto known = [j](const ValidationRecord& r) {
      j->layers = r.layers;
      j->planned_total_s = r.planned_total_s;
      j->first_target_c = r.first_target_c;
      j->later_heating_s = r.later_heating_s;
      j->heat_ups = r.tool_changes;
      j->validated = true;
    };
    if (record) {
      known(*record);
      log << fmt::format(
                 "serve: {} validated before (planned {:.1f} s, {} layers): streaming at once",
                 path.string(), record->planned_total_s, record->layers)
          << std::endl;
    }
    j->worker = std::thread([this, j, record, known, hash = lookup.content_hash] {
      plan_into(
          profile, j->path, *j->queue, record,
          [this, j, hash](ValidationRecord r) {
            if (!hash) return;
            r.job = j->path.filename().string();
            r.content_hash = *hash;
            r.profile_hash = profile_hash;
            std::string error;
            if (!records->keep(r, error)) {
              asio::post(io, [this, error] { log << "serve: " << error << std::endl; });
            }
          },
          known);
    });
    event(PrinterEvent::start_print, path.string());
    // A write-ahead record left by another job's crash is not this job's.
    records->forget_sent_bound();
    write_journal();
    run_next();
  }

  void resume(const ApiRequest& r, const Reply& reply) {
    if (recovered && ready()) {
      // After a crash: the board kept what it took; continue after the journal's line, from
      // where the board says it is.
      const JobJournal j = *recovered;
      if (position_lost) {
        // The board ran everything it received before it reset (it outlived the host): the
        // journal's write-ahead bound. It must know where it is before anything moves.
        if (!tracker.homed()) {
          reply(refuse(r,
                       "the board reset and lost its position: home it first (`trunnion "
                       "home`), then resume"));
          return;
        }
        if (j.state == "disconnected" && j.lines_sent > j.lines_acknowledged) {
          // The link went with lines in flight, and the board that came back had reset: it
          // ran some of them or none before it did (its buffer is gone). Not guessed.
          reply(refuse(r, fmt::format("the link went with lines {} to {} sent but not "
                                      "confirmed, and the board came back reset: whether it "
                                      "ran them is unknown; check the part, then start the job "
                                      "again",
                                      j.lines_acknowledged + 1, j.lines_sent)));
          return;
        }
        log << fmt::format("serve: resuming {} after line {} (layer {}) on a board that reset",
                           j.job, j.lines_sent, j.layer + 1)
            << std::endl;
        tracker = board_tracker(profile);
        position_lost = false;
        begin_job(j.job, j.lines_sent, std::nullopt,
                  j.lines_sent > 0 ? std::optional(j.sent_hash) : std::nullopt);
        if (job && j.lines_sent > 0) job->approach_after_skip = true;
        reply(api_result(r.id, {{"state", state_name(machine.state())},
                                {"resumes_after_line", j.lines_sent},
                                {"board_reset", true}}));
        return;
      }
      if (j.state == "paused" && j.lines_sent == j.lines_acknowledged) {
        // Paused with nothing in flight: the board ran exactly the acknowledged lines and
        // stands parked, not on the job's path, so its position says nothing about them.
        log << fmt::format(
                   "serve: resuming {} after line {} (layer {}), paused when the daemon "
                   "stopped",
                   j.job, j.lines_acknowledged, j.layer + 1)
            << std::endl;
        tracker = board_tracker(profile);
        begin_job(j.job, j.lines_acknowledged, std::nullopt,
                  j.lines_acknowledged > 0 ? std::optional(j.lines_hash) : std::nullopt);
        if (job && j.lines_acknowledged > 0) {
          job->approach_after_skip = true;
          job->approach_board_kept_state = true;
        }
        reply(api_result(r.id, {{"state", state_name(machine.state())},
                                {"resumes_after_line", j.lines_acknowledged},
                                {"was_paused", true}}));
        return;
      }
      log << fmt::format("serve: resuming {} after line {} (layer {})", j.job, j.lines_acknowledged,
                         j.layer + 1)
          << std::endl;
      tracker = board_tracker(profile);
      begin_job(j.job, j.lines_acknowledged, connected_at,
                j.lines_acknowledged > 0 ? std::optional(j.lines_hash) : std::nullopt);
      if (job) {
        job->reconcile_bound = j.lines_sent;
        job->skip_reconciled_from = j.lines_acknowledged;
        job->reconcile_keeps_unmoved = j.state == "disconnected";
      }
      reply(api_result(r.id, {{"state", state_name(machine.state())},
                              {"resumes_after_line", j.lines_acknowledged}}));
      return;
    }
    if (machine.state() != PrinterState::paused) {
      reply(refuse(r, "nothing is paused"));
      return;
    }
    event(PrinterEvent::resume, "the operator resumed");
    Op back;
    back.label = "resume";
    back.make = [this] {
      if (!parked_at) return std::vector<std::string>{};
      std::vector<std::string> c =
          unpark_commands(profile, *parked_at, options.park_retract_mm, options.park_lift_mm);
      return c;
    };
    back.done = [this](const BoardOp&, std::vector<std::string>) {
      parked_at.reset();
      if (job) {
        job->pause_requested = false;
        job->parked = false;
      }
    };
    ops.push_back(std::move(back));
    run_next();
    reply(api_result(r.id, {{"state", state_name(machine.state())}}));
  }

  void pause(const std::string& reason) {
    if (machine.state() != PrinterState::printing || !job) return;
    job->pause_requested = true;
    event(PrinterEvent::pause, reason);
    Op park;
    park.label = "pause";
    park.make = [this] {
      parked_at = tracker;  // the chunk in flight is done: this is where the job stands
      write_journal();
      return park_commands(profile, tracker, options.park_retract_mm, options.park_lift_mm);
    };
    park.done = [this](const BoardOp&, std::vector<std::string>) {
      if (job) job->parked = true;
    };
    // Ahead of anything queued, after the chunk in flight.
    ops.push_front(std::move(park));
    run_next();
  }

  // SIGTERM: pause and park a job, apply board.shutdown_heaters, sync the journal, `stop`.
  void shut_down(std::function<void()> stop) {
    const PrinterState s = machine.state();
    if (!job || (s != PrinterState::printing && s != PrinterState::paused)) {
      stop();
      return;
    }
    log << "serve: stopping: the job is paused and parked first" << std::endl;
    if (s == PrinterState::printing) pause("the daemon is stopping (SIGTERM)");
    await_parked(std::move(stop), wall_seconds() + options.shutdown_timeout_s);
  }

  void await_parked(std::function<void()> stop, double give_up) {
    const bool paused = job && machine.state() == PrinterState::paused;
    if (paused && !job->parked && wall_seconds() < give_up) {
      auto timer = std::make_shared<asio::steady_timer>(io, std::chrono::milliseconds(20));
      timer->async_wait([this, timer, stop = std::move(stop), give_up](
                            const boost::system::error_code&) { await_parked(stop, give_up); });
      return;
    }
    if (!paused || !job->parked) {
      log << "serve: stopping without parking: the job is " << state_name(machine.state())
          << (paused ? " and the park did not finish in time" : "") << std::endl;
      stop();
      return;
    }
    write_journal();  // paused, nothing in flight: resume continues after exactly these lines
    if (no_heaters()) {
      log << "serve: stopping with the job parked (the board has no heaters)" << std::endl;
      stop();
      return;
    }
    if (!profile.board.shutdown_heaters_off) {
      log << "serve: stopping with the job parked; heaters kept (board.shutdown_heaters: keep)"
          << std::endl;
      stop();
      return;
    }
    // Word order unlike the planner's, so the board log tells them apart.
    std::vector<std::string> off = {"M104 T0 S0"};
    if (profile.support_extruder) off.push_back("M104 T1 S0");
    off.push_back("M140 S0");
    queue_op("shutdown", std::move(off),
             [this, stop](const BoardOp& s, std::vector<std::string>) {
               log << "serve: stopping with the job parked; heaters "
                   << (s.state() == drivers::StreamState::done ? "off" : "NOT confirmed off")
                   << std::endl;
               asio::post(io, stop);
             });
  }

  // What stops the board at once: M112, or grbl's realtime reset Ctrl-X (grbl has no M112;
  // moving, it then raises an alarm and stays locked until homed).
  std::string emergency_stop_bytes() const { return grbl() ? "\x18" : "M112\n"; }
  std::string emergency_stop_name() const { return grbl() ? "Ctrl-X" : "M112"; }

  void emergency_stop(const std::string& reason) {
    if (port && port->is_open()) port->emergency_stop(emergency_stop_bytes());
    abandon_session();
    ops.clear();
    if (job) write_journal();
    drop_job();
    forget_board_state();
    gpio.power(false);  // the PSU relay, when there is one, cuts the machine's power
    event(PrinterEvent::emergency_stop, reason);
  }

  // The profile's GPIO lines: the e-stop input stops the board, the runout sensor pauses
  // the job, the PSU relay is switched on.
  bool open_gpio(std::string& error) {
    if (!clock) {
      if (options.simulate) {
        clock = std::make_unique<ScaledClock>(io, options.sim_speed);
      } else {
        clock = std::make_unique<hal::SteadyClock>(io);
      }
    }
    DaemonGpio::Callbacks callbacks;
    callbacks.on_emergency_stop = [this](const std::string& reason) { emergency_stop(reason); };
    callbacks.on_filament_runout = [this](const std::string& reason) {
      if (machine.state() == PrinterState::printing) pause(reason);
    };
    if (!gpio.open(profile.gpio, options.simulate, io, *clock, std::move(callbacks), error,
                   options.gpio_opener)) {
      return false;
    }
    for (const auto& [device, line] : gpio.lines()) {
      log << "serve: gpio." << device << " on " << line << std::endl;
    }
    gpio.power(true);
    return true;
  }

  // ---- the virtual serial port -------------------------------------------------------------
  VirtualPortSession::Daemon virtual_port_daemon() {
    VirtualPortSession::Daemon d;
    d.model = [this] { return virtual_state(); };
    d.submit = [this](const std::string& command, bool query,
                      VirtualPortSession::Answered answered) {
      return submit_virtual(command, query, std::move(answered));
    };
    d.emergency_stop = [this](const std::string& reason) { emergency_stop(reason); };
    return d;
  }

  VirtualBoardState virtual_state() const {
    VirtualBoardState v;
    const AxesPosition& p = tracker.position();
    for (std::size_t k = 0; k < 5; ++k) v.joints[k] = p.joints[k];
    v.e = p.e;
    v.tilt_letter = tracker.tilt_letter();
    v.hotend[0] = measured[0].value_or(0.0);
    v.hotend[1] = measured[1].value_or(0.0);
    v.bed = measured[2].value_or(0.0);
    v.hotend_target[0] = tracker.hotend_targets()[0];
    v.hotend_target[1] = tracker.hotend_targets()[1];
    v.bed_target = tracker.bed_target();
    v.position_known = tracker.position_known() && tracker.e_known();
    v.temperatures_known = measured[0].has_value() || no_heaters();  // none: 0 °C
    return v;
  }

  // A command from the virtual port's host, checked as the operator's: the reason it is
  // refused, or empty once it is queued for the board.
  std::string submit_virtual(const std::string& command, bool answer_from_model,
                             VirtualPortSession::Answered answered) {
    // The host's lines are checked in order: from where the board is once it took those
    // still queued.
    const auto forwarding = [](const Op& o) { return o.label == "virtual port"; };
    if (std::none_of(ops.begin(), ops.end(), forwarding) && !(current && forwarding(*current))) {
      vexpected = tracker;
    }
    // M105 and M114 asked of the board only to answer them move nothing: they wait for the
    // end of a batch while a job prints, and need only a board that answers.
    const PrinterState state = machine.state();
    std::string why;
    if (!answer_from_model) {
      why = check_printer_state(state, CommandSource::operator_command);
    } else if (state == PrinterState::disconnected || state == PrinterState::connecting ||
               state == PrinterState::error || state == PrinterState::e_stopped) {
      why = fmt::format("the printer is {}; the board cannot be asked", state_name(state));
    }
    if (why.empty()) why = checks.check_and_follow(command, vexpected);
    if (!why.empty()) return why;
    queue_op("virtual port", {command},
             [answered = std::move(answered)](const BoardOp& s,
                                              std::vector<std::string> output) {
               VirtualPortSession::BoardAnswer answer;
               answer.done = s.state() == drivers::StreamState::done;
               answer.failure = s.failure();
               answer.output = std::move(output);
               answered(answer);
             });
    return {};
  }

  // ---- the socket ---------------------------------------------------------------------------
  bool listen(std::string& error) { return api->listen_unix(options.socket_path, error); }

  // The TCP listener (off unless options.tcp): loopback unless an address is given, and every
  // connection's first message must be `auth` with the token.
  bool listen_tcp(std::string& error) {
    const std::optional<TcpListen> where = parse_tcp_listen(*options.tcp, error);
    if (!where) {
      error = "the TCP listener " + error;
      return false;
    }
    std::string source;
    const std::optional<std::string> token =
        daemon_token(options.tcp_token_file, default_token_file(options.state_dir), source, error);
    if (!token) return false;
    if (!api->listen_tcp(*where, *token, error)) {
      error = "the TCP listener '" + *options.tcp + "': " + error;
      return false;
    }
    const tcp::endpoint bound = *api->tcp_endpoint();
    log << "serve: API also on tcp " << bound
        << (bound.address().is_loopback() ? "" : " (not loopback)") << ", token from " << source
        << std::endl;
    return true;
  }

  // Sends each subscriber what changed since it last heard.
  void push_status() {
    bool any = false;
    for (const auto& c : api->connections()) any = any || c->subscribed;
    if (!any) return;
    const json now = status();
    // A copy: a client dropped by send() leaves the list.
    const std::list<std::shared_ptr<ApiConnection>> clients = api->connections();
    for (const auto& c : clients) {
      if (!c->subscribed) continue;
      json diff = status_diff(c->last_status, now);
      if (diff.empty()) continue;
      c->last_status = now;
      api->send(c, api_notification("status.update", std::move(diff)));
    }
  }

  void on_tick() {
    tick.expires_after(std::chrono::milliseconds(50));
    tick.async_wait([this](const boost::system::error_code& ec) {
      if (ec) return;
      push_status();
      poll_temperatures();
      records->scan_jobs();
      if (job && records->journal_due()) {
        write_journal();
      }
      on_tick();
    });
  }
};

Daemon::Daemon(asio::io_context& io, profile::MachineProfile profile, DaemonOptions options,
               std::ostream& log)
    : impl_(std::make_unique<Impl>(io, std::move(profile), std::move(options), log)) {
  if (impl_->options.socket_path.empty()) impl_->options.socket_path = default_socket_path();
  if (impl_->options.state_dir.empty()) impl_->options.state_dir = default_state_dir();
  if (impl_->options.jobs_dir.empty()) impl_->options.jobs_dir = impl_->options.state_dir / "jobs";
  // The profile's api section, unless the command line said otherwise.
  const profile::Api& api = impl_->profile.api;
  if (!impl_->options.tcp && !api.tcp.empty()) impl_->options.tcp = api.tcp;
  if (!impl_->options.tcp_token_file && !api.token_file.empty()) {
    impl_->options.tcp_token_file = api.token_file;
  }
  std::string text;
  if (read_text_file(impl_->options.profile_path, text)) impl_->profile_hash = fnv1a(text);
  JobRecordsSettings records;
  records.state_dir = impl_->options.state_dir;
  records.jobs_dir = impl_->options.jobs_dir;
  records.journal_interval_s = impl_->options.journal_interval_s;
  records.job_scan_s = impl_->options.job_scan_s;
  records.wall_seconds = wall_seconds;
  impl_->records = std::make_unique<JobRecords>(impl_->io, impl_->profile, impl_->profile_hash,
                                                std::move(records), impl_->log);
}

Daemon::~Daemon() {
  impl_->drop_job();
  std::error_code ec;
  if (impl_->api->unix_open()) std::filesystem::remove(impl_->options.socket_path, ec);
}

bool Daemon::start() {
  std::error_code ec;
  std::filesystem::create_directories(impl_->options.state_dir, ec);
  std::filesystem::create_directories(impl_->options.jobs_dir, ec);
  std::string error;
  if (!impl_->listen(error)) {
    impl_->log << "serve: " << error << std::endl;
    return false;
  }
  impl_->log << "serve: listening on " << impl_->options.socket_path.string() << std::endl;
  if (impl_->options.tcp && !impl_->listen_tcp(error)) {
    impl_->log << "serve: " << error << std::endl;
    return false;
  }
  if (impl_->options.virtual_port && !impl_->vport.open(*impl_->options.virtual_port, error)) {
    impl_->log << "serve: " << error << std::endl;
    return false;
  }
  impl_->records->start_validator();
  impl_->load_journal();
  if (!impl_->open_gpio(error)) {
    impl_->log << "serve: " << error << std::endl;
    return false;
  }
  impl_->connect();
  impl_->on_tick();
  return true;
}

void Daemon::stop() {
  impl_->api->close();
  impl_->tick.cancel();
  impl_->abandon_session();
  impl_->drop_job();
  impl_->records->stop_validator();  // waits at most for the layer being validated
  if (impl_->port) impl_->port->close();
  impl_->vport.close();
  std::error_code ec;
  std::filesystem::remove(impl_->options.socket_path, ec);
  impl_->io.stop();
}

void Daemon::shut_down() {
  impl_->shut_down([this] { stop(); });
}
void Daemon::emergency_stop(const std::string& reason) {
  impl_->emergency_stop(reason);
}
void Daemon::pause(const std::string& reason) {
  impl_->pause(reason);
}
void Daemon::post_emergency_stop(std::string reason) {
  asio::post(impl_->io, [this, reason = std::move(reason)] { emergency_stop(reason); });
}
void Daemon::post_pause(std::string reason) {
  asio::post(impl_->io, [this, reason = std::move(reason)] { pause(reason); });
}
nlohmann::json Daemon::status() const {
  return impl_->status();
}
std::optional<boost::asio::ip::tcp::endpoint> Daemon::tcp_endpoint() const {
  return impl_->api->tcp_endpoint();
}

int serve(const profile::MachineProfile& profile, const DaemonOptions& options, std::ostream& log) {
  asio::io_context io;
  Daemon daemon(io, profile, options, log);
  if (!daemon.start()) return 1;
  asio::signal_set signals(io, SIGINT, SIGTERM);
  std::function<void(const boost::system::error_code&, int)> on_signal =
      [&](const boost::system::error_code& ec, int) {
        if (ec) return;
        signals.async_wait([&](const boost::system::error_code& again, int) {
          if (!again) daemon.stop();  // a second signal: at once
        });
        daemon.shut_down();
      };
  signals.async_wait(on_signal);
  io.run();
  return 0;
}

}  // namespace trunnion::host
