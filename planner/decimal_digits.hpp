// Decimal digits of a number below 10^8 without a loop or a table, for the G-code writer's
// words (the reverse of the job parser's digits_value in io/line_numbers.cpp).
#pragma once

#include <cstdint>

namespace trunnion::planner {

// The 8 decimal digits of `n` (< 10^8), leading zeros included, one a byte as its value 0 to
// 9 (add 0x30 to each byte for the text), the most significant in the lowest byte: stored
// little-endian, they read in order. Split into halves of 4 digits, then pairs, then digits,
// each lane at once: x / 100 is (x * 10486) >> 20 for x < 10^4 and x / 10 is (x * 103) >> 10
// for x < 100 (both exact over those ranges), and no lane's product reaches the next lane.
constexpr std::uint64_t eight_digits(std::uint32_t n) {
  const std::uint64_t halves = (n / 10000) | (static_cast<std::uint64_t>(n % 10000) << 32);
  const std::uint64_t hundreds = ((halves * 10486) >> 20) & 0x0000007F0000007F;
  const std::uint64_t pairs = hundreds | ((halves - 100 * hundreds) << 16);
  const std::uint64_t tens = ((pairs * 103) >> 10) & 0x000F000F000F000F;
  return tens | ((pairs - 10 * tens) << 8);
}

}  // namespace trunnion::planner
