// The line parser behind every line-oriented input (kin filters, waypoint files).
// parse_number's fast path for plain decimals must agree with from_chars, bit for bit.
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string_view>

#include "machine_profiles/line_numbers.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  std::array<double, 6> values{};
  if (trunnion::parse_numbers(text, values).empty()) {
    for (double v : values)
      if (!std::isfinite(v)) __builtin_trap();
  }
  (void)trunnion::is_blank_or_comment(text);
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
