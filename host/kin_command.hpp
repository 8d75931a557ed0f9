// `trunnion kin forward|inverse`: the profile's kinematics as a line filter.
//   forward: "X Y Z T C" (mm, mm, mm, deg, deg) -> "x y z nx ny nz" (part frame)
//   inverse: "x y z nx ny nz" -> "X Y Z T C X Y Z T C" (both solutions)
#pragma once

#include <istream>
#include <ostream>

#include "machine_profiles/profile.hpp"

namespace trunnion::host {

// Each reads every line of `in`; a bad line is reported on `err` as "line N: ..." and
// skipped. Returns 0 when every line was good, 1 otherwise.
int kin_forward(const profile::MachineProfile& profile, std::istream& in, std::ostream& out,
                std::ostream& err);
int kin_inverse(const profile::MachineProfile& profile, std::istream& in, std::ostream& out,
                std::ostream& err);

}  // namespace trunnion::host
