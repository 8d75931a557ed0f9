#include "io/line_numbers.hpp"

#include <fmt/format.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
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

constexpr double kPowers[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                              1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                              1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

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

#if defined(__SSE2__)
constexpr std::uint64_t kWholePowersOfTen[] = {1,      10,      100,      1000,     10000,
                                               100000, 1000000, 10000000, 100000000};

// The plain decimal scan without a loop, for a field with 24 readable bytes from `first`
// (`first` < `last`): a field of the form [-]digits[.digits], at most 8 digits each side,
// ending within 16 bytes at a space or at `last`. The digit loops' exits (a field's length
// is a coin toss) cost a mispredicted branch or two a number; here the field's end, point and
// digit counts come from masks of one 16-byte block, and each side's digits from one 8-byte
// load, converted in three multiplications. The value is scan_plain_decimal's: the same
// integer w of all the digits (below 10^16, exact) divided by the same 10^fraction.
// Returns where the field ends, nullptr when the block does not decide (another form, a
// longer field): then the loop decides.
constexpr std::size_t kBlockReadable = 24;

// The `count` (0 to 8) digits at the low end of `chars` (the first in the lowest byte) as a
// number: moved to the top with zero bytes (leading zeros) below, then the pairs, quads and
// the eight combined (bytes & 0x0F: what follows the digits is shifted out first).
[[gnu::always_inline]] inline std::uint64_t digits_value(std::uint64_t chars, unsigned count) {
  std::uint64_t v = count == 0 ? 0 : chars << (64 - 8 * count);
  v = ((v & 0x0F0F0F0F0F0F0F0F) * 2561) >> 8;
  v = ((v & 0x00FF00FF00FF00FF) * 6553601) >> 16;
  return ((v & 0x0000FFFF0000FFFF) * 42949672960001) >> 32;
}

[[gnu::always_inline]] inline std::uint64_t load_8(const char* p) {
  std::uint64_t chars = 0;
  std::memcpy(&chars, p, sizeof chars);
  return chars;
}

// The value of a plain decimal field at `first` (24 bytes readable from it) whose sign (0 or
// 1 for '-'), point (at `at`, or its end when it has none) and digit counts (at most 8 each
// side, 1 at least in all) are known: the integer w of all its digits (below 10^16, exact)
// over 10^fraction_digits, one correctly rounded division (scan_plain_decimal's double).
[[gnu::always_inline]] inline double plain_value(const char* first, unsigned sign, unsigned at,
                                                 unsigned whole_digits, unsigned fraction_digits) {
  const std::uint64_t whole_chars = load_8(first + sign);
  const std::uint64_t fraction_chars = load_8(first + at + 1);
  std::uint64_t w = 0;
  if (fraction_digits != 0 && whole_digits + fraction_digits <= 8) {
    // All the digits fit one conversion (most fields: "15.1587", "-0.577596"): the
    // fraction's moved up against the whole part's, over the point. The same integer.
    const std::uint64_t whole_part = whole_chars & ((std::uint64_t{1} << (8 * whole_digits)) - 1);
    w = digits_value(whole_part | (fraction_chars << (8 * whole_digits)),
                     whole_digits + fraction_digits);
  } else {
    w = digits_value(whole_chars, whole_digits) * kWholePowersOfTen[fraction_digits] +
        digits_value(fraction_chars, fraction_digits);
  }
  // w < 10^16 converts as a signed integer (no branch for the unsigned range); the sign is
  // set as a bit (-magnitude, -0 for 0), not a branch: it is a coin toss.
  const double magnitude =
      static_cast<double>(static_cast<std::int64_t>(w)) / kPowers[fraction_digits];
  return std::bit_cast<double>(std::bit_cast<std::uint64_t>(magnitude) |
                               (static_cast<std::uint64_t>(sign) << 63));
}

[[gnu::always_inline]] inline const char* scan_plain_decimal_block(const char* first,
                                                                   const char* last,
                                                                   double& value) {
  const __m128i block = _mm_loadu_si128(reinterpret_cast<const __m128i*>(first));
  const __m128i offsets = _mm_sub_epi8(block, _mm_set1_epi8('0'));
  // c - '0' at most 9, unsigned: a digit.
  const __m128i digit = _mm_cmpeq_epi8(_mm_min_epu8(offsets, _mm_set1_epi8(9)), offsets);
  const __m128i point = _mm_cmpeq_epi8(block, _mm_set1_epi8('.'));
  const auto available = static_cast<std::size_t>(last - first);
  const std::uint32_t in_line = available >= 16 ? 0xFFFFu : (1u << available) - 1;
  const auto digits = static_cast<std::uint32_t>(_mm_movemask_epi8(digit)) & in_line;
  const auto points = static_cast<std::uint32_t>(_mm_movemask_epi8(point)) & in_line;
  const unsigned sign = *first == '-' ? 1 : 0;
  // The run of digits and points after the sign, and where it ends.
  const unsigned end = sign + static_cast<unsigned>(std::countr_one((digits | points) >> sign));
  if (end >= 16 || (end < available && !is_space(first[end]))) return nullptr;
  const std::uint32_t field_points = points & ((1u << end) - 1);
  if ((field_points & (field_points - 1)) != 0) return nullptr;  // two points: not plain
  const unsigned at =
      field_points != 0 ? static_cast<unsigned>(std::countr_zero(field_points)) : end;
  const unsigned whole_digits = at - sign;
  const unsigned fraction_digits = field_points != 0 ? end - at - 1 : 0;
  if (whole_digits + fraction_digits == 0 || whole_digits > 8 || fraction_digits > 8) {
    return nullptr;
  }
  value = plain_value(first, sign, at, whole_digits, fraction_digits);
  return first + end;
}

// A whole line of plain decimals at once, for a line of at most 64 bytes with 80 readable
// from its start: each number paid its own white space loop, readable check and block scan;
// here one pass of four 16-byte blocks gives masks of white space, digits, points and '-'
// over the line, the fields' starts and ends come from the white space mask by bit
// operations, and each field's value is scan_plain_decimal_block's (plain_value, the same
// checks on the same sign, point and digit counts, so the same double, and the field must
// be shorter than 16 bytes, as there). True with `out` filled when the line is exactly
// out.size() such fields, nothing but white space around them; false for anything else (a
// field of another form, another count, another character), which the field-by-field loop
// then reads, with its values and messages.
constexpr std::size_t kLineBlock = 64;
constexpr std::size_t kLineReadable = kLineBlock + 16;  // a field near the end loads 8 bytes

struct LineMasks {
  std::uint64_t space = 0;
  std::uint64_t digit = 0;
  std::uint64_t point = 0;
  std::uint64_t minus = 0;
  std::uint64_t newline = 0;  // (white space too) for a line whose end is not known yet
};

[[gnu::always_inline]] inline std::uint64_t mask_bits(__m128i lanes, unsigned block) {
  return static_cast<std::uint64_t>(static_cast<std::uint32_t>(_mm_movemask_epi8(lanes)))
         << (16 * block);
}

[[gnu::always_inline]] inline LineMasks line_masks(const char* first) {
  LineMasks masks;
  for (unsigned block = 0; block < 4; ++block) {
    const __m128i bytes = _mm_loadu_si128(reinterpret_cast<const __m128i*>(first + 16 * block));
    // is_space: ' ', or 9 to 13 ('\t' to '\r'): c - 9 at most 4, unsigned.
    const __m128i control = _mm_sub_epi8(bytes, _mm_set1_epi8('\t'));
    const __m128i space =
        _mm_or_si128(_mm_cmpeq_epi8(bytes, _mm_set1_epi8(' ')),
                     _mm_cmpeq_epi8(_mm_min_epu8(control, _mm_set1_epi8(4)), control));
    const __m128i offsets = _mm_sub_epi8(bytes, _mm_set1_epi8('0'));
    const __m128i digit = _mm_cmpeq_epi8(_mm_min_epu8(offsets, _mm_set1_epi8(9)), offsets);
    masks.space |= mask_bits(space, block);
    masks.digit |= mask_bits(digit, block);
    masks.point |= mask_bits(_mm_cmpeq_epi8(bytes, _mm_set1_epi8('.')), block);
    masks.minus |= mask_bits(_mm_cmpeq_epi8(bytes, _mm_set1_epi8('-')), block);
    masks.newline |= mask_bits(_mm_cmpeq_epi8(bytes, _mm_set1_epi8('\n')), block);
  }
  return masks;
}

// The fields of the line of `in_line`'s bytes from `first`, given its masks.
[[gnu::always_inline]] inline bool parse_plain_fields(const char* first, std::uint64_t in_line,
                                                      const LineMasks& masks,
                                                      std::span<double> out) {
  // Every byte of the line white space, a digit, a point or a '-', and a '-' only where a
  // field starts.
  if ((in_line & ~(masks.space | masks.digit | masks.point | masks.minus)) != 0) return false;
  const std::uint64_t field = in_line & ~masks.space;
  std::uint64_t starts = field & ~(field << 1);
  std::uint64_t ends = field & ~(field >> 1);  // each field's last byte
  if ((masks.minus & field & ~starts) != 0) return false;
  for (double& value : out) {
    if (starts == 0) return false;  // fewer fields than out.size()
    const auto start = static_cast<unsigned>(std::countr_zero(starts));
    const auto end = static_cast<unsigned>(std::countr_zero(ends)) + 1;
    starts &= starts - 1;
    ends &= ends - 1;
    const unsigned length = end - start;
    if (length >= 16) return false;
    const auto sign = static_cast<unsigned>(masks.minus >> start) & 1;
    const auto points =
        static_cast<std::uint32_t>(masks.point >> start) & ((std::uint32_t{1} << length) - 1);
    if ((points & (points - 1)) != 0) return false;  // two points: not plain
    const unsigned at = points != 0 ? static_cast<unsigned>(std::countr_zero(points)) : length;
    const unsigned whole_digits = at - sign;
    const unsigned fraction_digits = points != 0 ? length - at - 1 : 0;
    if (whole_digits + fraction_digits == 0 || whole_digits > 8 || fraction_digits > 8) {
      return false;
    }
    value = plain_value(first + start, sign, at, whole_digits, fraction_digits);
  }
  return starts == 0;  // no more fields than out.size()
}

bool parse_plain_line(std::string_view line, std::span<double> out) {
  const std::uint64_t in_line =
      line.size() >= kLineBlock ? ~std::uint64_t{0} : (std::uint64_t{1} << line.size()) - 1;
  return parse_plain_fields(line.data(), in_line, line_masks(line.data()), out);
}
#endif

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

std::string parse_numbers(std::string_view line, std::span<double> out, NonFinite non_finite,
                          const char* readable_end) {
  std::size_t count = 0;
  std::size_t position = 0;
  const char* const begin = line.data();
  const char* const last = begin + line.size();
  const char* const readable = readable_end != nullptr && readable_end > last ? readable_end : last;
#if defined(__SSE2__)
  if (line.size() <= kLineBlock && static_cast<std::size_t>(readable - begin) >= kLineReadable &&
      parse_plain_line(line, out)) {
    return {};
  }
#endif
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
    const char* const first = begin + position;
    const char* stop = nullptr;
#if defined(__SSE2__)
    if (static_cast<std::size_t>(readable - first) >= kBlockReadable) {
      stop = scan_plain_decimal_block(first, last, value);
    }
#endif
    if (stop == nullptr) {
      stop = scan_plain_decimal(first, last, value);
      if (stop != nullptr && stop != last && !is_space(*stop)) stop = nullptr;
    }
    if (stop != nullptr) {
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

std::size_t parse_plain_line_at(std::string_view text, std::size_t start, std::span<double> out) {
#if defined(__SSE2__)
  if (start > text.size() || text.size() - start < kLineReadable) return std::string_view::npos;
  const char* const first = text.data() + start;
  const LineMasks masks = line_masks(first);
  if (masks.newline == 0) return std::string_view::npos;  // no end within 64 bytes
  const auto length = static_cast<unsigned>(std::countr_zero(masks.newline));
  const std::uint64_t in_line = (std::uint64_t{1} << length) - 1;
  return parse_plain_fields(first, in_line, masks, out) ? start + length : std::string_view::npos;
#else
  (void)text;
  (void)start;
  (void)out;
  return std::string_view::npos;
#endif
}

bool is_blank_or_comment(std::string_view line) {
  for (char c : line) {
    if (c == '#') return true;
    if (!is_space(c)) return false;
  }
  return true;
}

}  // namespace trunnion
