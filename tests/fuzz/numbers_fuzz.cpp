// The line parser behind every line-oriented input (kin filters, waypoint files).
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "machine_profiles/line_numbers.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  std::array<double, 6> values{};
  if (trunnion::parse_numbers(text, values).empty()) {
    for (double v : values)
      if (!std::isfinite(v)) __builtin_trap();
  }
  (void)trunnion::is_blank_or_comment(text);
  return 0;
}
