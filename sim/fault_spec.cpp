#include "sim/fault_spec.hpp"

#include <charconv>
#include <cmath>
#include <string>

#include "io/line_numbers.hpp"

namespace trunnion::sim {

bool FaultSpec::any() const {
  return corrupt_per_byte > 0 || drop_per_line > 0 || resend_per_line > 0 ||
         lose_ok_per_reply > 0 || stall_after_lines || reset_after_lines || disconnect_after_lines;
}

FaultSpecResult parse_fault_spec(std::string_view text) {
  FaultSpec spec;
  text = trim_blanks(text);
  while (!text.empty()) {
    const std::size_t comma = text.find(',');
    const std::string_view item = trim_blanks(text.substr(0, comma));
    text = comma == std::string_view::npos ? std::string_view{} : text.substr(comma + 1);
    const std::size_t equals = item.find('=');
    if (equals == std::string_view::npos) {
      return {std::nullopt, "fault '" + std::string(item) + "' has no '=value'"};
    }
    const std::string_view name = trim_blanks(item.substr(0, equals));
    const std::string_view value = trim_blanks(item.substr(equals + 1));
    const auto bad_value = [&](const char* expected) {
      return FaultSpecResult{std::nullopt, "fault " + std::string(name) + "=" + std::string(value) +
                                               ": expected " + expected};
    };
    if (name == "corrupt" || name == "drop" || name == "resend" || name == "lose-ok") {
      double rate = 0.0;
      const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), rate);
      if (ec != std::errc{} || end != value.data() + value.size() || !std::isfinite(rate) ||
          rate < 0.0 || rate > 1.0) {
        return bad_value("a rate between 0 and 1");
      }
      (name == "corrupt"  ? spec.corrupt_per_byte
       : name == "drop"   ? spec.drop_per_line
       : name == "resend" ? spec.resend_per_line
                          : spec.lose_ok_per_reply) = rate;
    } else if (name == "stall-after" || name == "reset-after" || name == "disconnect-after") {
      std::uint64_t lines = 0;
      const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), lines);
      if (ec != std::errc{} || end != value.data() + value.size()) {
        return bad_value("a whole number of lines");
      }
      (name == "stall-after"   ? spec.stall_after_lines
       : name == "reset-after" ? spec.reset_after_lines
                               : spec.disconnect_after_lines) = lines;
    } else {
      return {std::nullopt,
              "unknown fault '" + std::string(name) +
                  "' (known: corrupt, drop, resend, lose-ok, stall-after, reset-after, "
                  "disconnect-after)"};
    }
  }
  return {spec, {}};
}

}  // namespace trunnion::sim
