// The daemon and its clients on the command line: `serve`, `status`, `print`, `pause`,
// `resume`, `cancel`, `estop`, `reset`, `home`, `jog`, `temp`, `gcode`, `console`.
#pragma once

#include <CLI/CLI.hpp>

void add_operator_commands(CLI::App& app, int& status);
