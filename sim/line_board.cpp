#include "sim/line_board.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>

#include "gcode/words.hpp"
#include "io/line_numbers.hpp"

namespace trunnion::sim {

std::string format_log_entry(const LogEntry& entry, char tilt_letter) {
  const std::string number = entry.line_number ? fmt::format("N{}", *entry.line_number) : "-";
  const JointPosition& p = entry.position;
  return fmt::format("{:.6f}\t{}\t{}\tX:{:.3f} Y:{:.3f} Z:{:.3f} {}:{:.4f} C:{:.4f} E:{:.5f}",
                     entry.time, number, entry.command, p[0], p[1], p[2], tilt_letter, p[3], p[4],
                     p[5]);
}

ReceivedLine split_received_line(std::string_view line) {
  ReceivedLine result;
  std::string_view rest = trim_blanks(line);
  const std::size_t star = rest.find('*');
  std::string_view body = rest.substr(0, star);
  // Marlin's checksum covers every byte before '*' as it arrived.
  const std::string_view summed = star == std::string_view::npos ? rest : rest.substr(0, star);
  for (char c : summed) result.computed_checksum ^= static_cast<unsigned char>(c);
  result.computed_crc16 = gcode::line_crc16(summed);
  if (star != std::string_view::npos) {
    result.star = true;
    const std::string_view digits = trim_blanks(rest.substr(star + 1));
    if (!digits.empty() && digits.size() <= 5 &&
        std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      result.checksum_digits = digits.size();
      std::from_chars(digits.data(), digits.data() + digits.size(), result.checksum_number);
    }
    int value = -1;
    const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (ec != std::errc{} || end != digits.data() + digits.size() || value < 0 || value > 255) {
      result.checksum_malformed = true;
    } else {
      result.checksum = value;
    }
  }
  if (!body.empty() && (body.front() == 'N' || body.front() == 'n')) {
    std::size_t end = 1;
    if (end < body.size() && body[end] == '-') ++end;
    while (end < body.size() && body[end] >= '0' && body[end] <= '9') ++end;
    long number = 0;
    const auto [stop, ec] = std::from_chars(body.data() + 1, body.data() + end, number);
    if (ec == std::errc{} && stop == body.data() + end) result.line_number = number;
    body.remove_prefix(end);
  }
  const std::size_t comment = body.find(';');
  result.command = std::string(trim_blanks(body.substr(0, comment)));
  return result;
}

BoardConfig reprapfirmware_board(BoardConfig base) {
  base.firmware = LineFirmware::reprapfirmware;
  base.command_buffer = 1;   // the USB channel's GCodeBuffer holds the command being run
  base.planner_blocks = 40;  // RRF's move ring (DDA ring); the exact length varies by board
  base.max_line = 256;       // MaxGCodeLength: 255 characters of command and the terminator
  base.advanced_ok = false;  // a plain `ok` (HandleReplyPreserveResult, Marlin compatibility)
  return base;
}

LineBoard::LineBoard(BoardConfig config)
    : config_(std::move(config)), random_(config_.seed), planner_(config_.junction_deviation_mm) {
  boot(0.0);
}

void LineBoard::boot(Seconds now) {
  rx_.clear();
  rx_corrupted_.clear();
  discarding_long_line_ = false;
  emergency_line_.clear();
  queue_.clear();
  planner_.clear();
  last_line_ = 0;
  position_ = {};
  absolute_ = true;
  extruder_relative_ = false;
  inverse_time_ = false;
  feed_mm_min_ = config_.default_feed_mm_min;
  tool_ = 0;
  heaters_.assign(static_cast<std::size_t>(std::max(1, config_.extruders)),
                  Heater{config_.ambient_c, now, 0.0});
  bed_ = Heater{config_.ambient_c, now, 0.0};
  execute_stage_ = 0;
  next_keepalive_.reset();
  next_heating_report_.reset();
  job_started_ = false;
  starving_ = false;
  checksum_required_ = false;
  crc_required_ = false;
  last_numbered_.reset();
  // RepRapFirmware prints nothing when its USB port opens.
  if (reprapfirmware()) return;
  // Marlin's boot banner: hosts take `start` as the sign the board (re)booted.
  send("start");
  send("echo:Marlin 2.1 (trunnion-simboard)");
}

void LineBoard::emergency_stop(Seconds now) {
  killed_ = true;
  stats_.killed = true;
  queue_.clear();
  planner_.clear();
  rx_.clear();
  rx_corrupted_.clear();
  log_.push_back({now, std::nullopt, "M112", position_});
  if (log_sink_) log_sink_(log_.back());
  // Marlin's kill(); RepRapFirmware's GCodes: case 112 (DoEmergencyStop()).
  send(reprapfirmware() ? "Emergency Stop! Reset the controller to continue."
                        : "Error:Printer halted. kill() called!");
}

bool LineBoard::chance(double probability) {
  if (probability <= 0.0) return false;
  return std::uniform_real_distribution<double>(0.0, 1.0)(random_) < probability;
}

void LineBoard::send(std::string_view line) {
  output_.append(line);
  output_.push_back('\n');
}

std::string LineBoard::take_output() {
  std::string out;
  out.swap(output_);
  return out;
}

void LineBoard::send_ok(const Command& command) {
  if (chance(config_.faults.lose_ok_per_reply)) {
    ++stats_.lost_oks;
    return;
  }
  if (!config_.advanced_ok) {
    send("ok");
    return;
  }
  // Marlin's ok_to_send() with ADVANCED_OK: the command's own N, planner and buffer room.
  const std::size_t queued = queue_.empty() ? 0 : queue_.size() - 1;  // the acked one leaves
  std::string ok = "ok";
  if (command.line_number) ok += fmt::format(" N{}", *command.line_number);
  ok += fmt::format(" P{} B{}", config_.planner_blocks - planner_.size(),
                    config_.command_buffer - queued);
  send(ok);
}

void LineBoard::line_error(std::string_view message) {
  // Marlin's gcode_line_error(): the error, then flush_and_request_resend(): Resend and ok.
  send(fmt::format("Error:{}, Last Line: {}", message, last_line_));
  send(fmt::format("Resend: {}", last_line_ + 1));
  ++stats_.resends_requested;
  if (chance(config_.faults.lose_ok_per_reply)) {
    ++stats_.lost_oks;
  } else {
    send("ok");
  }
}

void LineBoard::receive(std::string_view bytes, Seconds now) {
  advance(now);
  for (char original : bytes) {
    ++stats_.bytes_received;
    char c = original;
    if (chance(config_.faults.corrupt_per_byte)) {
      const int flip = std::uniform_int_distribution<int>(1, 255)(random_);
      c = static_cast<char>(static_cast<unsigned char>(c) ^ flip);
      ++stats_.corrupted_bytes;
    }
    if (stalled_ || killed_) continue;
    // EMERGENCY_PARSER: M112 acts as it arrives, ahead of everything queued. RepRapFirmware
    // reads M112 off its USB channel like any command (the look-ahead in its sources is
    // NetworkGCodeInput::Put(), for network channels).
    if (reprapfirmware()) {
    } else if (c == '\n' || c == '\r') {
      if (split_received_line(emergency_line_).command == "M112") {
        emergency_stop(now);
        emergency_line_.clear();
        continue;
      }
      emergency_line_.clear();
    } else if (emergency_line_.size() < 2 * config_.max_line) {
      emergency_line_.push_back(c);
    }
    if (rx_.size() >= config_.rx_buffer_bytes) {
      ++stats_.rx_overflow_bytes;
      continue;
    }
    rx_.push_back(c);
    rx_corrupted_.push_back(c != original);
  }
  process(now);
}

void LineBoard::count_accepted_line() {
  ++stats_.lines_accepted;
  const FaultSpec& f = config_.faults;
  if (f.stall_after_lines && !stall_done_ && stats_.lines_accepted >= *f.stall_after_lines) {
    stall_done_ = true;
    stalled_ = true;
    stats_.stalled = true;
  }
  if (f.disconnect_after_lines && !disconnect_done_ &&
      stats_.lines_accepted >= *f.disconnect_after_lines) {
    disconnect_done_ = true;
    wants_disconnect_ = true;
  }
}

void LineBoard::take_line(std::string line) {
  ++stats_.lines_received;
  if (chance(config_.faults.drop_per_line)) {
    ++stats_.dropped_lines;
    return;
  }
  if (trim_blanks(line).empty()) return;
  if (reprapfirmware()) {
    take_line_reprapfirmware(split_received_line(line), line);
    return;
  }
  if (line.size() > config_.max_line - 1) {
    ++stats_.other_line_errors;
    line_error(fmt::format("Line too long (over {} characters)", config_.max_line - 1));
    return;
  }
  ReceivedLine parsed = split_received_line(line);
  if (parsed.line_number) {
    const long number = *parsed.line_number;
    const bool is_m110 = parsed.command.rfind("M110", 0) == 0;
    // The checksum first (Marlin checks the number first): a duplicate is only dropped
    // silently when the line is intact, so a corrupted N never hides a new line.
    if (!parsed.checksum && !parsed.checksum_malformed) {
      ++stats_.other_line_errors;
      line_error("No Checksum with line number");
      return;
    }
    if (parsed.checksum_malformed || *parsed.checksum != parsed.computed_checksum) {
      ++stats_.checksum_errors;
      line_error("checksum mismatch");
      return;
    }
    if (!is_m110 && number <= last_line_) {
      // Already received: the host resent it after a lost ok or a spurious Resend.
      ++stats_.duplicates_dropped;
      send_ok(Command{number, parsed.command});
      return;
    }
    if (!is_m110 && number != last_line_ + 1) {
      ++stats_.line_number_errors;
      line_error("Line Number is not Last Line Number+1");
      return;
    }
    last_line_ = number;
    if (is_m110) {
      // The line number takes effect as the line is read, not when M110 runs, so the
      // next line is checked against it already.
      const gcode::Words words = gcode::parse_words(parsed.command);
      if (words.has('N')) last_line_ = gcode::whole(words.get('N', 0.0));
    }
    queue_.push_back(Command{number, parsed.command, line_corrupted_});
    if (line_corrupted_) ++stats_.corrupted_lines_accepted;
    count_accepted_line();
    if (chance(config_.faults.resend_per_line)) {
      ++stats_.spurious_resends;
      send(fmt::format("Resend: {}", number));
    }
    const FaultSpec& f = config_.faults;
    if (f.reset_after_lines && !reset_done_ && stats_.lines_accepted >= *f.reset_after_lines) {
      reset_done_ = true;
      ++stats_.resets;
      boot(now_);
    }
    return;
  }
  if (parsed.checksum || parsed.checksum_malformed) {
    // A checksum without a line number: the N was lost on the way (Marlin's "No Line
    // Number with checksum"); running it unchecked could run a corrupted command.
    ++stats_.other_line_errors;
    line_error("No Line Number with checksum");
    return;
  }
  if (parsed.command.empty()) return;
  if (parsed.command.rfind("M110", 0) == 0) {
    const gcode::Words words = gcode::parse_words(parsed.command);
    if (words.has('N')) last_line_ = gcode::whole(words.get('N', 0.0));
  }
  queue_.push_back(Command{std::nullopt, parsed.command, line_corrupted_});
}

void LineBoard::take_line_reprapfirmware(const ReceivedLine& parsed, std::string_view raw) {
  // StringParser::LineFinished(): with an N, '*' starts a checksum: 1 to 3 digits are the
  // XOR (refused when M575 asked for a CRC), 5 digits the CRC-16; anything else is bad. A
  // bad checksum, or none where M575 requires one, drops the line without a word: no error,
  // no resend request, no ok. Without an N, '*' is just a character of the command.
  if (parsed.line_number) {
    bool bad = false;
    if (parsed.star) {
      const std::size_t digits = parsed.checksum_digits;
      if (digits >= 1 && digits <= 3) {
        bad = crc_required_ || parsed.checksum_number != parsed.computed_checksum;
      } else if (digits == 5) {
        bad = parsed.checksum_number != parsed.computed_crc16;
      } else {
        bad = true;
      }
    } else {
      bad = checksum_required_ || crc_required_;
    }
    if (bad) {
      ++stats_.checksum_errors;
      ++stats_.lines_discarded;
      return;
    }
    // No line-number check: the number is only recorded, so a line sent twice runs twice.
    // (Counted for the tests; a status query such as the host's M105 poke is left out.)
    if (parsed.command != "M105") {
      if (last_numbered_ && *parsed.line_number <= *last_numbered_) ++stats_.duplicates_executed;
      last_numbered_ = parsed.line_number;
    }
  } else if (checksum_required_ || crc_required_) {
    ++stats_.lines_discarded;
    return;
  }
  // Without an N the '*' and what follows are part of the command (a corrupted N, say).
  const std::string command = parsed.line_number || !parsed.star
                                  ? parsed.command
                                  : std::string(trim_blanks(raw.substr(0, raw.find(';'))));
  if (command.empty()) return;
  if (command.size() > config_.max_line - 1) {
    // StringParser::CheckMetaCommand(): the command overflowed its buffer.
    ++stats_.other_line_errors;
    send("Error: GCode command too long");
    send_ok(Command{parsed.line_number, command});
    return;
  }
  queue_.push_back(Command{parsed.line_number, command, line_corrupted_});
  if (line_corrupted_) ++stats_.corrupted_lines_accepted;
  if (parsed.line_number) count_accepted_line();
  const FaultSpec& f = config_.faults;
  if (f.reset_after_lines && !reset_done_ && stats_.lines_accepted >= *f.reset_after_lines) {
    reset_done_ = true;
    ++stats_.resets;
    boot(now_);
  }
}

void LineBoard::retire_blocks(Seconds now) {
  const bool had_blocks = !planner_.empty();
  planner_.advance(now);
  // The planner ran dry while a job streams and nothing waits in the buffer: the host
  // did not keep up. Counted when the next move arrives, so the job's end is not one.
  if (had_blocks && planner_.empty() && job_started_ && queue_.empty()) starving_ = true;
}

void LineBoard::advance(Seconds now) {
  now_ = std::max(now_, now);
  if (stalled_ || killed_) return;
  retire_blocks(now_);
  process(now_);
}

std::optional<Seconds> LineBoard::next_event() const {
  if (stalled_ || killed_) return std::nullopt;
  std::optional<Seconds> next;
  const auto consider = [&](Seconds t) {
    if (!next || t < *next) next = t;
  };
  if (const auto block_event = planner_.next_event()) consider(*block_event);
  if (next_keepalive_) consider(*next_keepalive_);
  if (next_heating_report_) consider(*next_heating_report_);
  if (!queue_.empty() && execute_stage_ == 1) {
    const gcode::Words words = gcode::parse_words(queue_.front().text);
    if (words.letter == 'M' && words.code == 109) {
      const long extruder = gcode::whole(words.get('T', tool_));
      if (extruder >= 0 && extruder < static_cast<long>(heaters_.size())) {
        consider(heated_time(static_cast<int>(extruder)));
      }
    }
  }
  return next;
}

double LineBoard::temperature(int extruder, Seconds now) const {
  const Heater& h = heaters_.at(static_cast<std::size_t>(extruder));
  const double aim = std::max(h.target_c, config_.ambient_c);
  return aim + (h.reference_c - aim) *
                   std::exp(-(now - h.reference_time) / config_.heater_time_constant_s);
}

void LineBoard::set_heater(int extruder, double target_c, Seconds now) {
  Heater& h = heaters_.at(static_cast<std::size_t>(extruder));
  h.reference_c = temperature(extruder, now);
  h.reference_time = now;
  h.target_c = target_c;
}

Seconds LineBoard::heated_time(int extruder) const {
  // First-order heater: T(t) = aim + (T0 - aim) e^(-t/tau); reached within the window.
  const Heater& h = heaters_.at(static_cast<std::size_t>(extruder));
  const double gap = h.target_c - h.reference_c;
  if (gap <= config_.temperature_window_c) return h.reference_time;
  return h.reference_time +
         config_.heater_time_constant_s * std::log(gap / config_.temperature_window_c);
}

std::string LineBoard::temperatures(Seconds now) const {
  if (reprapfirmware()) {
    // GCodes::GenerateTemperatureReport(): the current tool, every tool, then the bed.
    std::string text = fmt::format("T:{:.1f} /{:.1f}", temperature(tool_, now),
                                   heaters_[static_cast<std::size_t>(tool_)].target_c);
    for (std::size_t e = 0; e < heaters_.size(); ++e) {
      text += fmt::format(" T{}:{:.1f} /{:.1f}", e, temperature(static_cast<int>(e), now),
                          heaters_[e].target_c);
    }
    return text + fmt::format(" B:{:.1f} /{:.1f}", bed_.reference_c, bed_.target_c);
  }
  std::string text = fmt::format("T:{:.1f} /{:.1f}", temperature(tool_, now),
                                 heaters_[static_cast<std::size_t>(tool_)].target_c);
  text += fmt::format(" B:{:.1f} /{:.1f}", bed_.reference_c, bed_.target_c);
  for (std::size_t e = 0; e < heaters_.size(); ++e) {
    text += fmt::format(" T{}:{:.1f} /{:.1f}", e, temperature(static_cast<int>(e), now),
                        heaters_[e].target_c);
  }
  return text + " @:0 B@:0";
}

std::string LineBoard::describe() const {
  return fmt::format(
      "last line {}, {} commands buffered (head \"{}\", stage {}), {} planner blocks, {} bytes "
      "unparsed{}{}",
      last_line_, queue_.size(), queue_.empty() ? "" : queue_.front().text, execute_stage_,
      planner_.size(), rx_.size(), stalled_ ? ", stalled" : "", killed_ ? ", killed" : "");
}

void LineBoard::record(const Command& command, Seconds now) {
  ++stats_.commands_executed;
  log_.push_back({now, command.line_number, command.text, position_, command.corrupted});
  if (log_sink_) log_sink_(log_.back());
}

void LineBoard::process(Seconds now) {
  if (stalled_ || killed_) return;
  for (;;) {
    // Read lines from the serial buffer while the command buffer has room.
    while (queue_.size() < config_.command_buffer) {
      const std::size_t end = rx_.find_first_of("\r\n");
      if (end == std::string::npos) {
        // Marlin reads an over-long line to its end, keeping only MAX_CMD_SIZE characters:
        // the serial buffer never jams on a line that lost its newline.
        // (RepRapFirmware's limit is on the command: its N and checksum come on top.)
        if (rx_.size() >= config_.max_line + (reprapfirmware() ? 32 : 0)) {
          std::string line = rx_;
          rx_.clear();
          rx_corrupted_.clear();
          line_corrupted_ = false;
          discarding_long_line_ = true;
          take_line(std::move(line));
        }
        break;
      }
      std::string line = rx_.substr(0, end);
      rx_.erase(0, end + 1);
      // Whether the fault injector touched this line: the board knows what its checksum
      // could not (two corruptions whose XOR cancels pass it).
      line_corrupted_ = std::find(rx_corrupted_.begin(), rx_corrupted_.begin() + end + 1, true) !=
                        rx_corrupted_.begin() + end + 1;
      rx_corrupted_.erase(rx_corrupted_.begin(), rx_corrupted_.begin() + end + 1);
      if (discarding_long_line_) {
        discarding_long_line_ = false;  // the rest of a line already refused
        continue;
      }
      const std::uint64_t resets = stats_.resets;
      take_line(std::move(line));
      if (stalled_ || killed_) return;
      if (stats_.resets != resets) break;
    }
    if (queue_.empty()) return;
    const Command command = queue_.front();
    const Step step = execute(command, now);
    if (killed_) return;  // RepRapFirmware's M112, read in turn: the buffer is gone
    if (step == Step::wait) return;
    execute_stage_ = 0;
    next_keepalive_.reset();
    next_heating_report_.reset();
    record(command, now);
    if (step == Step::done) send_ok(command);
    queue_.pop_front();
  }
}

LineBoard::Step LineBoard::execute(const Command& command, Seconds now) {
  const gcode::Words words = gcode::parse_words(command.text);
  if (words.malformed) {
    send(reprapfirmware() ? fmt::format("Error: bad number in \"{}\"", command.text)
                          : fmt::format("echo:Malformed number in \"{}\"", command.text));
    return Step::done;
  }
  const auto keep_alive = [&] {
    // RepRapFirmware sends nothing while a command waits (no busy protocol).
    if (reprapfirmware()) return Step::wait;
    // HOST_KEEPALIVE_FEATURE: `busy: processing` while a command holds the buffer.
    if (!next_keepalive_) next_keepalive_ = now + config_.keepalive_interval_s;
    while (*next_keepalive_ <= now) {
      send("busy: processing");
      *next_keepalive_ += config_.keepalive_interval_s;
    }
    return Step::wait;
  };
  const auto synchronize = [&] { return planner_.empty(); };
  if (words.letter == 'G') {
    switch (words.code) {
      case 0:
      case 1:
        // A move waits for room in the planner, with keep-alives like any busy command.
        if (planner_.size() >= config_.planner_blocks) return keep_alive();
        return move(command, now);
      case 4:
        return Step::done;
      case 20:
        send("echo:Inches are not supported; ignored G20");
        return Step::done;
      case 21:
        return Step::done;
      case 28: {
        if (execute_stage_ == 0) {
          if (!synchronize()) return Step::wait;
          // Drive every axis to its simulated endstop at the homing feed, longest first.
          double longest = 0.0;
          for (std::size_t k = 0; k < 5; ++k) {
            longest = std::max(longest, std::abs(config_.home_position[k] - position_[k]));
          }
          for (std::size_t k = 0; k < 5; ++k) position_[k] = config_.home_position[k];
          BoardPlanner::Move homing;
          homing.duration = trapezoid_seconds(longest, config_.homing_feed_mm_s,
                                              config_.linear_acceleration_mm_s2);
          planner_.push(homing, now);
          execute_stage_ = 1;
        }
        if (!synchronize()) return keep_alive();
        return Step::done;
      }
      case 90:
        absolute_ = true;
        extruder_relative_ = false;
        return Step::done;
      case 91:
        absolute_ = false;
        extruder_relative_ = true;
        return Step::done;
      case 92: {
        const char letters[kJoints] = {'X', 'Y', 'Z', config_.tilt_letter, 'C', 'E'};
        bool any = false;
        for (std::size_t k = 0; k < kJoints; ++k) {
          if (words.has(letters[k])) {
            position_[k] = words.get(letters[k], 0.0);
            any = true;
          }
        }
        if (!any) position_ = {};
        return Step::done;
      }
      case 93:
        inverse_time_ = true;
        return Step::done;
      case 94:
        inverse_time_ = false;
        return Step::done;
      default:
        break;
    }
  } else if (words.letter == 'M') {
    switch (words.code) {
      case 82:
        extruder_relative_ = false;
        return Step::done;
      case 83:
        extruder_relative_ = true;
        return Step::done;
      case 84:
      case 107:
      case 106:
      case 110:
        return Step::done;
      case 104:
      case 109: {
        const long extruder = gcode::whole(words.get('T', tool_));
        if (extruder < 0 || extruder >= static_cast<long>(heaters_.size())) {
          send(fmt::format("echo:Invalid extruder {}", extruder));
          return Step::done;
        }
        if (execute_stage_ == 0) {
          if (words.has('S')) set_heater(static_cast<int>(extruder), words.get('S', 0.0), now);
          execute_stage_ = 1;
          stage_started_ = now;
        }
        if (words.code == 109 && now < heated_time(static_cast<int>(extruder))) {
          // Marlin's wait_for_hotend(): the temperatures once a second while it heats.
          if (!reprapfirmware()) {
            if (!next_heating_report_) next_heating_report_ = now + 1.0;
            while (*next_heating_report_ <= now) {
              send(temperatures(now));
              *next_heating_report_ += 1.0;
            }
          }
          return keep_alive();
        }
        if (words.code == 109) stats_.heater_wait_s += now - stage_started_;
        return Step::done;
      }
      case 140:
        bed_.target_c = words.get('S', 0.0);
        return Step::done;
      case 105:
        // Marlin's M105 answers with its own ok, the temperatures on the same line; so does
        // RepRapFirmware in Marlin compatibility ("ok " and the report).
        send("ok " + temperatures(now));
        return Step::replied;
      case 112:
        if (!reprapfirmware()) break;
        emergency_stop(now);
        return Step::replied;
      case 114:
        if (reprapfirmware()) {
          // GCodes::GetCurrentCoordinates(): the axes, E, then each extruder, the motor counts
          // and the machine coordinates (counts shown as zero: the model has no steps).
          send(fmt::format(
              "X:{:.3f} Y:{:.3f} Z:{:.3f} {}:{:.3f} C:{:.3f} E:{:.3f} E0:{:.1f} E1:{:.1f} Count 0 "
              "0 0 0 0 Machine {:.3f} {:.3f} {:.3f} {:.3f} {:.3f} Bed comp 0.000",
              position_[0], position_[1], position_[2], config_.tilt_letter, position_[3],
              position_[4], position_[5], tool_ == 0 ? position_[5] : 0.0,
              tool_ == 1 ? position_[5] : 0.0, position_[0], position_[1], position_[2],
              position_[3], position_[4]));
          return Step::done;
        }
        send(fmt::format("X:{:.3f} Y:{:.3f} Z:{:.3f} {}:{:.4f} C:{:.4f} E:{:.5f}", position_[0],
                         position_[1], position_[2], config_.tilt_letter, position_[3],
                         position_[4], position_[5]));
        return Step::done;
      case 115:
        if (!reprapfirmware()) break;
        send(
            "FIRMWARE_NAME: RepRapFirmware for Duet 3 (trunnion-simboard) FIRMWARE_VERSION: 3.5 "
            "ELECTRONICS: simulated FIRMWARE_DATE: 2026-01-01");
        return Step::done;
      case 575:
        // M575 P0 S<mode> on the USB channel: 1 and 3 require a checksum or CRC on every
        // line, 4 and 6 a CRC (RRF's GCode dictionary, M575).
        if (!reprapfirmware() || gcode::whole(words.get('P', -1.0)) != 0) break;
        if (words.has('S')) {
          const long mode = gcode::whole(words.get('S', 2.0));
          checksum_required_ = mode == 1 || mode == 3;
          crc_required_ = mode == 4 || mode == 6;
        }
        return Step::done;
      case 400:
        return synchronize() ? Step::done : keep_alive();
      default:
        break;
    }
  } else if (words.letter == 'T') {
    // Marlin's tool_change() finishes the queued moves first.
    if (words.code < 0 || words.code >= static_cast<long>(heaters_.size())) {
      send(fmt::format("echo:Invalid extruder {}", words.code));
      return Step::done;
    }
    if (!synchronize()) return Step::wait;
    tool_ = static_cast<int>(words.code);
    if (!reprapfirmware()) send(fmt::format("echo:Active Extruder: {}", tool_));
    return Step::done;
  }
  ++stats_.unknown_commands;
  send(reprapfirmware() ? fmt::format("Error: {}: Command is not supported", command.text)
                        : fmt::format("echo:Unknown command: \"{}\"", command.text));
  return Step::done;
}

LineBoard::Step LineBoard::move(const Command& command, Seconds now) {
  const gcode::Words words = gcode::parse_words(command.text);
  const char letters[kJoints] = {'X', 'Y', 'Z', config_.tilt_letter, 'C', 'E'};
  JointPosition target = position_;
  for (std::size_t k = 0; k < kJoints; ++k) {
    if (!words.has(letters[k])) continue;
    const double value = words.get(letters[k], 0.0);
    const bool relative = k == 5 ? extruder_relative_ : !absolute_;
    target[k] = relative ? position_[k] + value : value;
  }
  for (std::size_t k = 0; k < 5; ++k) {
    const AxisRange& range = config_.soft_limits[k];
    if (range.limited && (target[k] < range.min || target[k] > range.max)) {
      ++stats_.limit_errors;
      send(fmt::format("Error:Move out of soft limits: {}{:.4f} outside [{}, {}]; move skipped",
                       letters[k], target[k], range.min, range.max));
      return Step::done;
    }
  }
  if (reprapfirmware() && inverse_time_ && words.code == 1 && !words.has('F')) {
    // G93 (RRF 3.5 and later): "an F word must appear on every line which has a G1".
    send("Error: G1: inverse time mode needs an F parameter on every move; move skipped");
    return Step::done;
  }
  if (words.has('F')) feed_mm_min_ = words.get('F', feed_mm_min_);
  double linear2 = 0.0, angular2 = 0.0;
  for (std::size_t k = 0; k < 3; ++k) linear2 += std::pow(target[k] - position_[k], 2);
  for (std::size_t k = 3; k < 5; ++k) angular2 += std::pow(target[k] - position_[k], 2);
  const double extruded = std::abs(target[5] - position_[5]);
  BoardPlanner::Move block;
  for (std::size_t k = 0; k < kJoints; ++k) block.delta[k] = target[k] - position_[k];
  if (inverse_time_) {
    // G93: F is 1 ÷ the move's minutes; the firmware keeps that time, no look-ahead.
    if (feed_mm_min_ > 0.0) block.duration = 60.0 / feed_mm_min_;
  } else {
    // Marlin's feed rule: F is XYZ length per minute; degrees when only rotary axes move;
    // the E length for an extrusion-only move. Its planner then accelerates each block.
    block.nominal_speed = feed_mm_min_ / 60.0;
    if (linear2 > 0.0) {
      block.length = std::sqrt(linear2);
      block.acceleration = config_.linear_acceleration_mm_s2;
    } else if (angular2 > 0.0) {
      block.length = std::sqrt(angular2);
      block.acceleration = config_.rotary_acceleration_deg_s2;
      block.units = 1;
    } else {
      block.length = extruded;
      block.acceleration = config_.extruder_acceleration_mm_s2;
      block.units = 2;
    }
  }
  position_ = target;
  const bool moves =
      block.duration ? *block.duration > 0.0 : block.length > 0.0 && block.nominal_speed > 0.0;
  if (!moves) return Step::done;
  if (starving_ && planner_.empty()) ++stats_.underruns;
  starving_ = false;
  job_started_ = true;
  planner_.push(block, now);
  return Step::done;
}

}  // namespace trunnion::sim
