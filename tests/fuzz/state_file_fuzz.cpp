// The daemon's state files as read back at start: the job journal and the validation records
// (STATE_DIR/journal.json, validated.json). Any bytes give a value or an error saying why,
// never a crash; what decodes encodes and decodes again to the same.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "host/job_validation.hpp"
#include "host/journal.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  std::string error;
  if (const auto journal = trunnion::host::decode_journal(text, error)) {
    if (journal->lines_sent < journal->lines_acknowledged) __builtin_trap();
    const auto again =
        trunnion::host::decode_journal(trunnion::host::encode_journal(*journal), error);
    if (!again || again->lines_sent != journal->lines_sent || again->job != journal->job) {
      __builtin_trap();
    }
  } else if (error.empty()) {
    __builtin_trap();
  }
  error.clear();
  if (const auto records = trunnion::host::decode_validation_records(text, error)) {
    const auto again = trunnion::host::decode_validation_records(
        trunnion::host::encode_validation_records(*records), error);
    if (!again || again->size() != records->size()) __builtin_trap();
  } else if (error.empty()) {
    __builtin_trap();
  }
  return 0;
}
