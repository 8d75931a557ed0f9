// One line a Marlin board sends, classified. Pure and total: any bytes give a result, so it
// is fuzzed (tests/fuzz/marlin_reply_fuzz.cpp).
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace trunnion::drivers {

enum class ReplyKind {
  ok,           // `ok`, `ok N12 P15 B3` (ADVANCED_OK), `ok T:...` (M105)
  resend,       // `Resend: 12` (RepRapFirmware and old Marlin also `rs 12`)
  line_error,   // `Error:checksum mismatch, Last Line: 11` and the other line errors
  error,        // any other `Error:` / `!!`: the board refused or halted
  busy,         // `busy: processing` (HOST_KEEPALIVE)
  start,        // `start`: the board (re)booted
  echo,         // `echo:...`
  temperature,  // ` T:...` auto-report outside an ok
  other,
};

struct MarlinReply {
  ReplyKind kind = ReplyKind::other;
  std::optional<long> line;          // ok N, Resend N, or an error's Last Line
  std::optional<long> planner_free;  // ok ... P
  std::optional<long> buffer_free;   // ok ... B
  bool temperatures = false;         // an ok carrying T: (the answer to M105)
  bool halted = false;               // an error that means the board stopped (kill, M112)
  std::string text;                  // the line without surrounding whitespace
};

MarlinReply parse_marlin_reply(std::string_view line);

}  // namespace trunnion::drivers
