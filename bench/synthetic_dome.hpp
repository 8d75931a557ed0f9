// The synthetic dome job, one definition for plan_bench (planned in memory) and
// serve_start_bench (written as a waypoint directory): rings of kDomeRing waypoints on a dome
// 150 mm tall, each 0.15 mm above the last and narrowing as it rises, the nozzle tilting
// outwards as it does (0.4 rad at layer 1,000). Waypoint i of a ring starts it (travel) when
// i == 0.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <numbers>

namespace trunnion::bench {

inline constexpr std::size_t kDomeRing = 1000;  // waypoints per layer

struct DomePoint {
  std::array<double, 3> position_mm;
  std::array<double, 3> normal;  // unit
};

inline DomePoint dome_point(std::size_t layer, std::size_t i) {
  const double index = static_cast<double>(layer);
  const double z = 0.15 * (index + 1.0);
  const double radius = 10.0 + 15.0 * std::cos(index * 0.0012);
  const double a = 2.0 * std::numbers::pi * static_cast<double>(i) / 999.0;
  const double tilt = 0.4 * index / 1000.0;
  return {{radius * std::cos(a), radius * std::sin(a), z},
          {std::sin(tilt) * std::cos(a), std::sin(tilt) * std::sin(a), std::cos(tilt)}};
}

}  // namespace trunnion::bench
