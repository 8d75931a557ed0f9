#include "machine_profiles/line_numbers.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>

namespace trunnion {
namespace {

// ' ', and '\t' '\n' '\v' '\f' '\r', which are 9 to 13: one comparison for the five.
bool is_space(char c) {
  return c == ' ' || static_cast<unsigned char>(c - '\t') < 5;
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

namespace {

// Plain decimals ("-12.3456", "7", ".5"), the bulk of every job file, without the general
// conversion (std::from_chars for double took about 250 ns a number here, ~10% of planning a
// waypoint job). When the digits, as an integer w, are at most 2^53 and there are at most 22
// after the point, w and 10^k are exact doubles and one IEEE division rounds w / 10^k
// correctly: the same double from_chars gives (Clinger's fast path). Anything else (an
// exponent, more digits, nan, a stray character) is left to from_chars.
//
// This reads one from `first` up to the first character that cannot continue it (or `last`)
// and returns where it stopped, the number in `value`; nullptr when what it read is not a
// plain decimal within those bounds. The caller decides whether the stop ends the field.
// Inlined always: called once a field, the call cost a fifth of the scan (GCC would not).
[[gnu::always_inline]] inline const char* scan_plain_decimal(const char* first, const char* last,
                                                             double& value) {
  static constexpr double kPowers[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                       1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                       1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const char* p = first;
  const bool negative = p != last && *p == '-';
  if (negative) ++p;
  // The whole part's digits, then the fraction's: w may wrap past 19 digits, which are
  // refused after the scan.
  std::uint64_t w = 0;
  const auto scan_digits = [&] {
    const char* start = p;
    for (; p != last && static_cast<unsigned>(*p - '0') < 10; ++p) {
      w = w * 10 + static_cast<std::uint64_t>(*p - '0');
    }
    return static_cast<int>(p - start);
  };
  int digits = scan_digits();
  int fraction = 0;
  if (p != last && *p == '.') {
    ++p;
    fraction = scan_digits();
    digits += fraction;
  }
  if (digits == 0 || digits > 19 || w > (std::uint64_t{1} << 53) || fraction > 22) {
    return nullptr;
  }
  const double magnitude = static_cast<double>(w) / kPowers[fraction];
  value = negative ? -magnitude : magnitude;
  return p;
}

std::optional<double> parse_plain_decimal(std::string_view text) {
  const char* last = text.data() + text.size();
  double value = 0.0;
  if (scan_plain_decimal(text.data(), last, value) != last) return std::nullopt;
  return value;
}

}  // namespace

std::optional<double> parse_number(std::string_view field, NonFinite non_finite) {
  // from_chars does not take a leading '+', which people write.
  const std::string_view digits = !field.empty() && field.front() == '+' ? field.substr(1) : field;
  if (digits.empty()) return std::nullopt;
  if (const auto plain = parse_plain_decimal(digits)) return plain;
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
  const char* const begin = line.data();
  const char* const last = begin + line.size();
  for (;;) {
    while (position < line.size() && is_space(line[position])) ++position;
    if (position == line.size()) break;
    if (count == out.size()) {
      return fmt::format("expected {} numbers, found more", out.size());
    }
    // A plain decimal is converted as it is scanned, one pass over the field; any other
    // field (a '+', an exponent, nan, a bad one) goes through next_field and parse_number,
    // which give a plain decimal the same value.
    double value = 0.0;
    const char* stop = scan_plain_decimal(begin + position, last, value);
    if (stop != nullptr && (stop == last || is_space(*stop))) {
      out[count++] = value;
      position = static_cast<std::size_t>(stop - begin);
      continue;
    }
    const auto field = next_field(line, position);
    const auto parsed = parse_number(*field, non_finite);
    if (!parsed) {
      return fmt::format("'{}' is not a {}number", *field,
                         non_finite == NonFinite::reject ? "finite " : "");
    }
    out[count++] = *parsed;
  }
  if (count != out.size()) return fmt::format("expected {} numbers, found {}", out.size(), count);
  return {};
}

bool read_text_file(const std::filesystem::path& path, std::string& text) {
  // One open, one read of the whole file into `text` (plus one to see the end): reading
  // through an istreambuf_iterator went a character at a time into a temporary string,
  // copied after. The size is a hint only (a pipe has none, a file may grow).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  struct stat status {};
  const std::size_t hint = ::fstat(fd, &status) == 0 && status.st_size > 0
                               ? static_cast<std::size_t>(status.st_size)
                               : 0;
  text.resize(hint + 1);
  std::size_t filled = 0;
  bool ok = true;
  for (;;) {
    if (filled == text.size()) text.resize(2 * text.size());
    const ssize_t got = ::read(fd, text.data() + filled, text.size() - filled);
    if (got > 0) {
      filled += static_cast<std::size_t>(got);
    } else if (got == 0) {
      break;
    } else if (errno != EINTR) {
      ok = false;
      break;
    }
  }
  ::close(fd);
  text.resize(filled);
  return ok;
}

bool is_blank_or_comment(std::string_view line) {
  for (char c : line) {
    if (c == '#') return true;
    if (!is_space(c)) return false;
  }
  return true;
}

}  // namespace trunnion
