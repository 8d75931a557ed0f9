// What every simulated motor board is to the BoardRunner (board_runner.hpp): a pure state
// machine fed received bytes and advanced by time, handing over its reply bytes and logging
// each executed command. LineBoard (line_board.hpp) and GrblBoard (grbl_board.hpp)
// implement it; the runner and trunnion-simboard never know which dialect they serve.
#pragma once

#include <array>
#include <cstddef>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "sim/board_planner.hpp"  // Seconds

namespace trunnion::sim {

// Joint order everywhere in the board: X Y Z, tilt (B or A), C, E.
constexpr std::size_t kJoints = 6;
using JointPosition = std::array<double, kJoints>;

// One executed command: when, its line number (if it had one), the command as received
// without N and checksum, and the joint position after it (where the planner will have the
// axes once the command has run, as M114 reports it).
struct LogEntry {
  Seconds time = 0.0;
  std::optional<long> line_number;
  std::string command;
  JointPosition position{};
  // The corrupt fault changed a byte of it and the board's checks still let it through
  // (Marlin's XOR checksum misses two changes that cancel): the board ran a wrong command.
  bool corrupted = false;
};

// `12.345678\tN42\tG1 X1 Y2 F3000\tX:1.000 Y:2.000 Z:0.000 B:0.0000 C:0.0000 E:0.00000`
// (`-` for an unnumbered line).
std::string format_log_entry(const LogEntry& entry, char tilt_letter);

class SimulatedBoard {
 public:
  virtual ~SimulatedBoard() = default;
  // Bytes that arrived on the serial line at `now`.
  virtual void receive(std::string_view bytes, Seconds now) = 0;
  // Lets simulated time pass.
  virtual void advance(Seconds now) = 0;
  // The reply bytes produced so far, handed over once.
  virtual std::string take_output() = 0;
  // When advance() next has something to do, if anything is pending.
  virtual std::optional<Seconds> next_event() const = 0;
  // A disconnect fault fired: the runner closes the link and acknowledges it, once.
  virtual bool wants_disconnect() const { return false; }
  virtual void acknowledge_disconnect() {}
  // Called for each log entry as it happens (for --log files).
  virtual void on_log(std::function<void(const LogEntry&)> sink) = 0;

 protected:
  SimulatedBoard() = default;
  SimulatedBoard(const SimulatedBoard&) = default;
  SimulatedBoard& operator=(const SimulatedBoard&) = default;
};

}  // namespace trunnion::sim
