#include "host/kin_command.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cstring>
#include <random>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "io/line_numbers.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

profile::MachineProfile reference_profile() {
  return testing::shipped_profile("bc-table-reference");
}

TEST(KinCommand, ForwardPrintsTipAndAxisInThePartFrame) {
  std::istringstream in("0 0 40.5 0 0\n\n10 0 40.5 90 0\n");
  std::ostringstream out, err;
  EXPECT_EQ(kin_forward(reference_profile(), in, out, err), 0) << err.str();
  // B = 90 deg: the nozzle lies along -X of the part; machine (10, 0, 40.5) is part
  // (-40.5, 0, 10) lifted by the origin offset.
  EXPECT_EQ(out.str(),
            "0.000000 0.000000 0.000000 0.000000000 0.000000000 1.000000000\n"
            "-40.500000 0.000000 -30.500000 -1.000000000 0.000000000 0.000000000\n");
}

TEST(KinCommand, InversePrintsBothBranchesAndForwardTakesThemBack) {
  const auto profile = reference_profile();
  std::istringstream in("12.5 -3 4 0.2 -0.1 0.97\n");
  std::ostringstream out, err;
  ASSERT_EQ(kin_inverse(profile, in, out, err), 0) << err.str();
  std::array<double, 10> joints{};
  ASSERT_EQ(parse_numbers(out.str(), joints), "");
  EXPECT_NEAR(joints[3], -joints[8], 1e-6) << "the second branch negates the tilt";
  for (int branch = 0; branch < 2; ++branch) {
    std::ostringstream line;
    for (int k = 0; k < 5; ++k) line << joints[branch * 5 + k] << ' ';
    std::istringstream fin(line.str());
    std::ostringstream fout, ferr;
    ASSERT_EQ(kin_forward(profile, fin, fout, ferr), 0);
    std::array<double, 6> pose{};
    ASSERT_EQ(parse_numbers(fout.str(), pose), "");
    EXPECT_NEAR(pose[0], 12.5, 1e-4);
    EXPECT_NEAR(pose[1], -3.0, 1e-4);
    EXPECT_NEAR(pose[2], 4.0, 1e-4);
    const Eigen::Vector3d axis = Eigen::Vector3d(0.2, -0.1, 0.97).normalized();
    EXPECT_NEAR(pose[3], axis.x(), 1e-6);
    EXPECT_NEAR(pose[5], axis.z(), 1e-6);
  }
}

TEST(KinCommand, BadLinesAreNumberedAndTheRestStillConverted) {
  std::istringstream in("1 2 3 0 0 1\n1 2 3 0 0\n1 2 3 0 0 0\n1 2 3 nan 0 1\n4 5 6 0 0 1\n");
  std::ostringstream out, err;
  EXPECT_EQ(kin_inverse(reference_profile(), in, out, err), 1);
  EXPECT_EQ(err.str(),
            "line 2: expected 6 numbers, found 5\n"
            "line 3: the nozzle axis (nx ny nz) has zero length, expected a direction\n"
            "line 4: 'nan' is not a finite number\n");
  const std::string converted = out.str();
  EXPECT_EQ(std::count(converted.begin(), converted.end(), '\n'), 2);
}

TEST(LineNumbers, ParsesExactlyTheCountAsked) {
  std::array<double, 3> v{};
  EXPECT_EQ(parse_numbers("  1 +2.5\t-3e2 ", v), "");
  EXPECT_EQ(v[1], 2.5);
  EXPECT_EQ(v[2], -300.0);
  EXPECT_EQ(parse_numbers("1 2 3 4", v), "expected 3 numbers, found more");
  EXPECT_EQ(parse_numbers("1 2", v), "expected 3 numbers, found 2");
  EXPECT_EQ(parse_numbers("1 2 0x3", v), "'0x3' is not a finite number");
  EXPECT_EQ(parse_numbers("1 2 +", v), "'+' is not a finite number");
  EXPECT_TRUE(is_blank_or_comment("   # note"));
  EXPECT_FALSE(is_blank_or_comment(" 1 # note"));
}

// Plain decimals take a fast path in parse_number; it must give the very double from_chars
// gives (correctly rounded), for every length of digits, and leave the rest to from_chars.
TEST(LineNumbers, PlainDecimalsParseToTheDoubleFromCharsGives) {
  std::mt19937_64 random(7);
  const auto from_chars = [](const std::string& text) {
    double v = 0.0;
    const char* begin = text[0] == '+' ? text.data() + 1 : text.data();
    const auto r = std::from_chars(begin, text.data() + text.size(), v);
    EXPECT_EQ(r.ptr, text.data() + text.size()) << text;
    return v;
  };
  std::vector<std::string> cases = {"0",
                                    "-0",
                                    "0.0",
                                    "-0.000",
                                    "7",
                                    "007",
                                    "1.",
                                    ".5",
                                    "-.5",
                                    "+2.5",
                                    "+-2.5",
                                    "0.1",
                                    "0.3",
                                    "2.675",
                                    "9007199254740992",
                                    "9007199254740993",
                                    "123456789012345678",
                                    "0.1234567890123456789",
                                    "1.0000000000000000000000001",
                                    "-12.345678901234567890123"};
  for (int i = 0; i < 20000; ++i) {
    // 1 to 20 digits, the point anywhere (or nowhere), either sign.
    const int digits = 1 + static_cast<int>(random() % 20);
    std::string text = random() % 2 ? "-" : "";
    const int point = static_cast<int>(random() % static_cast<unsigned>(digits + 1));
    for (int d = 0; d < digits; ++d) {
      if (d == point && random() % 4 != 0) text += '.';
      text += static_cast<char>('0' + random() % 10);
    }
    cases.push_back(text);
  }
  for (const std::string& text : cases) {
    const auto parsed = parse_number(text);
    ASSERT_TRUE(parsed.has_value()) << text;
    const double expected = from_chars(text);
    EXPECT_EQ(std::memcmp(&*parsed, &expected, sizeof expected), 0)
        << text << ": " << *parsed << " vs " << expected;
  }
  for (const char* bad : {"", "-", ".", "+", "1.2.3", "1-", "--1", "1e", "0x10", "1 2"}) {
    EXPECT_FALSE(parse_number(bad).has_value()) << bad;
  }
  EXPECT_EQ(parse_number("1e3"), 1000.0);  // not plain: from_chars
  EXPECT_EQ(parse_number("-2.5E-1"), -0.25);
}

// What parse_numbers must give for a line of `count` numbers, from its fields one by one
// through next_field and parse_number: the values, where each parsed field starts in the
// line, and the message for the first bad field or for more or fewer fields than `count`.
struct FieldByField {
  std::vector<double> values;
  std::vector<std::size_t> starts;
  std::string problem;
};
FieldByField parse_field_by_field(std::string_view line, std::size_t count, NonFinite mode) {
  FieldByField expected;
  std::size_t position = 0;
  while (const auto field = next_field(line, position)) {
    // One field too many is that, whatever it is.
    if (expected.values.size() == count) {
      expected.problem = "expected " + std::to_string(count) + " numbers, found more";
      break;
    }
    const auto value = parse_number(*field, mode);
    if (!value) {
      expected.problem = "'" + std::string(*field) + "' is not a " +
                         (mode == NonFinite::reject ? "finite " : "") + "number";
      break;
    }
    expected.values.push_back(*value);
    expected.starts.push_back(static_cast<std::size_t>(field->data() - line.data()));
  }
  if (expected.problem.empty() && expected.values.size() != count) {
    expected.problem = "expected " + std::to_string(count) + " numbers, found " +
                       std::to_string(expected.values.size());
  }
  return expected;
}

// parse_numbers on the first `line_size` bytes of `text` (the rest readable after them) gives,
// in both modes, what the field-by-field parse gives: bit for bit and message for message.
void expect_parses_as_field_by_field(const std::string& text, std::size_t line_size,
                                     std::size_t count) {
  const std::string_view line(text.data(), line_size);
  for (const NonFinite mode : {NonFinite::reject, NonFinite::accept}) {
    std::array<double, 8> by_line{};
    const std::string problem =
        parse_numbers(line, std::span(by_line.data(), count), mode, text.data() + text.size());
    const FieldByField expected = parse_field_by_field(line, count, mode);
    ASSERT_EQ(problem, expected.problem) << line;
    if (!problem.empty()) continue;
    ASSERT_EQ(expected.values.size(), count) << line;
    for (std::size_t k = 0; k < count; ++k) {
      ASSERT_EQ(std::memcmp(&by_line[k], &expected.values[k], sizeof(double)), 0) << line;
    }
  }
}

// parse_numbers reads plain decimals as it scans them; a line must give, bit for bit, what
// its fields give one by one through next_field and parse_number, and the same message for
// a bad field, whatever separates them and whatever follows a plain prefix ("1.2.3", "5e1").
TEST(LineNumbers, ALineParsesAsItsFieldsDoOneByOne) {
  std::mt19937_64 random(11);
  const std::vector<std::string> fields = {"0",
                                           "-0",
                                           "7",
                                           "-12.345678",
                                           ".5",
                                           "1.",
                                           "+2.5",
                                           "+-2.5",
                                           "1e3",
                                           "5e1",
                                           "-2.5E-1",
                                           "nan",
                                           "inf",
                                           "1.2.3",
                                           "1-",
                                           "--1",
                                           "-",
                                           ".",
                                           "+",
                                           "0x10",
                                           "12a",
                                           "1e400",
                                           "9007199254740993",
                                           "0.1234567890123456789",
                                           "123456789012345678901",
                                           "-0.000"};
  const std::vector<std::string> separators = {" ", "  ", "\t", " \r", "\f", "\v"};
  for (int i = 0; i < 20000; ++i) {
    const std::size_t count = 1 + random() % 4;
    std::string line = random() % 2 ? separators[random() % separators.size()] : "";
    for (std::size_t k = 0; k < count; ++k) {
      if (k > 0) line += separators[random() % separators.size()];
      line += fields[random() % fields.size()];
    }
    if (random() % 2) line += separators[random() % separators.size()];
    for (const NonFinite mode : {NonFinite::reject, NonFinite::accept}) {
      std::array<double, 4> by_line{};
      const std::string problem = parse_numbers(line, std::span(by_line.data(), count), mode);
      const FieldByField expected = parse_field_by_field(line, count, mode);
      ASSERT_EQ(problem, expected.problem) << line;
      if (!problem.empty()) continue;
      ASSERT_EQ(expected.values.size(), count) << line;
      for (std::size_t k = 0; k < count; ++k) {
        EXPECT_EQ(std::memcmp(&by_line[k], &expected.values[k], sizeof(double)), 0) << line;
      }
    }
  }
}

// With memory readable past the line (a whole file's text), fields are read in 16-byte blocks:
// every line, whatever follows it in memory, parses as its fields do one by one (the scalar
// scan), bit for bit and message for message. Random plain decimals of 0 to 10 digits each
// side of the point (the block takes up to 8, within 16 bytes), other fields, and bytes after
// the line that would continue a number.
TEST(LineNumbers, ALineReadInBlocksParsesAsItsFieldsDoOneByOne) {
  std::mt19937_64 random(12);
  const std::vector<std::string> others = {
      "+2.5",  "1e3", "-2.5E-1", "nan",   "inf",
      "1.2.3", "1-",  "--1",     "-",     ".",
      "-.",    "12a", "-0",      "1e400", "0.1234567890123456789"};
  const std::string digits = "0123456789";
  const auto plain = [&] {
    std::string field = random() % 2 ? "-" : "";
    for (std::size_t n = random() % 11; n > 0; --n) field += digits[random() % 10];
    if (random() % 4 != 0) {
      field += '.';
      for (std::size_t n = random() % 11; n > 0; --n) field += digits[random() % 10];
    }
    return field.empty() ? std::string("7") : field;  // an empty one would merge its neighbours
  };
  const std::vector<std::string> separators = {" ", "  ", "\t", " \r", "\r"};
  const std::string tail_characters = "0123456789.-+e \n\rx";
  std::size_t block_fields = 0;
  for (int i = 0; i < 200000; ++i) {
    const std::size_t count = 1 + random() % 6;
    std::string line = random() % 4 == 0 ? separators[random() % separators.size()] : "";
    for (std::size_t k = 0; k < count; ++k) {
      if (k > 0) line += separators[random() % separators.size()];
      line += random() % 8 == 0 ? others[random() % others.size()] : plain();
    }
    if (random() % 4 == 0) line += separators[random() % separators.size()];
    std::string text = line;
    for (std::size_t n = random() % 41; n > 0; --n) {
      text += tail_characters[random() % tail_characters.size()];
    }
    for (const NonFinite mode : {NonFinite::reject, NonFinite::accept}) {
      for (const std::size_t start : parse_field_by_field(line, count, mode).starts) {
        if (text.size() - start >= 24) ++block_fields;
      }
    }
    expect_parses_as_field_by_field(text, line.size(), count);
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(block_fields, 500000u);
}

// With 80 bytes readable from a line's start, a line of at most 64 bytes is read whole (its
// fields' bounds from masks of one pass over four 16-byte blocks): whatever the line and
// what follows it, it must parse as its fields do one by one, bit for bit and message for
// message. Lines of 1 to 8 fields read for 1 to 7 numbers (so too few and too many), plain
// decimals of 0 to 9 digits each side, fields of other forms, every separator, and some lines
// longer than 64 bytes.
TEST(LineNumbers, AWholeLineReadAtOnceParsesAsItsFieldsDoOneByOne) {
  std::mt19937_64 random(13);
  const std::vector<std::string> others = {"+2.5",  "1e3", "nan", "inf", "1.2.3", "1-",
                                           "--1",   "-",   ".",   "-.",  "12a",   "-0",
                                           "1e400", "0x1", "#",   "1,5", "-5-",   "..5"};
  const std::string digits = "0123456789";
  const auto plain = [&] {
    std::string field = random() % 2 ? "-" : "";
    for (std::size_t n = random() % 10; n > 0; --n) field += digits[random() % 10];
    if (random() % 5 != 0) {
      field += '.';
      for (std::size_t n = random() % 10; n > 0; --n) field += digits[random() % 10];
    }
    return field.empty() || field == "-" ? std::string("3") : field;
  };
  const std::vector<std::string> separators = {" ", " ", " ", "  ", "\t", " \r", "\r", "\v"};
  const std::string tail_characters = "0123456789.- \n\r";
  std::size_t whole_line_candidates = 0;  // at most 64 bytes, all plain, count as asked
  for (int i = 0; i < 200000; ++i) {
    const std::size_t fields = 1 + random() % 8;
    const std::size_t count =
        random() % 4 == 0 ? 1 + random() % 7 : std::min<std::size_t>(fields, 6);
    std::string line = random() % 4 == 0 ? separators[random() % separators.size()] : "";
    bool all_plain = true;
    for (std::size_t k = 0; k < fields; ++k) {
      if (k > 0) line += separators[random() % separators.size()];
      const bool other = random() % 16 == 0;
      all_plain = all_plain && !other;
      line += other ? others[random() % others.size()] : plain();
    }
    if (random() % 4 == 0) line += separators[random() % separators.size()];
    std::string text = line;
    for (std::size_t n = 80 + random() % 8; n > 0; --n) {
      text += tail_characters[random() % tail_characters.size()];
    }
    if (all_plain && line.size() <= 64 && count == fields) ++whole_line_candidates;
    expect_parses_as_field_by_field(text, line.size(), count);
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(whole_line_candidates, 50000u);
}

// parse_plain_line_at reads a line of a text with its end unknown: where it takes a line, the
// line must end where for_each_line says, and parse_numbers must accept it with the same
// values, bit for bit; where it does not, nothing is claimed (the caller reads the line the
// usual way). Texts of random lines: six plain decimals, other forms, blank lines, comments,
// CRLF ends, lines over 64 bytes, and a text's last lines within 80 bytes of its end.
TEST(LineNumbers, APlainLineReadAtItsStartIsTheLineForEachLineGives) {
  std::mt19937_64 random(14);
  const std::string digits = "0123456789";
  const auto plain = [&] {
    std::string field = random() % 2 ? "-" : "";
    for (std::size_t n = random() % 7; n > 0; --n) field += digits[random() % 10];
    if (random() % 5 != 0) {
      field += '.';
      for (std::size_t n = random() % 7; n > 0; --n) field += digits[random() % 10];
    }
    return field.empty() || field == "-" ? std::string("4") : field;
  };
  const std::vector<std::string> others = {"nan", "1e3", "+1", "1.2.3", "-", "#", "x"};
  std::size_t taken = 0;
  std::size_t lines = 0;
  for (int t = 0; t < 2000; ++t) {
    std::string text;
    for (std::size_t n = 1 + random() % 40; n > 0; --n) {
      const auto kind = random() % 16;
      if (kind == 0) {
        text += "# a comment 1 2 3";
      } else if (kind == 1) {
        text += random() % 2 ? "" : " \t";
      } else {
        const std::size_t fields = kind == 2 ? 1 + random() % 8 : 6;
        for (std::size_t k = 0; k < fields; ++k) {
          if (k > 0) text += random() % 8 == 0 ? "  " : " ";
          text += random() % 32 == 0 ? others[random() % others.size()] : plain();
        }
      }
      if (random() % 8 == 0) text += '\r';
      text += '\n';
    }
    if (random() % 2) text += "1 2 3 4 5 6";  // a last line without '\n'
    std::size_t start = 0;
    for_each_line(text, [&](std::string_view line, int) {
      ++lines;
      std::array<double, 6> at_start{};
      const std::size_t end = parse_plain_line_at(text, start, at_start);
      const std::size_t line_start = start;
      start += line.size() + 1;
      if (end == std::string_view::npos) return;
      ++taken;
      ASSERT_EQ(end, line_start + line.size()) << line;
      ASSERT_EQ(text[end], '\n');
      std::array<double, 6> by_line{};
      ASSERT_EQ(parse_numbers(line, by_line, NonFinite::reject), "") << line;
      for (std::size_t k = 0; k < 6; ++k) {
        ASSERT_EQ(std::memcmp(&by_line[k], &at_start[k], sizeof(double)), 0) << line;
      }
    });
  }
  EXPECT_GT(taken, lines / 2);
}

}  // namespace
}  // namespace trunnion::host
