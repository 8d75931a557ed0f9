#include "host/kin_command.hpp"

#include <gtest/gtest.h>

#include <sstream>

#include "machine_profiles/line_numbers.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

profile::MachineProfile reference_profile() {
  return testing::shipped_profile("bc-table-reference");
}

TEST(KinCommand, ForwardPrintsTipAndAxisInThePartFrame) {
  std::istringstream in("0 0 40.5 0 0\n\n10 0 40.5 90 0\n");
  std::ostringstream out, err;
  EXPECT_EQ(kin_forward(reference_profile(), in, out, err), 0) << err.str();
  // B = 90 deg: the nozzle lies along -X of the part; machine (10, 0, 40.5) is part
  // (-40.5, 0, 10) lifted by the origin offset.
  EXPECT_EQ(out.str(),
            "0.000000 0.000000 0.000000 0.000000000 0.000000000 1.000000000\n"
            "-40.500000 0.000000 -30.500000 -1.000000000 0.000000000 0.000000000\n");
}

TEST(KinCommand, InversePrintsBothBranchesAndForwardTakesThemBack) {
  const auto profile = reference_profile();
  std::istringstream in("12.5 -3 4 0.2 -0.1 0.97\n");
  std::ostringstream out, err;
  ASSERT_EQ(kin_inverse(profile, in, out, err), 0) << err.str();
  std::array<double, 10> joints{};
  ASSERT_EQ(parse_numbers(out.str(), joints), "");
  EXPECT_NEAR(joints[3], -joints[8], 1e-6) << "the second branch negates the tilt";
  for (int branch = 0; branch < 2; ++branch) {
    std::ostringstream line;
    for (int k = 0; k < 5; ++k) line << joints[branch * 5 + k] << ' ';
    std::istringstream fin(line.str());
    std::ostringstream fout, ferr;
    ASSERT_EQ(kin_forward(profile, fin, fout, ferr), 0);
    std::array<double, 6> pose{};
    ASSERT_EQ(parse_numbers(fout.str(), pose), "");
    EXPECT_NEAR(pose[0], 12.5, 1e-4);
    EXPECT_NEAR(pose[1], -3.0, 1e-4);
    EXPECT_NEAR(pose[2], 4.0, 1e-4);
    const Eigen::Vector3d axis = Eigen::Vector3d(0.2, -0.1, 0.97).normalized();
    EXPECT_NEAR(pose[3], axis.x(), 1e-6);
    EXPECT_NEAR(pose[5], axis.z(), 1e-6);
  }
}

TEST(KinCommand, BadLinesAreNumberedAndTheRestStillConverted) {
  std::istringstream in("1 2 3 0 0 1\n1 2 3 0 0\n1 2 3 0 0 0\n1 2 3 nan 0 1\n4 5 6 0 0 1\n");
  std::ostringstream out, err;
  EXPECT_EQ(kin_inverse(reference_profile(), in, out, err), 1);
  EXPECT_EQ(err.str(),
            "line 2: expected 6 numbers, found 5\n"
            "line 3: the nozzle axis (nx ny nz) has zero length, expected a direction\n"
            "line 4: 'nan' is not a finite number\n");
  const std::string converted = out.str();
  EXPECT_EQ(std::count(converted.begin(), converted.end(), '\n'), 2);
}

TEST(LineNumbers, ParsesExactlyTheCountAsked) {
  std::array<double, 3> v{};
  EXPECT_EQ(parse_numbers("  1 +2.5\t-3e2 ", v), "");
  EXPECT_EQ(v[1], 2.5);
  EXPECT_EQ(v[2], -300.0);
  EXPECT_EQ(parse_numbers("1 2 3 4", v), "expected 3 numbers, found more");
  EXPECT_EQ(parse_numbers("1 2", v), "expected 3 numbers, found 2");
  EXPECT_EQ(parse_numbers("1 2 0x3", v), "'0x3' is not a finite number");
  EXPECT_EQ(parse_numbers("1 2 +", v), "'+' is not a finite number");
  EXPECT_TRUE(is_blank_or_comment("   # note"));
  EXPECT_FALSE(is_blank_or_comment(" 1 # note"));
}

}  // namespace
}  // namespace trunnion::host
