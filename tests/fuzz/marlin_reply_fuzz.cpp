// Board replies through the Marlin reply parser and into the streamer: any bytes give a
// classified reply and a streamer whose bookkeeping stays sane, never a crash or a hang.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "drivers/line_streamer.hpp"
#include "drivers/marlin_reply.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::drivers::LineStreamer streamer({"G28", "G1 X1", "G1 X2", "M105", "G1 X3"});
  double now = 0.0;
  std::size_t start = 0;
  for (int round = 0; start <= text.size() && round < 10000; ++round) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    const std::string_view line = text.substr(start, end - start);
    const trunnion::drivers::MarlinReply reply = trunnion::drivers::parse_marlin_reply(line);
    if (reply.kind == trunnion::drivers::ReplyKind::resend && !reply.line) __builtin_trap();
    streamer.next_bytes(now);
    streamer.on_reply(line, now);
    now += 0.5;
    streamer.on_time(now);
    if (streamer.confirmed_lines() > streamer.total_lines()) __builtin_trap();
    start = end + 1;
  }
  return 0;
}
