#include "io/diagnostic.hpp"

#include <fmt/format.h>

namespace trunnion {

std::string format_diagnostic(const Diagnostic& d) {
  std::string located = d.file;
  if (d.line > 0) {
    located += fmt::format(":{}", d.line);
    if (d.column > 0) located += fmt::format(":{}", d.column);
  }
  return located + ": " + d.message;
}

std::string format_diagnostics(const std::vector<Diagnostic>& diagnostics) {
  std::string text;
  for (const Diagnostic& d : diagnostics) text += format_diagnostic(d) + "\n";
  return text;
}

}  // namespace trunnion
