// Rounding to whole numbers without libm's calls: the x86-64 baseline has no rounding
// instruction, so std::round and std::floor are calls, and the planner rounds several times a
// waypoint (cells, G-code words, C unwrapping). Bit for bit the library's answers.
#pragma once

#include <cmath>
#include <cstdint>

namespace trunnion::motion {

// 2^52: from here up every double is a whole number.
inline constexpr double kWholeFrom = 4503599627370496.0;

// std::round, bit for bit (sign of zero, NaN and infinities included): below 2^52 the
// truncating conversion is exact and the fraction left is exact; larger values, NaN and
// infinities go to std::round. Branch-free below 2^52, since which way a value rounds is a
// coin toss a predictor would lose.
[[gnu::always_inline]] inline double round_half_away(double x) {
  if (!(std::abs(x) < kWholeFrom)) return std::round(x);
  const auto whole = static_cast<long long>(x);
  const double fraction = x - static_cast<double>(whole);  // exact
  // The step added as an integer (exact, as adding 1.0 to a double below 2^52 is): GCC 12
  // compiles the same step on doubles to a branch on fraction >= 0.5, and this to flags.
  const long long step = (fraction >= 0.5 ? 1 : 0) - (fraction <= -0.5 ? 1 : 0);
  return std::copysign(static_cast<double>(whole + step), x);
}

// std::floor, bit for bit, the same way.
[[gnu::always_inline]] inline double round_down(double x) {
  if (!(std::abs(x) < kWholeFrom)) return std::floor(x);
  double t = static_cast<double>(static_cast<long long>(x));
  t -= static_cast<double>(t > x);
  return std::copysign(t, x);
}

// static_cast<std::int64_t>(std::floor(v)) wherever that is defined (|v| < 2^63): the cast
// truncates toward zero, one less where that went up (from 2^52 on v is whole, t == v).
[[gnu::always_inline]] inline std::int64_t floor_to_int(double v) {
  const auto t = static_cast<std::int64_t>(v);
  return t - (static_cast<double>(t) > v ? 1 : 0);
}

}  // namespace trunnion::motion
