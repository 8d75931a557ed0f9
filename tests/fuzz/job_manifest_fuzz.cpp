// The job manifest parser must turn any bytes into either a manifest or diagnostics.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "jobs/native_job.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const auto result = trunnion::planner::parse_job_manifest(text, "fuzz/job.yaml");
  if (result.manifest.has_value() == !result.errors.empty()) __builtin_trap();
  if (result.manifest && result.manifest->layers.empty()) __builtin_trap();
  return 0;
}
