// What a host (OctoPrint, Printrun) sends to the virtual serial port, line by line through
// the virtual Marlin: any bytes give replies or one forwarded command, never a crash, and
// every line is answered (an ok, a resend request, or a command whose ok comes later).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "host/virtual_port.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::host::VirtualMarlin marlin;
  const trunnion::host::VirtualBoardState state;
  std::size_t start = 0;
  for (int round = 0; start <= text.size() && round < 10000; ++round) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    const trunnion::host::VirtualReply reply =
        marlin.receive(text.substr(start, end - start), state);
    if (reply.lines.empty() && !reply.forward) __builtin_trap();
    if (reply.forward && reply.forward->find('\n') != std::string::npos) __builtin_trap();
    start = end + 1;
  }
  return 0;
}
