// The daemon's printer state machine, pure: events in, transitions out, every transition
// kept (bounded) with its reason and time so `status` can show how the printer got here.
// No threads, no I/O; the daemon (host/daemon.hpp) feeds it.
#pragma once

#include <cstddef>
#include <deque>
#include <optional>
#include <string>
#include <string_view>

namespace trunnion::host {

enum class PrinterState {
  disconnected,
  connecting,
  idle,
  homing,
  heating,
  printing,
  paused,
  done,
  cancelled,
  error,
  e_stopped,
};

enum class PrinterEvent {
  connect,         // the daemon opens the link
  connected,       // the board answered
  link_lost,       // the link went away
  home,            // G28 sent
  heat,            // a waiting heat-up (M109/M190) sent
  command_done,    // the homing or heating command was acknowledged
  start_print,     // a job began streaming
  pause,           // the job stops at the next safe point and parks
  resume,          // the job continues
  finish,          // every line of the job was acknowledged
  cancel,          // the job was abandoned
  fault,           // the stream failed or the board reported a halt
  emergency_stop,  // M112 went out
  reset,           // the operator cleared an error or e-stop: reconnect
};

std::string_view state_name(PrinterState state);
std::string_view event_name(PrinterEvent event);
std::optional<PrinterState> parse_state(std::string_view name);

// The state an event leads to from `from`, or nullopt when the event is not allowed there.
std::optional<PrinterState> transition(PrinterState from, PrinterEvent event);

// States in which the printer accepts commands that move it (jog, home, gcode, print).
bool accepts_commands(PrinterState state);

struct Transition {
  double time_s = 0.0;
  PrinterState from = PrinterState::disconnected;
  PrinterState to = PrinterState::disconnected;
  PrinterEvent event = PrinterEvent::connect;
  std::string reason;
};

class PrinterStateMachine {
 public:
  explicit PrinterStateMachine(std::size_t history = 64) : history_limit_(history) {}
  // Applies the event; false (and nothing changes) when the table does not allow it.
  bool handle(PrinterEvent event, std::string reason, double time_s);
  PrinterState state() const { return state_; }
  const std::deque<Transition>& history() const { return history_; }
  // The reason of the last transition (why it is in error, what stopped it...).
  const std::string& reason() const;

 private:
  PrinterState state_ = PrinterState::disconnected;
  std::deque<Transition> history_;
  std::size_t history_limit_;
};

// "idle -> homing (home: G28 XY)", for logs.
std::string describe(const Transition& t);

}  // namespace trunnion::host
