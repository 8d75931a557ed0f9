// `trunnion console` on a terminal: libedit's line editing and history, and the daemon's
// status pushes printed above the line being typed. On a plain stdin (a pipe, a test) the
// console is run_console() of client.hpp instead.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>

#include "host/client.hpp"

namespace trunnion::host {

// $XDG_STATE_HOME/trunnion/console_history, else ~/.local/state/trunnion/console_history.
std::filesystem::path console_history_path();

// What a status push is worth telling the person at the prompt, from the status before and
// after it: a state change, a new layer (with the progress bar), new board errors. Empty when
// nothing of that changed (temperatures and positions change all the time).
std::string live_status_line(const nlohmann::json& before, const nlohmann::json& after);

// The console on the terminal at stdin/stdout until quit or Ctrl-D; history kept across runs.
int run_terminal_console(const ApiEndpoint& where, std::ostream& err);

}  // namespace trunnion::host
