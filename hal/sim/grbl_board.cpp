#include "hal/sim/grbl_board.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "hal/sim/gcode_words.hpp"
#include "hal/sim/marlin_board.hpp"  // split_received_line

namespace trunnion::hal::sim {
namespace {

// grbl's status codes (report.h / error_codes), those the simulation gives.
constexpr int kExpectedCommandLetter = 1;
constexpr int kBadNumberFormat = 2;
constexpr int kOverflow = 11;  // max characters per line exceeded
constexpr int kUnsupportedCommand = 20;
constexpr int kUndefinedFeedRate = 22;
constexpr int kAlarmLock = 9;        // G-code locked out during alarm or jog state
constexpr int kAlarmAbortCycle = 3;  // reset while in motion

// The joint a word moves: X Y Z, the tilt (A or B), C, and E (a sixth axis, as a grblHAL
// build whose extra axis drives the extruder would name it).
int joint_of(char letter, char tilt_letter) {
  switch (letter) {
    case 'X':
      return 0;
    case 'Y':
      return 1;
    case 'Z':
      return 2;
    case 'C':
      return 4;
    case 'E':
      return 5;
    default:
      return letter == tilt_letter ? 3 : -1;
  }
}

}  // namespace

GrblBoard::GrblBoard(GrblBoardConfig config) : config_(std::move(config)), random_(config_.seed) {
  send("");
  send(config_.banner);
}

bool GrblBoard::chance(double probability) {
  if (probability <= 0.0) return false;
  return std::uniform_real_distribution<double>(0.0, 1.0)(random_) < probability;
}

void GrblBoard::send_ok() {
  if (chance(config_.faults.lose_ok_per_reply)) {
    ++stats_.lost_oks;
    return;
  }
  send("ok");
}

void GrblBoard::fault_reset() {
  // grbl's mc_reset(): a reset with the axes moving loses their position: ALARM:3, and after
  // the banner the lock message; G-code is refused until $X.
  const bool moving = !planner_.empty() && !held_;
  if (moving) send(fmt::format("ALARM:{}", kAlarmAbortCycle));
  ++stats_.fault_resets;
  reset();
  if (moving) {
    alarm_ = true;
    send("[MSG:'$H'|'$X' to unlock]");
  }
}

void GrblBoard::count_run_line() {
  ++lines_run_;
  const FaultSpec& f = config_.faults;
  if (f.stall_after_lines && !stall_done_ && lines_run_ >= *f.stall_after_lines) {
    stall_done_ = true;
    stalled_ = true;
    stats_.stalled = true;
  }
  if (f.disconnect_after_lines && !disconnect_done_ && lines_run_ >= *f.disconnect_after_lines) {
    disconnect_done_ = true;
    wants_disconnect_ = true;
  }
  if (f.reset_after_lines && !reset_done_ && lines_run_ >= *f.reset_after_lines) {
    reset_done_ = true;
    fault_reset();
  }
}

void GrblBoard::send(std::string_view line) {
  output_ += line;
  output_ += "\r\n";
}

std::string GrblBoard::take_output() {
  std::string out;
  out.swap(output_);
  return out;
}

void GrblBoard::reset() {
  // Ctrl-X: buffers and planner gone, the axes where they stopped (grbl would also alarm
  // when reset mid-motion; not modelled), the banner again.
  current_ = interpolated();
  planned_ = current_;
  planner_.clear();
  rx_.clear();
  front_drop_drawn_ = false;
  held_ = false;
  absolute_ = true;
  inverse_time_ = false;
  feed_per_min_.reset();
  ++stats_.resets;
  send("");
  send(config_.banner);
}

void GrblBoard::receive(std::string_view bytes, Seconds now) {
  advance(now);
  for (char c : bytes) {
    ++stats_.bytes_received;
    if (chance(config_.faults.corrupt_per_byte)) {
      // No checksum on grbl: the changed byte is taken as it is (it may even become `?`, `!`,
      // `~` or Ctrl-X).
      c = static_cast<char>(static_cast<unsigned char>(c) ^
                            std::uniform_int_distribution<int>(1, 255)(random_));
      ++stats_.corrupted_bytes;
    }
    if (stalled_) continue;
    switch (static_cast<unsigned char>(c)) {
      case '?':
        ++stats_.status_reports;
        send(status_report());
        continue;
      case '!':
        if (!held_ && !planner_.empty()) {
          block_elapsed_ += now - block_start_;
          block_start_ = now;
        }
        held_ = true;
        continue;
      case '~':
        if (held_) block_start_ = now;
        held_ = false;
        continue;
      case 0x18:
        reset();
        continue;
      default:
        break;
    }
    if (rx_.size() >= config_.rx_buffer_bytes) {
      ++stats_.rx_overflow_bytes;
      continue;
    }
    rx_.push_back(c);
  }
  process(now);
}

void GrblBoard::advance(Seconds now) {
  now_ = now;
  if (stalled_) return;
  if (!held_) {
    while (!planner_.empty()) {
      const Block& block = planner_.front();
      const Seconds end = block_start_ + (block.duration - block_elapsed_);
      if (end > now) break;
      current_ = block.target;
      block_start_ = end;
      block_elapsed_ = 0.0;
      planner_.pop_front();
    }
  }
  process(now);
}

std::optional<Seconds> GrblBoard::next_event() const {
  if (stalled_ || held_ || planner_.empty()) return std::nullopt;
  return block_start_ + planner_.front().duration - block_elapsed_;
}

void GrblBoard::process(Seconds now) {
  while (!stalled_) {
    const std::size_t end = rx_.find_first_of("\r\n");
    if (end == std::string::npos) return;
    // The drop fault, drawn once per line (a line waiting for planner room is tried again).
    if (end > 0 && !front_drop_drawn_ && chance(config_.faults.drop_per_line)) {
      ++stats_.dropped_lines;  // gone before grbl parsed it: no answer
      rx_.erase(0, end + 1);
      continue;
    }
    front_drop_drawn_ = true;
    const std::uint64_t before = stats_.lines;
    if (!execute(std::string_view(rx_).substr(0, end), now)) return;
    rx_.erase(0, end + 1);
    front_drop_drawn_ = false;
    if (stats_.lines != before && end > 0) count_run_line();
  }
}

bool GrblBoard::execute(std::string_view text, Seconds now) {
  const auto error = [this](int code) {
    ++stats_.errors;
    ++stats_.lines;
    send(fmt::format("error:{}", code));
    return true;
  };
  if (text.size() + 1 > config_.max_line) return error(kOverflow);
  // grbl strips comments and ignores N words; the Marlin board's splitter does the same.
  const ReceivedLine received = split_received_line(text);
  const std::string& command = received.command;
  if (command.empty()) {  // an empty line syncs
    ++stats_.lines;
    send_ok();
    return true;
  }
  if (command.starts_with('$')) {  // settings and $X are accepted
    if (command == "$X") alarm_ = false;
    ++stats_.lines;
    log_.push_back({now, std::nullopt, command, planned_});
    if (log_sink_) log_sink_(log_.back());
    send_ok();
    return true;
  }
  if (alarm_) return error(kAlarmLock);
  const Words words = parse_words(command);
  if (words.malformed) return error(kBadNumberFormat);
  if (words.letter != 'G' && words.letter != 'M' && words.letter != 'T') {
    return error(kExpectedCommandLetter);
  }
  for (const auto& [letter, value] : words.values) {
    // F feed, P dwell or parameter, S spindle speed; anything else but an axis is refused.
    if (letter != 'F' && letter != 'P' && letter != 'S' &&
        joint_of(letter, config_.tilt_letter) < 0) {
      return error(kUnsupportedCommand);
    }
  }

  std::optional<Block> move;
  if (words.letter == 'G' && (words.code == 0 || words.code == 1 || words.code == 28)) {
    JointPosition target = planned_;
    if (words.code == 28) {
      target = JointPosition{};  // the stored G28 position, 0 unless set (G28.1)
    } else {
      for (const auto& [letter, value] : words.values) {
        const int j = joint_of(letter, config_.tilt_letter);
        if (j < 0) continue;
        target[static_cast<std::size_t>(j)] =
            absolute_ ? value : planned_[static_cast<std::size_t>(j)] + value;
      }
    }
    // grbl's feed rule: the length in all axes together, mm and degrees alike.
    double length2 = 0.0;
    for (std::size_t j = 0; j < kJoints; ++j) length2 += std::pow(target[j] - planned_[j], 2);
    const double length = std::sqrt(length2);
    double feed = config_.rapid_per_min;
    Seconds duration = 0.0;
    if (words.code == 1) {
      if (inverse_time_) {
        if (!words.has('F') || words.get('F', 0.0) <= 0.0) return error(kUndefinedFeedRate);
        duration = 60.0 / words.get('F', 1.0);  // G93: the move takes 1/F minutes
        feed = length / duration * 60.0;
      } else {
        if (words.has('F')) feed_per_min_ = words.get('F', 0.0);
        if (!feed_per_min_ || *feed_per_min_ <= 0.0) return error(kUndefinedFeedRate);
        feed = *feed_per_min_;
        duration = trapezoid_seconds(length, feed / 60.0, config_.acceleration);
      }
    } else {
      duration = trapezoid_seconds(length, feed / 60.0, config_.acceleration);
    }
    if (length > 0.0) {
      if (planner_.size() >= config_.planner_blocks) return false;  // waits in the buffer
      move = Block{target, duration, feed, received.line_number.value_or(0)};
    }
    planned_ = target;
  } else if (words.letter == 'G') {
    switch (words.code) {
      case 90:
        absolute_ = true;
        break;
      case 91:
        absolute_ = false;
        break;
      case 93:
        inverse_time_ = true;
        break;
      case 94:
        inverse_time_ = false;
        break;
      case 92:  // offsets: the simulation keeps one coordinate system
        for (const auto& [letter, value] : words.values) {
          const int j = joint_of(letter, config_.tilt_letter);
          if (j >= 0) planned_[static_cast<std::size_t>(j)] = value;
        }
        if (planner_.empty()) current_ = planned_;
        break;
      case 4:
      case 17:
      case 21:
      case 54:
        break;
      default:
        return error(kUnsupportedCommand);
    }
  } else if (words.letter == 'M') {
    // Program flow, spindle and coolant; grbl knows no heater (M104/M109: error:20).
    switch (words.code) {
      case 0:
      case 1:
      case 2:
      case 3:
      case 4:
      case 5:
      case 7:
      case 8:
      case 9:
      case 30:
        break;
      default:
        return error(kUnsupportedCommand);
    }
  }

  if (move) {
    if (planner_.empty()) {
      if (moved_) ++stats_.underruns;
      block_start_ = now;
      block_elapsed_ = 0.0;
    }
    planner_.push_back(*move);
    moved_ = true;
  }
  ++stats_.lines;
  log_.push_back({now, std::nullopt, command, planned_});
  if (log_sink_) log_sink_(log_.back());
  send_ok();
  return true;
}

JointPosition GrblBoard::interpolated() const {
  if (planner_.empty()) return current_;
  const Block& block = planner_.front();
  const Seconds elapsed = block_elapsed_ + (held_ ? 0.0 : now_ - block_start_);
  const double f = block.duration > 0.0 ? std::clamp(elapsed / block.duration, 0.0, 1.0) : 1.0;
  JointPosition p{};
  for (std::size_t j = 0; j < kJoints; ++j)
    p[j] = current_[j] + f * (block.target[j] - current_[j]);
  return p;
}

std::string GrblBoard::state() const {
  if (alarm_) return "Alarm";
  if (held_) return "Hold:0";
  return planner_.empty() ? "Idle" : "Run";
}

std::string GrblBoard::status_report() const {
  const JointPosition p = interpolated();
  const double feed = planner_.empty() || held_ ? 0.0 : planner_.front().feed_per_min;
  // grblHAL's report_realtime_status(): Ln after Bf, only while a block with an N runs.
  const std::string line =
      config_.report_line_numbers && !planner_.empty() && planner_.front().line_number > 0
          ? fmt::format("|Ln:{}", planner_.front().line_number)
          : std::string();
  return fmt::format("<{}|MPos:{:.3f},{:.3f},{:.3f},{:.3f},{:.3f}|Bf:{},{}{}|FS:{:.0f},0>", state(),
                     p[0], p[1], p[2], p[3], p[4], config_.planner_blocks - planner_.size(),
                     config_.rx_buffer_bytes - rx_.size(), line, feed);
}

}  // namespace trunnion::hal::sim
