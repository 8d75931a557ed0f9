#include "host/printer_state.hpp"

#include <array>
#include <utility>

namespace trunnion::host {
namespace {

using S = PrinterState;
using E = PrinterEvent;

constexpr std::array<std::string_view, 11> kStateNames = {
    "disconnected", "connecting", "idle",      "homing", "heating",  "printing",
    "paused",       "done",       "cancelled", "error",  "e-stopped"};
constexpr std::array<std::string_view, 14> kEventNames = {
    "connect", "connected", "link_lost", "home",   "heat",  "command_done",   "start_print",
    "pause",   "resume",    "finish",    "cancel", "fault", "emergency_stop", "reset"};

struct Row {
  S from;
  E event;
  S to;
};

// The whole table. Events not listed for a state are refused. Emergency stop and link loss
// are handled before the table (from every state).
constexpr Row kTable[] = {
    {S::disconnected, E::connect, S::connecting},
    {S::connecting, E::connected, S::idle},
    {S::connecting, E::fault, S::error},
    // Ready states: idle, and the end of the last job.
    {S::idle, E::home, S::homing},
    {S::done, E::home, S::homing},
    {S::cancelled, E::home, S::homing},
    {S::idle, E::heat, S::heating},
    {S::done, E::heat, S::heating},
    {S::cancelled, E::heat, S::heating},
    {S::idle, E::start_print, S::printing},
    {S::done, E::start_print, S::printing},
    {S::cancelled, E::start_print, S::printing},
    {S::homing, E::command_done, S::idle},
    {S::heating, E::command_done, S::idle},
    {S::homing, E::fault, S::error},
    {S::heating, E::fault, S::error},
    {S::idle, E::fault, S::error},
    {S::done, E::fault, S::error},
    {S::cancelled, E::fault, S::error},
    {S::printing, E::pause, S::paused},
    {S::paused, E::resume, S::printing},
    {S::printing, E::finish, S::done},
    {S::printing, E::cancel, S::cancelled},
    {S::paused, E::cancel, S::cancelled},
    {S::printing, E::fault, S::error},
    {S::paused, E::fault, S::error},
    {S::error, E::reset, S::connecting},
    {S::e_stopped, E::reset, S::connecting},
};

}  // namespace

std::string_view state_name(PrinterState state) {
  return kStateNames[static_cast<std::size_t>(state)];
}

std::string_view event_name(PrinterEvent event) {
  return kEventNames[static_cast<std::size_t>(event)];
}

std::optional<PrinterState> parse_state(std::string_view name) {
  for (std::size_t i = 0; i < kStateNames.size(); ++i) {
    if (kStateNames[i] == name) return static_cast<PrinterState>(i);
  }
  return std::nullopt;
}

std::optional<PrinterState> transition(PrinterState from, PrinterEvent event) {
  if (event == E::emergency_stop) return S::e_stopped;  // from anywhere, even twice
  if (event == E::link_lost) {
    // An e-stopped printer stays e-stopped: the operator must see why it halted.
    if (from == S::e_stopped || from == S::disconnected) return std::nullopt;
    return S::disconnected;
  }
  for (const Row& row : kTable) {
    if (row.from == from && row.event == event) return row.to;
  }
  return std::nullopt;
}

bool accepts_commands(PrinterState state) {
  return state == S::idle || state == S::done || state == S::cancelled;
}

bool PrinterStateMachine::handle(PrinterEvent event, std::string reason, double time_s) {
  const std::optional<PrinterState> to = transition(state_, event);
  if (!to) return false;
  history_.push_back(Transition{time_s, state_, *to, event, std::move(reason)});
  while (history_.size() > history_limit_) history_.pop_front();
  state_ = *to;
  return true;
}

const std::string& PrinterStateMachine::reason() const {
  static const std::string none;
  return history_.empty() ? none : history_.back().reason;
}

std::string describe(const Transition& t) {
  std::string text = std::string(state_name(t.from)) + " -> " + std::string(state_name(t.to)) +
                     " (" + std::string(event_name(t.event));
  if (!t.reason.empty()) text += ": " + t.reason;
  return text + ")";
}

}  // namespace trunnion::host
