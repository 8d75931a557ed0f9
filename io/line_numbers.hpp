// Whitespace-separated numbers on one line of text, the format of every line-oriented input.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <string_view>

namespace trunnion {

// Whether "nan", "inf" and overflowing values are accepted. Readers that repair bad values
// themselves (waypoint normals) accept them, so that they can tell a repairable normal from
// a broken line.
enum class NonFinite { reject, accept };

// Fills `out` with exactly out.size() numbers from `line`. Returns an empty string on
// success, otherwise what is wrong ("expected 5 numbers, found 4", "'1.2.3' is not a number").
// `readable_end` (nullptr: the line's end) is how far past the line its memory may be read,
// never used: a reader of a whole file passes the file's end, so that fields can be read in
// blocks of fixed size.
std::string parse_numbers(std::string_view line, std::span<double> out,
                          NonFinite non_finite = NonFinite::reject,
                          const char* readable_end = nullptr);

// The line of `text` from `start` to its '\n' read whole when it is nothing but out.size()
// plain decimals ([-]digits[.digits], at most 8 digits a side, shorter than 16 bytes) and
// white space, at most 64 bytes, with 80 bytes of `text` from `start`: `out` filled, and
// where its '\n' is. npos for any other line, which for_each_line and parse_numbers then
// read: they give such a line the same values, bit for bit.
std::size_t parse_plain_line_at(std::string_view text, std::size_t start, std::span<double> out);

// True for lines with nothing but white space, or a comment starting with '#'.
bool is_blank_or_comment(std::string_view line);

// `text` without the spaces and control characters (CR, tabs...) around it.
inline std::string_view trim_whitespace(std::string_view text) {
  while (!text.empty() && static_cast<unsigned char>(text.front()) <= ' ') text.remove_prefix(1);
  while (!text.empty() && static_cast<unsigned char>(text.back()) <= ' ') text.remove_suffix(1);
  return text;
}

// `text` without the spaces and tabs around it (a '\r' or other control character stays).
inline std::string_view trim_blanks(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) text.remove_suffix(1);
  return text;
}

// The next whitespace-separated field of `line` at or after `position`, which is moved past
// it; nullopt when only white space is left. The field's 0-based offset in the line is
// `field.data() - line.data()`.
std::optional<std::string_view> next_field(std::string_view line, std::size_t& position);

// One number field (a leading '+' allowed); nullopt when it is not a number, or when it is not
// finite and `non_finite` is reject.
std::optional<double> parse_number(std::string_view field,
                                   NonFinite non_finite = NonFinite::reject);

// Calls visit(line, number) for every line of `text`, numbered from 1, without the '\n'
// (a '\r' before it stays and counts as white space). A last line without '\n' is visited.
template <typename Visit>
void for_each_line(std::string_view text, Visit&& visit) {
  int number = 0;
  std::size_t start = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    visit(text.substr(start, end - start), ++number);
    start = end + 1;
  }
}

}  // namespace trunnion
