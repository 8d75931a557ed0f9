#include "host/kin_command.hpp"

#include <fmt/format.h>

#include <array>
#include <functional>
#include <numbers>
#include <string>

#include "io/line_numbers.hpp"
#include "motion/kinematics.hpp"
#include "motion/units.hpp"

namespace trunnion::host {
using motion::kRadiansPerDegree;
namespace {

// Runs `convert` on each non-blank line's N numbers; `convert` returns an error or "".
template <std::size_t N>
int filter_lines(std::istream& in, std::ostream& err,
                 const std::function<std::string(const std::array<double, N>&)>& convert) {
  int status = 0;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (is_blank_or_comment(line)) continue;
    std::array<double, N> values{};
    std::string problem = parse_numbers(line, values);
    if (problem.empty()) problem = convert(values);
    if (!problem.empty()) {
      err << fmt::format("line {}: {}\n", number, problem);
      status = 1;
    }
  }
  return status;
}

std::string format_joints(const motion::JointPosition& j) {
  return fmt::format("{:.6f} {:.6f} {:.6f} {:.6f} {:.6f}", j.linear_mm.x(), j.linear_mm.y(),
                     j.linear_mm.z(), j.tilt_rad / kRadiansPerDegree, j.c_rad / kRadiansPerDegree);
}

}  // namespace

int kin_forward(const profile::MachineProfile& profile, std::istream& in, std::ostream& out,
                std::ostream& err) {
  return filter_lines<5>(in, err, [&](const std::array<double, 5>& v) {
    const motion::JointPosition joints{
        {v[0], v[1], v[2]}, v[3] * kRadiansPerDegree, v[4] * kRadiansPerDegree};
    const motion::ToolPose pose = motion::forward(profile.geometry, joints);
    out << fmt::format("{:.6f} {:.6f} {:.6f} {:.9f} {:.9f} {:.9f}\n", pose.tip_mm.x(),
                       pose.tip_mm.y(), pose.tip_mm.z(), pose.axis.x(), pose.axis.y(),
                       pose.axis.z());
    return std::string();
  });
}

int kin_inverse(const profile::MachineProfile& profile, std::istream& in, std::ostream& out,
                std::ostream& err) {
  return filter_lines<6>(in, err, [&](const std::array<double, 6>& v) {
    const Eigen::Vector3d axis(v[3], v[4], v[5]);
    if (!(axis.norm() > 1e-12)) {
      return std::string("the nozzle axis (nx ny nz) has zero length, expected a direction");
    }
    motion::InverseOptions options;
    options.singular_cone_rad = profile.planning.singular_cone_rad;
    const motion::InverseSolution solution =
        motion::inverse(profile.geometry, motion::ToolPose{{v[0], v[1], v[2]}, axis}, options);
    out << format_joints(solution.branch[0]) << ' ' << format_joints(solution.branch[1]) << '\n';
    return std::string();
  });
}

}  // namespace trunnion::host
