#include "sim/grbl_board.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "gcode/words.hpp"
#include "sim/line_board.hpp"  // split_received_line

namespace trunnion::sim {
namespace {

// grbl's status codes (report.h / error_codes), those the simulation gives.
constexpr int kExpectedCommandLetter = 1;
constexpr int kBadNumberFormat = 2;
constexpr int kOverflow = 11;  // max characters per line exceeded
constexpr int kUnsupportedCommand = 20;
constexpr int kUndefinedFeedRate = 22;
constexpr int kAlarmLock = 9;        // G-code locked out during alarm or jog state
constexpr int kAlarmAbortCycle = 3;  // reset while in motion

constexpr int kNoAxisWords = 26;    // G92 with no axis word (G92 E0 on a build without E)
constexpr int kUnusedWords = 36;    // a word no command takes, such as a letter that is no axis
constexpr int kSecondExtruder = 6;  // axis_of(): the second extruder's own axis

}  // namespace

int GrblBoard::axis_of(char letter) const {
  switch (letter) {
    case 'X':
      return 0;
    case 'Y':
      return 1;
    case 'Z':
      return 2;
    case 'C':
      return 4;
    default:
      break;
  }
  if (letter == config_.tilt_letter) return 3;
  const std::size_t extruder = config_.extruder_letters.find(letter);
  if (extruder == 0) return 5;
  if (extruder == 1) return kSecondExtruder;
  return -1;
}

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
  // Ctrl-X: buffers and planner gone, the axes where they stopped, the banner again; the
  // error lock and a dwell end with it.
  second_extruder_current_ = second_extruder_interpolated();
  second_extruder_planned_ = second_extruder_current_;
  current_ = interpolated();
  planned_ = current_;
  planner_.clear();
  rx_.clear();
  front_drop_drawn_ = false;
  held_ = false;
  absolute_ = true;
  inverse_time_ = false;
  feed_per_min_.reset();
  last_error_ = 0;
  line_number_ = 0;
  dwell_end_.reset();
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
      case 0x18: {
        // As grblHAL's Simulator: in motion `ALARM:3` (the position may be lost), the banner,
        // then locked until $X; at rest the banner alone.
        const bool moving = !planner_.empty() && !held_;
        if (moving) send(fmt::format("ALARM:{}", kAlarmAbortCycle));
        reset();
        if (moving) alarm_ = true;
        if (alarm_) send("[MSG:'$H'|'$X' to unlock]");
        continue;
      }
      default:
        break;
    }
    if (rx_.size() + 1 >= config_.rx_buffer_bytes) {  // the ring keeps one byte free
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
      second_extruder_current_ = block.second_extruder;
      block_start_ = end;
      block_elapsed_ = 0.0;
      planner_.pop_front();
    }
  }
  process(now);
}

std::optional<Seconds> GrblBoard::next_event() const {
  if (stalled_ || held_) return std::nullopt;
  // A dwell under way; one waiting for the moves before it starts when they end (below).
  if (dwell_end_ && planner_.empty()) return std::max(*dwell_end_, now_);
  if (planner_.empty()) return std::nullopt;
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
    last_error_ = code;
    send(fmt::format("error:{}", code));
    return true;
  };
  if (text.size() + 1 > config_.max_line) return error(kOverflow);
  // grbl strips comments and ignores N words; the Marlin board's splitter does the same.
  const ReceivedLine received = split_received_line(text);
  const std::string& command = received.command;
  if (command.empty()) {  // an empty line syncs, and ends the error lock
    ++stats_.lines;
    last_error_ = 0;
    send_ok();
    return true;
  }
  if (command.starts_with("$H")) {
    // Homing once the moves before it have run: the named axes (all without letters) at
    // their home, the alarm lock cleared; answered when done (instantly here).
    if (!planner_.empty()) return false;
    const std::string_view letters = std::string_view(command).substr(2);
    const char axes[5] = {'X', 'Y', 'Z', config_.tilt_letter, 'C'};
    for (std::size_t j = 0; j < 5; ++j) {
      if (letters.empty() || letters.find(axes[j]) != std::string_view::npos) {
        planned_[j] = config_.home_position[j];
      }
    }
    current_ = planned_;
    alarm_ = false;
    last_error_ = 0;
    ++stats_.lines;
    log_.push_back({now, std::nullopt, command, planned_});
    if (log_sink_) log_sink_(log_.back());
    send_ok();
    return true;
  }
  if (command.starts_with('$')) {  // settings and $X are accepted; they end the error lock
    if (command == "$X" && alarm_) send("[MSG:Caution: Unlocked]");
    if (command == "$X") alarm_ = false;
    last_error_ = 0;
    ++stats_.lines;
    log_.push_back({now, std::nullopt, command, planned_});
    if (log_sink_) log_sink_(log_.back());
    send_ok();
    return true;
  }
  if (alarm_) return error(kAlarmLock);
  if (last_error_ != 0) return error(last_error_);  // the error lock
  const gcode::Words words = gcode::parse_words(command);
  if (words.malformed) return error(kBadNumberFormat);
  if (words.letter != 'G' && words.letter != 'M' && words.letter != 'T') {
    return error(kExpectedCommandLetter);
  }
  bool axis_words = false;
  bool unused_words = false;
  for (const auto& [letter, value] : words.values) {
    // F feed, P dwell or parameter, S spindle speed, T tool; a letter that is no axis of
    // this build is an unused word.
    if (axis_of(letter) >= 0) {
      axis_words = true;
    } else if (letter != 'F' && letter != 'P' && letter != 'S' && letter != 'T') {
      unused_words = true;
    }
  }
  if (words.letter == 'G' && words.code == 92 && !axis_words) return error(kNoAxisWords);
  if (unused_words) return error(kUnusedWords);

  std::optional<Block> move;
  if (words.letter == 'G' && (words.code == 0 || words.code == 1 || words.code == 28)) {
    JointPosition target = planned_;
    double second_extruder = second_extruder_planned_;
    if (words.code == 28) {
      target = JointPosition{};  // the stored G28 position, 0 unless set (G28.1)
      second_extruder = 0.0;
    } else {
      for (const auto& [letter, value] : words.values) {
        const int j = axis_of(letter);
        if (j == kSecondExtruder) {
          second_extruder = absolute_ ? value : second_extruder_planned_ + value;
        } else if (j >= 0) {
          target[static_cast<std::size_t>(j)] =
              absolute_ ? value : planned_[static_cast<std::size_t>(j)] + value;
        }
      }
    }
    // grbl's feed rule: the length in all axes together, mm and degrees alike.
    double length2 = std::pow(second_extruder - second_extruder_planned_, 2);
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
      move = Block{target, second_extruder, duration, feed, received.line_number.value_or(0)};
    }
    planned_ = target;
    second_extruder_planned_ = second_extruder;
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
          const int j = axis_of(letter);
          if (j == kSecondExtruder) {
            second_extruder_planned_ = value;
          } else if (j >= 0) {
            planned_[static_cast<std::size_t>(j)] = value;
          }
        }
        if (planner_.empty()) {
          current_ = planned_;
          second_extruder_current_ = second_extruder_planned_;
        }
        break;
      case 4: {
        // The line is taken (its N is Ln:) and answered when the moves before it have run
        // and the dwell has ended; the reports meanwhile come before its ok.
        line_number_ = received.line_number.value_or(0);
        if (!planner_.empty()) return false;
        if (!dwell_end_) dwell_end_ = now + std::max(0.0, words.get('P', 0.0));
        if (now < *dwell_end_) return false;
        dwell_end_.reset();
        break;
      }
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
  line_number_ = received.line_number.value_or(0);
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

double GrblBoard::second_extruder_interpolated() const {
  if (planner_.empty()) return second_extruder_current_;
  const Block& block = planner_.front();
  const Seconds elapsed = block_elapsed_ + (held_ ? 0.0 : now_ - block_start_);
  const double f = block.duration > 0.0 ? std::clamp(elapsed / block.duration, 0.0, 1.0) : 1.0;
  return second_extruder_current_ + f * (block.second_extruder - second_extruder_current_);
}

std::string GrblBoard::state() const {
  if (alarm_) return "Alarm";
  if (held_) return "Hold:0";
  return planner_.empty() ? "Idle" : "Run";
}

std::string GrblBoard::status_report() const {
  const JointPosition p = interpolated();
  const double feed = planner_.empty() || held_ ? 0.0 : planner_.front().feed_per_min;
  // grblHAL's report_realtime_status(): Ln after Bf, the running block's N, or with the
  // planner empty the last line's; none when that is 0.
  const long line_number = planner_.empty() ? line_number_ : planner_.front().line_number;
  const std::string line = config_.report_line_numbers && line_number > 0
                               ? fmt::format("|Ln:{}", line_number)
                               : std::string();
  std::string mpos =
      fmt::format("{:.3f},{:.3f},{:.3f},{:.3f},{:.3f}", p[0], p[1], p[2], p[3], p[4]);
  if (!config_.extruder_letters.empty()) mpos += fmt::format(",{:.3f}", p[5]);
  if (config_.extruder_letters.size() > 1) {
    mpos += fmt::format(",{:.3f}", second_extruder_interpolated());
  }
  return fmt::format("<{}|MPos:{}|Bf:{},{}{}|FS:{:.0f},0>", state(), mpos,
                     config_.planner_blocks - planner_.size(),
                     config_.rx_buffer_bytes - 1 - rx_.size(), line, feed);
}

}  // namespace trunnion::sim
