// What the simulated grblHAL board parses: any bytes as a serial stream — lines, realtime
// bytes (? ! ~ Ctrl-X) and overflow — fed in two pieces with time between. Every line gets
// exactly one answer, the buffer never exceeds its size, and nothing crashes.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "sim/grbl_board.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::sim::GrblBoard board;
  board.take_output();
  const std::size_t half = size / 2;
  board.receive(text.substr(0, half), 0.0);
  board.advance(0.5);
  board.receive(text.substr(half), 0.5);
  // Let simulated time run out the planner, bounded (a feed hold may keep it).
  for (int step = 0; step < 10000; ++step) {
    const auto next = board.next_event();
    if (!next) break;
    board.advance(*next);
  }
  if (board.rx_used() > 128) __builtin_trap();
  if (board.statistics().errors > board.statistics().lines) __builtin_trap();
  const std::string out = board.take_output();
  const auto oks = static_cast<std::uint64_t>(std::count(out.begin(), out.end(), '\n'));
  // Every executed or refused line was answered (reports and banners add more lines).
  if (oks < board.statistics().lines) __builtin_trap();
  return 0;
}
