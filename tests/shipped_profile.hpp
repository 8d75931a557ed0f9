// The profiles in machine_profiles/, loaded for tests: one place, so a test names the
// machine it runs on and nothing else.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <string_view>

#include "machine_profiles/profile.hpp"

namespace trunnion::testing {

inline profile::MachineProfile shipped_profile(std::string_view name) {
  const auto loaded = profile::load_profile(std::string(TRUNNION_SOURCE_DIR) +
                                            "/machine_profiles/" + std::string(name) + ".yaml");
  if (!loaded.profile) ADD_FAILURE() << format_diagnostics(loaded.errors);
  return loaded.profile.value_or(profile::MachineProfile{});
}

}  // namespace trunnion::testing
