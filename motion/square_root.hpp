// A square root that is often not needed: the trajectory's trapezoids take the least of a cap
// and a speed reachable within a distance, sqrt(v² + 2 a λ), and the cap nearly always wins.
#pragma once

#include <algorithm>
#include <cmath>

namespace trunnion::motion {

// std::min(m, std::sqrt(y)), bit for bit, without the square root when y >= fl(m * m).
// Then sqrt(y) >= m: the correctly rounded square root is monotone, and sqrt(fl(m * m)) is m
// in binary round-to-nearest wherever m * m neither overflows nor underflows (S. Boldo, "Stupid
// is as stupid does: taking the square root of the square of a floating-point number", 2015),
// here 2^-500 <= m <= 2^500; for m = 0 (either sign), sqrt(y >= 0) >= 0. std::min then
// returns m itself. Any other m, and y NaN, take the square root. A branch, not a select: the
// point is that the answer then waits for neither y nor the root.
[[gnu::always_inline]] inline double min_with_square_root(double m, double y) {
  const bool root_not_below =
      (m >= 0x1p-500 && m <= 0x1p500 && y >= m * m) || (m == 0.0 && y >= 0.0);
  if (root_not_below) [[likely]] {
    return m;
  }
  return std::min(m, std::sqrt(y));
}

}  // namespace trunnion::motion
