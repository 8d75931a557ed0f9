#include "drivers/marlin_reply.hpp"

#include <charconv>
#include <limits>

#include "io/line_numbers.hpp"

namespace trunnion::drivers {
namespace {

bool starts_with_nocase(std::string_view text, std::string_view prefix) {
  if (text.size() < prefix.size()) return false;
  for (std::size_t i = 0; i < prefix.size(); ++i) {
    char c = text[i];
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    if (c != prefix[i]) return false;
  }
  return true;
}

// The whole number at the start of `text` (after blanks), if there is one.
std::optional<long> leading_number(std::string_view text) {
  text = trim_whitespace(text);
  long value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc{} || end == text.data()) return std::nullopt;
  return value;
}

bool contains(std::string_view text, std::string_view what) {
  return text.find(what) != std::string_view::npos;
}

}  // namespace

MarlinReply parse_marlin_reply(std::string_view line) {
  MarlinReply reply;
  const std::string_view text = trim_whitespace(line);
  reply.text = std::string(text);
  if (text == "ok" || starts_with_nocase(text, "ok ")) {
    reply.kind = ReplyKind::ok;
    // Words after ok: N<line> P<planner free> B<buffer free>, or the temperatures of M105.
    std::string_view rest = text.substr(2);
    while (!rest.empty()) {
      rest = trim_whitespace(rest);
      const std::size_t space = rest.find(' ');
      const std::string_view word = rest.substr(0, space);
      rest = space == std::string_view::npos ? std::string_view{} : rest.substr(space);
      if (word.size() >= 2 && word[1] == ':') {
        if (word[0] == 'T') reply.temperatures = true;
        continue;
      }
      if (word.size() < 2) continue;
      const std::optional<long> value = leading_number(word.substr(1));
      if (!value) continue;
      if (word[0] == 'N') reply.line = value;
      if (word[0] == 'P') reply.planner_free = value;
      if (word[0] == 'B') reply.buffer_free = value;
    }
    return reply;
  }
  if (starts_with_nocase(text, "resend:") || starts_with_nocase(text, "rs ")) {
    reply.kind = ReplyKind::resend;
    // Which prefix matched, case-insensitively as it was matched ("Rs 2" once fell to the
    // 7-character branch and read past the end: found by the fuzzer).
    const std::size_t prefix = starts_with_nocase(text, "rs ") ? 3 : 7;
    reply.line = leading_number(text.substr(prefix));
    if (!reply.line) reply.kind = ReplyKind::other;
    return reply;
  }
  if (starts_with_nocase(text, "error:") || starts_with_nocase(text, "!!")) {
    const bool line_problem = contains(text, "checksum") || contains(text, "Line Number") ||
                              contains(text, "Line too long") || contains(text, "No Checksum") ||
                              contains(text, "No Line Number");
    reply.kind = line_problem ? ReplyKind::line_error : ReplyKind::error;
    const std::size_t last = text.find("Last Line:");
    if (last != std::string_view::npos) reply.line = leading_number(text.substr(last + 10));
    reply.halted = starts_with_nocase(text, "!!") || contains(text, "halted") ||
                   contains(text, "kill()") || contains(text, "Killed");
    return reply;
  }
  if (starts_with_nocase(text, "emergency stop!")) {
    // RepRapFirmware's answer to M112 (GCodes, case 112): it has stopped.
    reply.kind = ReplyKind::error;
    reply.halted = true;
    return reply;
  }
  if (starts_with_nocase(text, "busy:")) {
    reply.kind = ReplyKind::busy;
  } else if (text == "start") {
    reply.kind = ReplyKind::start;
  } else if (starts_with_nocase(text, "echo:")) {
    reply.kind = ReplyKind::echo;
  } else if (text.size() >= 2 && text[0] == 'T' && text[1] == ':') {
    reply.kind = ReplyKind::temperature;
  }
  return reply;
}

}  // namespace trunnion::drivers
