// The profile loader must turn any bytes into either a profile or diagnostics, never a crash.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "machine_profiles/profile.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const auto result = trunnion::profile::parse_profile(text, "fuzz.yaml");
  if (result.profile.has_value() == !result.errors.empty()) __builtin_trap();
  return 0;
}
