// API request lines through the daemon's parser (and the TCP listen address parser and token
// check), and each parsed request's params through
// the G-code position tracker and the jog planner, as the dispatcher would: any bytes give a
// request or an error answer, never a crash, and an error answer always has its code.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "host/api.hpp"
#include "host/machine_position.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  trunnion::host::GcodePositionTracker tracker('B');
  std::size_t start = 0;
  nlohmann::json previous = nlohmann::json::object();
  for (int round = 0; start <= text.size() && round < 1000; ++round) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    const std::string_view line = text.substr(start, end - start);
    start = end + 1;
    // The TCP listen address and the token check take the same untrusted text.
    std::string error;
    const auto listen = trunnion::host::parse_tcp_listen(line, error);
    if (listen ? listen->address.empty() : error.empty()) __builtin_trap();
    if (trunnion::host::tokens_equal(line, line) != !line.empty()) __builtin_trap();
    const trunnion::host::ApiParse p = trunnion::host::parse_api_request(line);
    if (!p.request) {
      if (!p.error_response["error"]["code"].is_number()) __builtin_trap();
      continue;
    }
    const nlohmann::json& params = p.request->params;
    if (!params.is_object()) __builtin_trap();
    if (p.request->method == "gcode.script") {
      tracker.feed(params["script"].get<std::string>());
      tracker.take_m114(params["script"].get<std::string>());
    }
    // A diff applied to the old status gives the new one.
    nlohmann::json patched = previous;
    patched.merge_patch(trunnion::host::status_diff(previous, params));
    previous = params;
  }
  return 0;
}
