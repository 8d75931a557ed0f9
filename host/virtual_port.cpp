#include "host/virtual_port.hpp"

#include <fmt/format.h>

#include <cctype>
#include <charconv>

#include "drivers/line_streamer.hpp"
#include "io/line_numbers.hpp"

namespace trunnion::host {
namespace {

std::optional<long> integer(std::string_view s) {
  long value = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (ec != std::errc() || ptr != s.data() + s.size()) return std::nullopt;
  return value;
}

std::string upper_code(std::string_view command) {
  std::string code;
  for (const char c : command) {
    if (c == ' ') break;
    code.push_back(static_cast<char>(std::toupper(static_cast<unsigned char>(c))));
  }
  return code;
}

}  // namespace

std::string virtual_m105(const VirtualBoardState& s) {
  return fmt::format(
      "ok T:{:.2f} /{:.2f} B:{:.2f} /{:.2f} T0:{:.2f} /{:.2f} T1:{:.2f} /{:.2f} @:0 B@:0",
      s.hotend[0], s.hotend_target[0], s.bed, s.bed_target, s.hotend[0], s.hotend_target[0],
      s.hotend[1], s.hotend_target[1]);
}

std::string virtual_m114(const VirtualBoardState& s) {
  return fmt::format("X:{:.3f} Y:{:.3f} Z:{:.3f} E:{:.5f} {}:{:.4f} C:{:.4f}", s.joints[0],
                     s.joints[1], s.joints[2], s.e, s.tilt_letter, s.joints[3], s.joints[4]);
}

HostLine parse_host_line(std::string_view line) {
  HostLine out;
  std::string_view text = trim_whitespace(line);
  // Checksum: '*' and digits at the end, the XOR of every byte before '*'.
  if (const auto star = text.rfind('*'); star != std::string_view::npos) {
    out.has_checksum = true;
    const std::optional<long> sum = integer(trim_whitespace(text.substr(star + 1)));
    out.checksum_ok = sum && *sum == drivers::line_checksum(text.substr(0, star));
    text = text.substr(0, star);
  }
  if (const auto comment = text.find(';'); comment != std::string_view::npos) {
    text = text.substr(0, comment);
  }
  text = trim_whitespace(text);
  if (!text.empty() && (text.front() == 'N' || text.front() == 'n')) {
    std::size_t end = 1;
    while (end < text.size() && (std::isdigit(static_cast<unsigned char>(text[end])) ||
                                 (end == 1 && text[end] == '-'))) {
      ++end;
    }
    out.number = integer(text.substr(1, end - 1));
    if (!out.number) out.checksum_ok = false;  // "N" without digits: not a valid line
    text = trim_whitespace(text.substr(end));
  }
  out.command = std::string(text);
  return out;
}

VirtualReply VirtualMarlin::receive(std::string_view raw, const VirtualBoardState& s) {
  VirtualReply reply;
  const HostLine line = parse_host_line(raw);
  const std::string code = upper_code(line.command);
  if (code == "M112") {  // ahead of every check, as Marlin's emergency parser
    reply.emergency_stop = true;
    reply.lines.push_back("Error:Printer halted. kill() called!");
    return reply;
  }
  const auto resend = [&](const std::string& why) {
    reply.lines.push_back(fmt::format("Error:{}, Last Line: {}", why, last_));
    reply.lines.push_back(fmt::format("Resend: {}", last_ + 1));
    reply.lines.push_back("ok");
  };
  if (line.has_checksum && !line.number) {
    resend("No Line Number with checksum");
    return reply;
  }
  if (line.number) {
    if (!line.checksum_ok) {
      resend("checksum mismatch");
      return reply;
    }
    if (!line.has_checksum) {
      resend("No Checksum with line number");
      return reply;
    }
    if (code == "M110") {
      last_ = *line.number;  // "N-1 M110*15": the next line is N0
      reply.lines.push_back("ok");
      return reply;
    }
    if (*line.number != last_ + 1) {
      resend("Line Number is not Last Line Number+1");
      return reply;
    }
    last_ = *line.number;
  }
  if (line.command.empty()) {
    reply.lines.push_back("ok");
    return reply;
  }
  if (code == "M110") {
    // Unnumbered M110 N<k>.
    const auto n = line.command.find_first_of("Nn", 4);
    if (n != std::string::npos) {
      if (const auto v = integer(trim_whitespace(std::string_view(line.command).substr(n + 1))))
        last_ = *v;
    }
    reply.lines.push_back("ok");
  } else if (code == "M105") {
    if (s.temperatures_known) {
      reply.lines.push_back(virtual_m105(s));
    } else {
      reply.forward = "M105";
      reply.answer_from_model = true;
    }
  } else if (code == "M114") {
    if (s.position_known) {
      reply.lines.push_back(virtual_m114(s));
      reply.lines.push_back("ok");
    } else {
      reply.forward = "M114";
      reply.answer_from_model = true;
    }
  } else if (code == "M115") {
    // Only what this port does: M112 is acted on as it arrives, but M108 and M410 are not
    // handled here, so no EMERGENCY_PARSER; temperatures are polled with M105.
    reply.lines.push_back(
        "FIRMWARE_NAME:trunnion virtual port (Marlin protocol) SOURCE_CODE_URL:local "
        "PROTOCOL_VERSION:1.0 MACHINE_TYPE:5-axis EXTRUDER_COUNT:2");
    reply.lines.push_back("Cap:EMERGENCY_PARSER:0");
    reply.lines.push_back("Cap:AUTOREPORT_TEMP:0");
    reply.lines.push_back("ok");
  } else {
    reply.forward = line.command;
  }
  return reply;
}

}  // namespace trunnion::host
