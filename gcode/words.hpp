// G-code read word by word, and the line checksum: what the streamers and the simulated
// boards both parse.
#pragma once

#include <map>
#include <string_view>

namespace trunnion::gcode {

// A G-code number as a whole number, clamped: a line may say T1e300, and converting
// an out-of-range double is undefined.
long whole(double value);

// Words of a command: letter → number. The first word is the command itself (G1, M104, T0).
struct Words {
  char letter = 0;
  long code = -1;
  std::map<char, double> values;
  bool malformed = false;

  bool has(char c) const { return values.count(c) != 0; }
  double get(char c, double fallback) const {
    auto found = values.find(c);
    return found == values.end() ? fallback : found->second;
  }
};

Words parse_words(std::string_view text);

// CRC-16/XMODEM (polynomial 0x1021, initial value 0, not reflected) of `bytes`: the
// 5-digit line checksum RepRapFirmware 3 accepts after '*' (its CRC16 class in
// src/Storage/CRC16.h, StringParser::LineFinished()).
int line_crc16(std::string_view bytes);

}  // namespace trunnion::gcode
