#include "host/line_numbers.hpp"

#include <fmt/format.h>

#include <charconv>
#include <cmath>

namespace trunnion {
namespace {

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
}

}  // namespace

std::string parse_numbers(std::string_view line, std::span<double> out) {
  std::size_t count = 0;
  std::size_t i = 0;
  while (true) {
    while (i < line.size() && is_space(line[i])) ++i;
    if (i >= line.size()) break;
    std::size_t end = i;
    while (end < line.size() && !is_space(line[end])) ++end;
    const std::string_view token = line.substr(i, end - i);
    if (count == out.size()) {
      return fmt::format("expected {} numbers, found more", out.size());
    }
    // from_chars does not take a leading '+', which people write.
    const std::string_view digits = token.front() == '+' ? token.substr(1) : token;
    double value = 0.0;
    const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (ec != std::errc() || ptr != digits.data() + digits.size() || !std::isfinite(value) ||
        digits.empty()) {
      return fmt::format("'{}' is not a finite number", token);
    }
    out[count++] = value;
    i = end;
  }
  if (count != out.size()) return fmt::format("expected {} numbers, found {}", out.size(), count);
  return {};
}

bool is_blank_or_comment(std::string_view line) {
  for (char c : line) {
    if (c == '#') return true;
    if (!is_space(c)) return false;
  }
  return true;
}

}  // namespace trunnion
