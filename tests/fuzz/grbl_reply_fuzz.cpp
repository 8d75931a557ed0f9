// grbl replies through the parser and into the grbl streamer: any bytes give a classified
// reply and consistent character counts, never a crash.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "drivers/grbl_streamer.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::drivers::GrblStreamer streamer({"G1 X1", "G1 X2 Y3", "M3 S1000", "G1 X4"});
  double now = 0.0;
  std::size_t start = 0;
  for (int round = 0; start <= text.size() && round < 10000; ++round) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    const std::string_view line = text.substr(start, end - start);
    trunnion::drivers::parse_grbl_reply(line);
    streamer.next_bytes(now);
    streamer.on_reply(line, now);
    now += 0.1;
    streamer.on_time(now);
    if (streamer.bytes_in_flight() > 127) __builtin_trap();
    if (streamer.acknowledged_lines() > streamer.total_lines()) __builtin_trap();
    start = end + 1;
  }
  return 0;
}
