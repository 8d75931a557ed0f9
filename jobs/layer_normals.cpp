#include "jobs/layer_normals.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>

namespace trunnion::planner {
namespace {

enum class Flaw { none, not_finite, zero_length, outlier };

std::string describe(Flaw flaw, const Eigen::Vector3d& normal) {
  switch (flaw) {
    case Flaw::not_finite:
      return fmt::format("normal ({}, {}, {}) is not finite", normal.x(), normal.y(), normal.z());
    case Flaw::zero_length:
      return fmt::format("normal ({}, {}, {}) has zero length", normal.x(), normal.y(), normal.z());
    case Flaw::outlier:
      return fmt::format("normal ({:.3f}, {:.3f}, {:.3f}) points away from both neighbours",
                         normal.x(), normal.y(), normal.z());
    case Flaw::none:
      break;
  }
  return "normal is good";
}

// Angle between two unit vectors, robust against rounding just outside [-1, 1].
double angle_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.dot(b), -1.0, 1.0));
}

}  // namespace

AngleAbove::AngleAbove(double angle_rad) : angle_rad_(angle_rad) {
  constexpr double kMargin = 1e-9;
  const bool decidable = angle_rad > 0.001 && angle_rad < 3.14;
  const double cosine = std::cos(angle_rad);
  not_above_ = decidable ? cosine + kMargin : std::numeric_limits<double>::quiet_NaN();
  above_ = decidable ? cosine - kMargin : std::numeric_limits<double>::quiet_NaN();
}

bool AngleAbove::operator()(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
  const double dot = a.dot(b);
  if (dot > not_above_) return false;
  if (dot < above_) return true;
  return std::acos(std::clamp(dot, -1.0, 1.0)) > angle_rad_;
}

bool repair_normals(Layer& layer, std::vector<Diagnostic>& errors,
                    const NormalRepairOptions& options) {
  std::vector<Waypoint>& points = layer.waypoints;
  const std::size_t n = points.size();
  std::vector<Flaw> flaws(n, Flaw::none);
  for (std::size_t i = 0; i < n; ++i) {
    Eigen::Vector3d& normal = points[i].normal;
    if (!normal.allFinite()) {
      flaws[i] = Flaw::not_finite;
      continue;
    }
    // A finite normal with a component above ~1e154 overflows the plain norm's squares (and
    // normalize() would zero it): its length then comes from the scaled norm.
    double length = normal.norm();
    if (!std::isfinite(length)) length = normal.stableNorm();
    if (length < options.min_length) {
      flaws[i] = Flaw::zero_length;
    } else {
      normal /= length;
    }
  }

  // Outliers are judged on the normals as read, before any repair, so that the result does
  // not depend on the order of the scan.
  const auto good = [&](std::size_t i) { return flaws[i] == Flaw::none; };
  std::vector<Flaw> outliers(n, Flaw::none);
  // Judged once a waypoint: on the dot product, acos only near the threshold.
  const AngleAbove beyond_outlier_angle(options.outlier_angle_rad);
  const auto far = [&](std::size_t a, std::size_t b) {
    return beyond_outlier_angle(points[a].normal, points[b].normal);
  };
  const auto agree = [&](std::size_t a, std::size_t b) {
    return angle_between(points[a].normal, points[b].normal) <= options.neighbour_agreement_rad;
  };
  for (std::size_t i = 0; i < n && n >= 3; ++i) {
    if (!good(i)) continue;
    bool outlier = false;
    if (i == 0) {
      outlier = good(1) && good(2) && far(0, 1) && agree(1, 2);
    } else if (i == n - 1) {
      outlier = good(n - 2) && good(n - 3) && far(n - 1, n - 2) && agree(n - 2, n - 3);
    } else {
      outlier = good(i - 1) && good(i + 1) && far(i, i - 1) && far(i, i + 1) && agree(i - 1, i + 1);
    }
    if (outlier) outliers[i] = Flaw::outlier;
  }
  for (std::size_t i = 0; i < n; ++i)
    if (outliers[i] == Flaw::outlier) flaws[i] = Flaw::outlier;

  bool ok = true;
  const auto reject = [&](std::size_t i, std::string message) {
    errors.push_back(Diagnostic{layer.file.string(), points[i].source_line, 0, std::move(message)});
    ok = false;
  };
  for (std::size_t first = 0; first < n;) {
    if (good(first)) {
      ++first;
      continue;
    }
    std::size_t end = first + 1;
    while (end < n && !good(end)) ++end;
    const std::string what = describe(flaws[first], points[first].normal);
    if (end - first > 1) {
      reject(first, fmt::format("{} bad normals in a row (lines {} to {}), the first: {}; expected "
                                "at most one bad normal between good neighbours",
                                end - first, points[first].source_line, points[end - 1].source_line,
                                what));
    } else if (n == 1) {
      reject(first, fmt::format("{}, and the layer has no other waypoint to repair it from; "
                                "expected a unit normal",
                                what));
    } else {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      if (first > 0) sum += points[first - 1].normal;
      if (end < n) sum += points[end].normal;
      // Neighbours pointing opposite ways average to nothing: there is no direction to take.
      if (sum.norm() < 0.5) {
        reject(first, fmt::format("{}, and its neighbours point opposite ways; expected a unit "
                                  "normal",
                                  what));
      } else {
        points[first].normal = sum.normalized();
        ++layer.repaired_normals;
      }
    }
    first = end;
  }
  return ok;
}

}  // namespace trunnion::planner
