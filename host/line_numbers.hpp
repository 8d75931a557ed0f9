// Whitespace-separated numbers on one line of text, the format of every line-oriented input.
#pragma once

#include <span>
#include <string>
#include <string_view>

namespace trunnion {

// Fills `out` with exactly out.size() finite numbers from `line`. Returns an empty string on
// success, otherwise what is wrong ("expected 5 numbers, found 4", "'1.2.3' is not a number").
std::string parse_numbers(std::string_view line, std::span<double> out);

// True for lines with nothing but white space, or a comment starting with '#'.
bool is_blank_or_comment(std::string_view line);

}  // namespace trunnion
