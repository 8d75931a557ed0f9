// Faults the simulated board injects on demand, from a spec such as
// `corrupt=0.01,drop=0.005,resend=0.005,lose-ok=0.001,stall-after=N,reset-after=N,disconnect-after=N`.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace trunnion::sim {

struct FaultSpec {
  double corrupt_per_byte = 0.0;   // each received byte flipped to another value
  double drop_per_line = 0.0;      // a received line vanishes before the board parses it
  double resend_per_line = 0.0;    // a spurious `Resend:` for the line just accepted
  double lose_ok_per_reply = 0.0;  // an `ok` never sent
  std::optional<std::uint64_t> stall_after_lines;       // then no replies, no processing
  std::optional<std::uint64_t> reset_after_lines;       // then a reboot: `start`, state lost
  std::optional<std::uint64_t> disconnect_after_lines;  // then the link closes

  bool any() const;
};

struct FaultSpecResult {
  std::optional<FaultSpec> spec;  // set when `error` is empty
  std::string error;
};

// Parses the spec; an empty string is no faults. Rates are in [0, 1], counts are whole
// numbers of accepted lines.
FaultSpecResult parse_fault_spec(std::string_view text);

}  // namespace trunnion::sim
