// The line parser behind every line-oriented input (kin filters, waypoint files).
// parse_number's fast path for plain decimals must agree with from_chars, bit for bit, and so
// must parse_numbers' block and whole-line reads of a line with memory readable after it.
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>

#include "io/line_numbers.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  std::array<double, 6> values{};
  if (trunnion::parse_numbers(text, values).empty()) {
    for (double v : values)
      if (!std::isfinite(v)) __builtin_trap();
  }
  (void)trunnion::is_blank_or_comment(text);
  {
    // The first line, with the rest of the input and 80 bytes that would continue a number
    // readable after it: the same message, and each number from_chars' value of its field.
    const std::string_view line = text.substr(0, std::min(text.find('\n'), text.size()));
    const std::string readable = std::string(text) + std::string(80, '5');
    const std::string_view in_readable(readable.data(), line.size());
    std::array<double, 6> by_line{};
    const std::string problem = trunnion::parse_numbers(
        in_readable, by_line, trunnion::NonFinite::reject, readable.data() + readable.size());
    std::array<double, 6> alone{};
    if (problem != trunnion::parse_numbers(line, alone)) __builtin_trap();
    if (problem.empty()) {
      std::size_t position = 0;
      for (const double value : by_line) {
        const auto field = trunnion::next_field(line, position);
        if (!field) __builtin_trap();
        const std::string_view number = field->front() == '+' ? field->substr(1) : *field;
        double expected = 0.0;
        const auto [end, error] =
            std::from_chars(number.data(), number.data() + number.size(), expected);
        if (error != std::errc() || end != number.data() + number.size()) __builtin_trap();
        if (std::memcmp(&value, &expected, sizeof expected) != 0) __builtin_trap();
      }
    }
  }
  // One field: what from_chars alone accepts (a leading '+' dropped, all consumed, finite).
  const std::string_view field = text.substr(0, std::min<std::size_t>(text.size(), 40));
  const auto parsed = trunnion::parse_number(field);
  const std::string_view digits = !field.empty() && field.front() == '+' ? field.substr(1) : field;
  double expected = 0.0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), expected);
  const bool accepted = !digits.empty() && ptr == digits.data() + digits.size() &&
                        ec == std::errc() && std::isfinite(expected);
  if (parsed.has_value() != accepted) __builtin_trap();
  if (parsed && std::memcmp(&*parsed, &expected, sizeof expected) != 0) __builtin_trap();
  return 0;
}
