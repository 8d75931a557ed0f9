#include "machine_profiles/line_numbers.hpp"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>

namespace trunnion {
namespace {

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
}

}  // namespace

std::optional<std::string_view> next_field(std::string_view line, std::size_t& position) {
  std::size_t i = position;
  while (i < line.size() && is_space(line[i])) ++i;
  if (i >= line.size()) {
    position = line.size();
    return std::nullopt;
  }
  std::size_t end = i;
  while (end < line.size() && !is_space(line[end])) ++end;
  position = end;
  return line.substr(i, end - i);
}

std::optional<double> parse_number(std::string_view field, NonFinite non_finite) {
  // from_chars does not take a leading '+', which people write.
  const std::string_view digits = !field.empty() && field.front() == '+' ? field.substr(1) : field;
  if (digits.empty()) return std::nullopt;
  double value = 0.0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (ptr != digits.data() + digits.size()) return std::nullopt;
  if (ec == std::errc::result_out_of_range && non_finite == NonFinite::accept) {
    return std::numeric_limits<double>::infinity();
  }
  if (ec != std::errc()) return std::nullopt;
  if (!std::isfinite(value) && non_finite == NonFinite::reject) return std::nullopt;
  return value;
}

std::string parse_numbers(std::string_view line, std::span<double> out, NonFinite non_finite) {
  std::size_t count = 0;
  std::size_t position = 0;
  while (const auto field = next_field(line, position)) {
    if (count == out.size()) {
      return fmt::format("expected {} numbers, found more", out.size());
    }
    const auto value = parse_number(*field, non_finite);
    if (!value) {
      return fmt::format("'{}' is not a {}number", *field,
                         non_finite == NonFinite::reject ? "finite " : "");
    }
    out[count++] = *value;
  }
  if (count != out.size()) return fmt::format("expected {} numbers, found {}", out.size(), count);
  return {};
}

bool read_text_file(const std::filesystem::path& path, std::string& text) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  return !in.bad();
}

bool is_blank_or_comment(std::string_view line) {
  for (char c : line) {
    if (c == '#') return true;
    if (!is_space(c)) return false;
  }
  return true;
}

}  // namespace trunnion
