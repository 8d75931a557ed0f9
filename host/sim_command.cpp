#include "host/sim_command.hpp"

#include <fmt/format.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/board_profile.hpp"
#include "host/simulated_rig.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"

namespace trunnion::host {
int simulate_job(const profile::MachineProfile& profile, SimRequest request, std::ostream& out,
                 std::ostream& err) {
  if (profile.board.dialect == profile::Dialect::klipper) {
    // Klipper plans its own acceleration and junctions (docs/links.md, "Klipper"): the
    // Marlin board would time its G-code wrongly, so there is no simulated Klipper board.
    err << "sim: no simulated board for the klipper dialect; run Klipper's own batch mode "
           "(scripts/peer-klipper.sh)\n";
    return 1;
  }
  std::optional<std::filesystem::path> temporary;
  if (request.plan.gcode_out.empty()) {
    temporary = std::filesystem::temp_directory_path() /
                fmt::format("trunnion-sim-{}.gcode", static_cast<unsigned long>(::getpid()));
    request.plan.gcode_out = *temporary;
  }
  // The reports are written after the board ran, so they carry its figures.
  request.plan.defer_reports = true;
  PlanOutcome outcome;
  if (plan_job(profile, request.plan, out, err, &outcome) != 0) return 1;

  std::string gcode;
  if (!read_text_file(request.plan.gcode_out, gcode)) {
    err << fmt::format("{}: cannot read the planned G-code\n", request.plan.gcode_out.string());
    return 1;
  }
  if (temporary) {
    std::filesystem::remove(*temporary);
    request.plan.gcode_out.clear();  // the reports say it was not kept
  }
  drivers::PreparedGcode prepared =
      drivers::prepare_gcode(gcode, profile.board.dialect == profile::Dialect::reprapfirmware
                                        ? drivers::kReprapfirmwareMaxLine
                                        : drivers::kMarlinMaxLine);
  if (!prepared.errors.empty()) {
    for (const std::string& e : prepared.errors) err << e << '\n';
    return 1;
  }
  const std::vector<std::string> lines = std::move(prepared.commands);

  const unsigned baud = request.baud ? request.baud : profile.board.baud;
  // Generous: the board may take longer than the plan (its moves start and end at rest).
  const double limit_s = 20.0 * outcome.time_s + 600.0;
  std::ofstream log;
  if (request.board_log) log.open(*request.board_log, std::ios::trunc);
  const char tilt = profile::tilt_letter(profile);
  const auto log_to_file = [&log, tilt](const sim::LogEntry& e) {
    log << sim::format_log_entry(e, tilt) << '\n';
  };
  BoardRun& run = outcome.board.emplace();
  run.lines = lines.size();
  run.baud = baud;
  std::string failure;
  if (profile.board.dialect == profile::Dialect::grblhal) {
    // The grblHAL board with grbl's streamer: character counting, status polls.
    drivers::GrblStreamerConfig config = drivers::grbl_streamer_config(profile);
    config.handshake = true;
    SimulatedGrblRig rig(sim::grbl_board_config(profile), lines, config, baud);
    if (request.board_log) rig.board.on_log(log_to_file);
    const bool finished = rig.run(limit_s);
    if (finished) rig.finish_moves(limit_s);  // the moves still in its planner
    const sim::GrblBoardStatistics& b = rig.board.statistics();
    run.finished = finished && rig.streamer.state() == drivers::GrblState::done &&
                   rig.streamer.line_errors().empty();
    run.board_time_s = rig.clock.now();
    run.commands_executed = b.lines - b.errors;
    run.underruns = b.underruns;
    run.resends = rig.streamer.lines_resent();
    if (!finished) {
      failure = "the simulated board did not finish in time";
    } else if (rig.streamer.state() != drivers::GrblState::done) {
      failure = rig.streamer.failure();
    } else if (!rig.streamer.line_errors().empty()) {
      failure = fmt::format("grbl refused {} lines, first {}", rig.streamer.line_errors().size(),
                            rig.streamer.line_errors().front());
    }
  } else {
    SimulatedRig rig(sim::board_config(profile), lines,
                     drivers::streamer_config(profile), baud);
    if (request.board_log) rig.board.on_log(log_to_file);
    const bool finished = rig.run(limit_s);
    const sim::BoardStatistics& b = rig.board.statistics();
    run.finished =
        finished && rig.streamer.state() == drivers::StreamState::done && b.limit_errors == 0;
    run.board_time_s = rig.clock.now();
    run.heater_wait_s = b.heater_wait_s;
    run.commands_executed = b.commands_executed;
    run.underruns = b.underruns;
    run.resends = rig.streamer.statistics().lines_resent;
    run.limit_errors = b.limit_errors;
    if (!run.finished) {
      failure =
          (finished ? rig.streamer.failure()
                    : std::string("the simulated board did not finish in time")) +
          (b.limit_errors ? fmt::format(" ({} moves outside the board's limits)", b.limit_errors)
                          : "");
    }
  }
  const planner::PlanStatistics& s = outcome.stats;
  const std::uint64_t warnings =
      s.head_collisions_unavoidable + s.repaired_normals + s.flipped_normals;
  out << fmt::format(
      "simulated {} layers on the {} board: {:.0f} s of board time ({:.0f} s heating; plan "
      "{:.0f} s), {} lines, "
      "{} breaks, {} tool changes, {} underruns, {} resends, {} warnings\n",
      s.layers, profile::dialect_name(profile.board.dialect), run.board_time_s, run.heater_wait_s,
      outcome.time_s, lines.size(), s.breaks, s.tool_changes, run.underruns, run.resends, warnings);
  if (!run.finished) err << failure << '\n';
  const bool ok = run.finished;
  if (write_reports(profile, request.plan, outcome, err) != 0) return 1;
  return ok ? 0 : 1;
}

}  // namespace trunnion::host
