#include "gcode/words.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>

namespace trunnion::gcode {

long whole(double value) {
  return static_cast<long>(std::clamp(value, -1e15, 1e15));
}

Words parse_words(std::string_view text) {
  Words words;
  std::size_t i = 0;
  bool first = true;
  while (i < text.size()) {
    if (text[i] == ' ' || text[i] == '\t') {
      ++i;
      continue;
    }
    char letter = text[i];
    if (letter >= 'a' && letter <= 'z') letter = static_cast<char>(letter - 'a' + 'A');
    ++i;
    std::size_t end = i;
    while (end < text.size() && text[end] != ' ' && text[end] != '\t') ++end;
    const std::string_view number = text.substr(i, end - i);
    double value = 0.0;
    if (!number.empty()) {
      const char* begin = number.data();
      if (*begin == '+') ++begin;
      const auto [stop, ec] = std::from_chars(begin, number.data() + number.size(), value);
      if (ec != std::errc{} || stop != number.data() + number.size() || !std::isfinite(value)) {
        words.malformed = true;
      }
    }
    if (first) {
      words.letter = letter;
      words.code = whole(value);
      first = false;
    } else {
      words.values[letter] = value;
    }
    i = end;
  }
  return words;
}

int line_crc16(std::string_view bytes) {
  unsigned crc = 0;
  for (char c : bytes) {
    crc ^= static_cast<unsigned>(static_cast<unsigned char>(c)) << 8;
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 0x8000u) ? (crc << 1) ^ 0x1021u : crc << 1;
    crc &= 0xFFFFu;
  }
  return static_cast<int>(crc);
}

}  // namespace trunnion::gcode
