// What the simulated board parses: received lines (N, checksum, command), its fault spec
// (trunnion-simboard --faults) and whole byte streams fed to the board. Any bytes give a
// result or an error message, never a crash.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "sim/fault_spec.hpp"
#include "sim/line_board.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const trunnion::sim::ReceivedLine line = trunnion::sim::split_received_line(text);
  if (line.checksum && (*line.checksum < 0 || *line.checksum > 255)) __builtin_trap();
  if (line.computed_checksum < 0 || line.computed_checksum > 255) __builtin_trap();
  if (line.computed_crc16 < 0 || line.computed_crc16 > 0xFFFF) __builtin_trap();
  if (line.checksum_digits > 5 || (line.checksum_digits > 0 && !line.star)) __builtin_trap();

  const trunnion::sim::FaultSpecResult faults = trunnion::sim::parse_fault_spec(text);
  if (faults.spec.has_value() == !faults.error.empty()) __builtin_trap();

  trunnion::sim::BoardConfig config;
  config.soft_limits[0] = {true, -200.0, 200.0};
  // The same bytes to the Marlin board and to the RepRapFirmware one.
  for (const trunnion::sim::BoardConfig& c :
       {config, trunnion::sim::reprapfirmware_board(config)}) {
    trunnion::sim::LineBoard board(c);
    board.receive(text, 0.0);
    // Let simulated time run out whatever was queued (heaters, homing, moves), bounded.
    for (int step = 0; step < 10000; ++step) {
      const auto next = board.next_event();
      if (!next) break;
      board.advance(*next);
    }
    board.take_output();
  }
  return 0;
}
