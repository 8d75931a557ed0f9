// An error in something the user gave us, located so that an editor can jump to it.
#pragma once

#include <string>
#include <vector>

namespace trunnion {

struct Diagnostic {
  std::string file;
  int line = 0;    // 1-based; 0 when the whole file is meant
  int column = 0;  // 1-based; 0 when the whole line is meant
  std::string message;
};

// "file:line:col: message", leaving out the parts that are zero.
std::string format_diagnostic(const Diagnostic& diagnostic);

// All of them, one per line.
std::string format_diagnostics(const std::vector<Diagnostic>& diagnostics);

}  // namespace trunnion
