#include "planner/gcode_writer.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numbers>

#include "motion/rounding.hpp"
#include "motion/units.hpp"
#include "planner/decimal_digits.hpp"

namespace trunnion::planner {
using motion::kRadiansPerDegree;
namespace {

// Calls step<K>() for each joint word K in order, X Y Z and, with five words, the tilt and C:
// K a constant in each call, so the per-joint choices (decimals, linear or angular) cost no
// branch.
template <class Step>
[[gnu::always_inline]] inline void for_each_joint(std::size_t joint_words, const Step& step) {
  step.template operator()<0>();
  step.template operator()<1>();
  step.template operator()<2>();
  if (joint_words == 5) {
    step.template operator()<3>();
    step.template operator()<4>();
  }
}
constexpr int kLinearDecimals = 3;  // 1 µm
constexpr int kAngleDecimals = 4;   // 0.0001°: 0.17 µm at 100 mm from the axis
constexpr int kExtrusionDecimals = 5;

double rounded(double value, int decimals) {
  const double scale = std::pow(10.0, decimals);
  return std::round(value * scale) / scale;
}

using motion::kWholeFrom;
using motion::round_down;
using motion::round_half_away;

// A word as the writer writes it: the whole number of 10^-decimals that rounded() or the F
// floor give (exact below 2^52). Its value, whole / 10^decimals, is divided out only where it
// is used: the joints' words that change (their steps, for the feed rule), grbl's running E,
// and a word too long for the fast digits.
constexpr std::array<double, 7> kScale = {1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6};

inline double whole_round(double value, int decimals) {
  return round_half_away(value * kScale[static_cast<std::size_t>(decimals)]);
}

inline double whole_floor(double value, int decimals) {
  return round_down(value * kScale[static_cast<std::size_t>(decimals)]);
}

inline double value_of(double whole, int decimals) {
  return whole / kScale[static_cast<std::size_t>(decimals)];
}

constexpr char kDigitPairs[] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

// Two digits of `pair` (< 100) just before `p`.
char* write_pair_backwards(char* p, unsigned pair) {
  p -= 2;
  std::memcpy(p, kDigitPairs + 2 * pair, 2);
  return p;
}

// `magnitude` / 10^Decimals as its text is written: the whole part, and the fraction with
// its trailing zeros dropped, `digits` of them left (0: no point). The split is one division
// by a constant (a multiplication); the fraction (below 10^6) is worked in 32 bits.
struct Split {
  unsigned long long whole = 0;
  std::uint32_t fraction = 0;
  int digits = 0;
};

template <int Decimals>
Split split_scaled(unsigned long long magnitude) {
  Split split;
  split.whole = magnitude;
  if constexpr (Decimals > 0) {
    constexpr unsigned long long scale = [] {
      unsigned long long s = 1;
      for (int i = 0; i < Decimals; ++i) s *= 10;
      return s;
    }();
    split.whole = magnitude / scale;
    split.fraction = static_cast<std::uint32_t>(magnitude - split.whole * scale);
    if (split.fraction != 0) {
      split.digits = Decimals;
      while (split.fraction % 10 == 0) {
        split.fraction /= 10;
        --split.digits;
      }
    }
  }
  return split;
}

constexpr std::array<unsigned long long, 20> kPowersOfTen = [] {
  std::array<unsigned long long, 20> powers{};
  unsigned long long power = 1;
  for (auto& p : powers) {
    p = power;
    power *= 10;
  }
  return powers;
}();

// How many decimal digits `x` has (1 for 0): log10 from the bit width (1233 / 4096 is just
// above log10(2)), corrected by one comparison. x | 1 has as many digits as x (0 included:
// 1 is the only odd power of ten, so x | 1 is never a power of ten x is one short of).
int decimal_digits(unsigned long long x) {
  const unsigned long long odd = x | 1;
  const int guess = (std::bit_width(odd) * 1233) >> 12;
  return guess + 1 - (odd < kPowersOfTen[static_cast<std::size_t>(guess)]);
}

// A split's text written backwards, two digits a step, so that it ends just before `end`;
// returns its first character.
char* write_split_backwards(char* end, Split split) {
  char* p = end;
  if (split.digits > 0) {
    int digits = split.digits;
    for (; digits >= 2; digits -= 2) {
      p = write_pair_backwards(p, split.fraction % 100);
      split.fraction /= 100;
    }
    if (digits == 1) *--p = static_cast<char>('0' + split.fraction);
    *--p = '.';
  }
  unsigned long long whole = split.whole;
  while (whole >= 100) {
    p = write_pair_backwards(p, static_cast<unsigned>(whole % 100));
    whole /= 100;
  }
  if (whole >= 10) {
    p = write_pair_backwards(p, static_cast<unsigned>(whole));
  } else {
    *--p = static_cast<char>('0' + whole);
  }
  return p;
}

unsigned long long magnitude_of(long long k) {
  return k < 0 ? static_cast<unsigned long long>(-k) : static_cast<unsigned long long>(k);
}

// The text of k / 10^Decimals (k a whole number, |k| < 2^63), trailing zeros and point
// trimmed, "0" for zero, written backwards so that it ends just before `end`; returns its
// first character.
template <int Decimals>
char* write_whole_backwards(char* end, long long k) {
  if (k == 0) {
    *--end = '0';  // also for -0 and what rounds to it, as the general path trims "-0"
    return end;
  }
  char* p = write_split_backwards(end, split_scaled<Decimals>(magnitude_of(k)));
  if (k < 0) *--p = '-';
  return p;
}

// The same for 0 <= decimals <= 6 known only at run time.
char* write_whole_decimals_backwards(char* end, long long k, int decimals) {
  switch (decimals) {
    case 0:
      return write_whole_backwards<0>(end, k);
    case 1:
      return write_whole_backwards<1>(end, k);
    case 2:
      return write_whole_backwards<2>(end, k);
    case 3:
      return write_whole_backwards<3>(end, k);
    case 4:
      return write_whole_backwards<4>(end, k);
    case 5:
      return write_whole_backwards<5>(end, k);
    default:
      return write_whole_backwards<6>(end, k);
  }
}

// Below this, a value that is a whole number of 10^-decimals (decimals <= 6) has a double
// error far below half its last digit, so its exactly rounded text is that whole number's.
constexpr double kWholeDecimalsBelow = 1e9;

int tool_number(Tool tool) {
  return tool == Tool::support ? 1 : 0;
}

}  // namespace

namespace {

// The fast case of append_number: a value that is already a whole number of 10^-decimals
// (every word the writer rounds or floors to its decimals first), of a size where a double's
// error is far below half the last digit. Its exactly rounded fixed notation is then the
// integer k = value * 10^decimals with the point put in, which this writes without the
// general conversion (std::to_chars with a precision took 170 ns a number, a sixth of the
// writer's time). False, with nothing written, for any other value.
bool append_whole_decimals(std::string& out, double value, int decimals) {
  if (decimals < 0 || decimals >= static_cast<int>(kScale.size()) ||
      !(std::abs(value) < kWholeDecimalsBelow)) {
    return false;
  }
  const double scale = kScale[static_cast<std::size_t>(decimals)];
  const long long k = std::llround(value * scale);
  if (static_cast<double>(k) / scale != value) return false;
  char digits[32];
  char* end = digits + sizeof digits;
  out.append(write_whole_decimals_backwards(end, k, decimals), end);
  return true;
}

// Writes " <letter><number>" at `length` in `text` (not at its end: `text` is a buffer kept
// longer than the line's fast words, kMaxFastWord each) and moves `length` past it; a long
// number (1e300) goes through append_number and grows the buffer.
constexpr std::size_t kMaxFastWord = 32;

// Words of 10^8 and more of 10^-Decimals (none in a real job), out of line: append_word,
// inlined, keeps no registers for it.
template <int Decimals>
[[gnu::noinline]] void append_long_word(std::string& text, std::size_t& length, char letter,
                                        double whole) {
  constexpr int decimals = Decimals;
  // |whole / 10^Decimals| < 1e9 exactly when |whole| < 1e9 * 10^Decimals (an exact double):
  // below it the quotient is at least 10^-Decimals, far more than its rounding, short of 1e9.
  if (std::abs(whole) < kWholeDecimalsBelow * kScale[Decimals]) {
    // Written in place (built elsewhere and copied, the copy's wide loads of bytes just
    // stored one or two at a time stalled on every word), with fixed-width stores where
    // that is safe, so that how many digits a word has costs no branch: a whole part below
    // 1000 as three digits ending at the point (its leading zeros fall on the letter and
    // sign, written after), and all Decimals digits of the fraction (its trailing zeros
    // fall beyond the word, where the next word or nothing goes).
    char* const word = text.data() + length;
    const auto k = static_cast<long long>(whole);
    const unsigned long long magnitude = magnitude_of(k);
    Split split = {magnitude, 0, 0};
    if constexpr (Decimals > 0) {
      split.whole = magnitude / kPowersOfTen[Decimals];
      split.fraction = static_cast<std::uint32_t>(magnitude - split.whole * kPowersOfTen[Decimals]);
    }
    const std::size_t sign = k < 0 ? 1 : 0;
    char* const point = word + 2 + sign + decimal_digits(split.whole);
    if (split.whole < 1000) {
      const auto whole = static_cast<unsigned>(split.whole);
      std::memcpy(point - 2, kDigitPairs + 2 * (whole % 100), 2);
      point[-3] = static_cast<char>('0' + whole / 100);
    } else {
      write_split_backwards(point, Split{split.whole, 0, 0});
    }
    std::size_t size = static_cast<std::size_t>(point - word);
    if constexpr (Decimals > 0) {
      *point = '.';
      std::uint32_t rest = split.fraction;
      char* q = point + 1 + Decimals;
      for (int pair = 0; pair < Decimals / 2; ++pair) {
        q -= 2;
        std::memcpy(q, kDigitPairs + 2 * (rest % 100), 2);
        rest /= 100;
      }
      if constexpr (Decimals % 2 == 1) *--q = static_cast<char>('0' + rest);
      if (split.fraction != 0) {
        int digits = Decimals;
        for (std::uint32_t f = split.fraction; f % 10 == 0; f /= 10) --digits;
        size += 1 + static_cast<std::size_t>(digits);
      }
    }
    word[0] = ' ';
    word[1] = letter;
    // k = 0 (-0 too) has no sign: "0", as the general path trims "-0". A select, not a
    // branch: the sign is a coin toss.
    word[2] = sign ? '-' : word[2];
    length += size;
  } else {
    std::string long_word = {' ', letter};
    append_number(long_word, value_of(whole, decimals), decimals);
    const std::size_t needed = length + long_word.size() + 8 * kMaxFastWord + 8;
    if (text.size() < needed) text.resize(needed);
    std::memcpy(text.data() + length, long_word.data(), long_word.size());
    length += long_word.size();
  }
}

// `Decimals` is known where each word is written, so its digits are written inline.
// `whole` is a word's whole number of 10^-Decimals (whole_round, whole_floor).
template <int Decimals>
[[gnu::always_inline]] inline void append_word(std::string& text, std::size_t& length, char letter,
                                               double whole) {
  static_assert(Decimals >= 1 && Decimals <= 7);
  // Below 10^8 (every word of a real job), all the digits at once (eight_digits) and no
  // branch on the value: the word's text is those digits less the whole part's leading zeros
  // (keeping its last digit) and the fraction's trailing zeros, with the point between them
  // unless the fraction is 0. Those counts are found on the digits' bytes: the first nonzero
  // byte of the whole part, the last of the fraction. Written as two 8-byte stores, the whole
  // part's digits first (what they write past it, the point and the fraction overwrite), into
  // the line buffer, which has kMaxFastWord bytes a word.
  if (!(std::abs(whole) < 1e8)) {
    append_long_word<Decimals>(text, length, letter, whole);
    return;
  }
  constexpr unsigned kWholeDigits = 8 - Decimals;
  char* const word = text.data() + length;
  const auto k = static_cast<std::int32_t>(whole);  // exact: whole is a whole number
  const std::uint32_t magnitude =
      k < 0 ? 0u - static_cast<std::uint32_t>(k) : static_cast<std::uint32_t>(k);
  const std::uint64_t digits = eight_digits(magnitude);
  const std::uint64_t text_digits = digits + 0x3030303030303030;
  const auto leading_zeros = static_cast<unsigned>(std::countr_zero(
                                 digits | (std::uint64_t{1} << (8 * (kWholeDigits - 1))))) /
                             8;
  const std::uint64_t fraction = digits >> (8 * kWholeDigits);
  // bit_width(fraction), without the branch for 0 (2f + 1 is never 0; f < 2^56).
  const auto fraction_bits = static_cast<unsigned>(63 - __builtin_clzll(2 * fraction + 1));
  const unsigned fraction_digits = (fraction_bits + 7) / 8;
  // k = 0 (-0 too) has no sign: "0", as the general path trims "-0".
  const unsigned sign = k < 0 ? 1 : 0;
  word[0] = ' ';
  word[1] = letter;
  word[2] = '-';
  char* const whole_part = word + 2 + sign;
  const std::uint64_t whole_text = text_digits >> (8 * leading_zeros);
  std::memcpy(whole_part, &whole_text, sizeof whole_text);
  char* const point = whole_part + (kWholeDigits - leading_zeros);
  *point = '.';
  const std::uint64_t fraction_text = text_digits >> (8 * kWholeDigits);
  std::memcpy(point + 1, &fraction_text, sizeof fraction_text);
  length += static_cast<std::size_t>(point - word) + fraction_digits + (fraction_digits != 0);
}

}  // namespace

void append_number(std::string& out, double value, int decimals) {
  if (append_whole_decimals(out, value, decimals)) return;
  // Fixed notation, exactly rounded (as fmt's and printf's); into a stack buffer, so a reused
  // `out` allocates nothing. Values too long for it (1e300) go through fmt.
  char buffer[64];
  const auto result =
      std::to_chars(buffer, buffer + sizeof buffer, value, std::chars_format::fixed, decimals);
  std::string_view text;
  std::string long_text;
  if (result.ec == std::errc()) {
    text = std::string_view(buffer, static_cast<std::size_t>(result.ptr - buffer));
  } else {
    long_text = fmt::format("{:.{}f}", value, decimals);
    text = long_text;
  }
  if (text.find('.') != std::string_view::npos) {
    while (text.back() == '0') text.remove_suffix(1);
    if (text.back() == '.') text.remove_suffix(1);
  }
  if (text == "-0") text = "0";
  out += text;
}

std::string format_number(double value, int decimals) {
  std::string text;
  append_number(text, value, decimals);
  return text;
}

// Klipper plans its own trapezoid with F as the cruise speed: F is the planned cruise speed
// (the mean times peak_over_mean), within every joint's velocity limit for the words as
// written (each joint moves |delta| / length_moved of F, in mm or degrees per minute).
double GcodeWriter::klipper_cruise_feed(double mean_feed, double length_moved,
                                        double peak_over_mean,
                                        const std::array<double, 5>& deltas) const {
  double feed = mean_feed * std::max(1.0, peak_over_mean);
  for (std::size_t k = 0; k < joint_words_; ++k) {
    const double step = std::abs(deltas[k]);  // mm or degrees, as written
    if (step <= 0.0) continue;
    const double limit =
        k < 3 ? joint_velocity_[k] : joint_velocity_[k] / kRadiansPerDegree;  // per s
    feed = std::min(feed, limit * 60.0 * length_moved / step);
  }
  return std::max(feed, mean_feed);
}

GcodeWriter::GcodeWriter(const profile::MachineProfile& profile, std::ostream& out)
    : profile_(profile),
      out_(out),
      inverse_time_(profile::has_inverse_time(profile.board.dialect)),
      tilt_letter_(profile::tilt_letter(profile)),
      grbl_(profile.board.dialect == profile::Dialect::grblhal),
      klipper_(profile.board.dialect == profile::Dialect::klipper) {
  joint_words_ = profile.geometry.type != motion::KinematicsType::cartesian ? 5 : 3;
  const std::array<motion::Joint, 5> joints = {motion::Joint::x, motion::Joint::y, motion::Joint::z,
                                               motion::Joint::tilt, motion::Joint::c};
  for (std::size_t k = 0; k < joints.size(); ++k) {
    joint_velocity_[k] = profile.limits[joints[k]].max_velocity;
  }
}

void GcodeWriter::line(std::string_view text) {
  out_.write(text.data(), static_cast<std::streamsize>(text.size()));
  out_.put('\n');
  ++lines_;
}

// A move's line, newline included, straight to the stream's buffer when the stream is good and
// has no tie or unitbuf to honour: ostream::write would do the same after building a sentry
// per line; anything else goes through it.
void GcodeWriter::write_line(const char* text, std::size_t size) {
  std::streambuf* const buffer = out_.rdbuf();
  const auto count = static_cast<std::streamsize>(size);
  if (buffer != nullptr && out_.good() && out_.tie() == nullptr &&
      !(out_.flags() & std::ios_base::unitbuf)) {
    if (buffer->sputn(text, count) != count) out_.setstate(std::ios_base::badbit);
  } else {
    out_.write(text, count);
  }
  ++lines_;
}

void GcodeWriter::begin(const std::string& job_name) {
  line(fmt::format("; trunnion plan of {} for {} ({})", job_name, profile_.name,
                   profile::dialect_name(profile_.board.dialect)));
  line("G21");
  line("G90");
  // grbl has one distance mode for every axis, E included: no relative extrusion.
  if (!grbl_) line("M83");
  // Klipper knows neither G93 nor G94: its F is always a speed.
  if (!klipper_) line(inverse_time_ ? "G93" : "G94");
  line("G28");
  if (grbl_) {
    std::string zero = "G92";
    for (const char letter : profile_.board.extruder_axes) zero += fmt::format(" {}0", letter);
    line(zero);
  } else {
    line("G92 E0");
  }
  if (klipper_ && joint_words_ == 5) {
    // The rotaries are [manual_stepper] sections named after their letters (a or b, and c),
    // registered as G-code axes with the joint's limits; unregistered first, since Klipper
    // refuses to register an axis twice. Klipper scales every axis by one XYZ speed that is
    // continuous at a junction, so a change of degrees per mm is a velocity jump there that
    // the plan (continuous in its normalised speed) does not have: with the plan's jerk as
    // INSTANTANEOUS_CORNER_VELOCITY model_1 takes 1.18x the plan, with a quarter of the
    // joint's velocity 1.01x (docs/links.md, "Klipper").
    const auto register_axis = [&](char letter, const motion::JointLimits& joint) {
      constexpr double kDeg = 180.0 / std::numbers::pi;
      const double jerk = std::max(joint.max_jerk, 0.25 * joint.max_velocity);
      const char name = static_cast<char>(letter - 'A' + 'a');
      line(fmt::format("MANUAL_STEPPER STEPPER={} GCODE_AXIS=", name));
      line(fmt::format(
          "MANUAL_STEPPER STEPPER={} GCODE_AXIS={} LIMIT_VELOCITY={} LIMIT_ACCEL={} "
          "INSTANTANEOUS_CORNER_VELOCITY={}",
          name, letter, format_number(joint.max_velocity * kDeg, 4),
          format_number(joint.max_acceleration * kDeg, 4), format_number(jerk * kDeg, 4)));
    };
    register_axis(tilt_letter_, profile_.limits[motion::Joint::tilt]);
    register_axis('C', profile_.limits[motion::Joint::c]);
  }
}

void GcodeWriter::heater(const std::string& command) {
  // grblHAL has no heater: the host heats before the job and the operator watches; the line
  // stays as a comment so the file says what the tool needs.
  const bool elsewhere = grbl_ || profile_.board.heaters == profile::Board::Heaters::none;
  line(elsewhere ? "; heater (not the board's): " + command : command);
}

void GcodeWriter::layer_started(const Layer& layer) {
  line(fmt::format(";LAYER:{} {} {}", layer.index, layer.name,
                   layer.tool == Tool::support ? "support" : "model"));
}

void GcodeWriter::tool_change(Tool tool) {
  const auto& model = profile_.model_extruder;
  const profile::Extruder& next =
      tool == Tool::support && profile_.support_extruder ? *profile_.support_extruder : model;
  if (tool_) {
    const profile::Extruder& previous =
        *tool_ == Tool::support && profile_.support_extruder ? *profile_.support_extruder : model;
    heater(fmt::format("M104 S{} T{}", format_number(previous.standby_temperature_c, 1),
                       tool_number(*tool_)));
  }
  line(fmt::format("T{}", tool_number(tool)));
  heater(fmt::format("M109 S{} T{}", format_number(next.temperature_c, 1), tool_number(tool)));
  tool_ = tool;
}

void GcodeWriter::move(const Move& m) {
  if (m.kind == MoveKind::tool_change) {
    tool_change(m.tool);
    return;
  }
  const std::array<double, 5> target = {
      whole_round(m.end.linear_mm.x(), kLinearDecimals),
      whole_round(m.end.linear_mm.y(), kLinearDecimals),
      whole_round(m.end.linear_mm.z(), kLinearDecimals),
      whole_round(m.end.tilt_rad / kRadiansPerDegree, kAngleDecimals),
      whole_round(m.end.c_rad / kRadiansPerDegree, kAngleDecimals)};
  const char letters[5] = {'X', 'Y', 'Z', tilt_letter_, 'C'};
  // G1 for travel too: a rapid (G0) would ignore the planned duration. The line is built in
  // one reused buffer, kept longer than the longest line of fast words (8 of them): no
  // allocation per move, one write to the stream per line.
  std::string& text = text_;
  if (text.size() < 8 * kMaxFastWord + 8) text.resize(8 * kMaxFastWord + 8);
  text[0] = 'G';
  text[1] = '1';
  std::size_t length = 2;
  double linear2 = 0.0;
  std::array<double, 5> deltas{};
  double angular2 = 0.0;
  bool changed = false;
  std::array<bool, 5> word_written{};  // which joints' words this line carries
  // One joint's step, K known at compile time (a loop over k took a mispredicted branch or
  // two a line on what depends on k < 3): whether it changes, its value and step.
  const auto joint_step = [&]<std::size_t K>() {
    constexpr int decimals = K < 3 ? kLinearDecimals : kAngleDecimals;
    Last& last = last_[K];
    if (last.written) {
      // A repeat is the same whole number: below 2^52 distinct whole numbers of 10^-d have
      // quotients more than an ulp apart, so their values are equal exactly when they are.
      // Larger ones (never a real move) compare their values, as written.
      const bool same = std::abs(target[K]) < kWholeFrom && std::abs(last.whole) < kWholeFrom
                            ? target[K] == last.whole
                            : value_of(target[K], decimals) == last.value;
      if (same) return;
    }
    const double value = value_of(target[K], decimals);
    const double delta = last.written ? value - last.value : 0.0;
    deltas[K] = delta;
    (K < 3 ? linear2 : angular2) += delta * delta;
    last = Last{true, target[K], value};
    word_written[K] = true;
    changed = true;
  };
  for_each_joint(joint_words_, joint_step);
  // The value is 0 exactly when the whole number is (a whole number of 10^-5 is 0 or at
  // least 10^-5 in magnitude; NaN is neither).
  const double e_whole = whole_round(m.extrusion_mm, kExtrusionDecimals);
  const bool extrudes = e_whole != 0.0;
  if (!changed && !extrudes) return;  // nothing for the board to do

  // F is worked out from the steps before any word's digits are written: its square root and
  // divisions, a chain of dependent steps, then run alongside the digits instead of after
  // them. The board must take m.duration_s; in inverse time mode every G1 carries its F. A
  // move from an unknown position (the first one, after homing) has no planned duration: it
  // runs at the travel feed in units-per-minute mode (below, after the words).
  const bool timed = m.duration_s > 0.0;
  double feed_whole = 0.0;
  if (timed) {
    // Rounding the words may lengthen a joint's step a little: never ask the board for
    // more than a joint's limit because of it, and round F down, never up.
    double seconds = m.duration_s;
    // Joint by joint in order, as the words (K a constant, not a loop's k).
    const auto feed_rule = [&]<std::size_t K>() {
      const double step = K < 3 ? std::abs(deltas[K]) : std::abs(deltas[K]) * kRadiansPerDegree;
      // step / v raises `seconds` only if step > seconds * v: when step is below that product
      // with a margin far above its rounding error (both normal, positive), the quotient
      // (rounded, monotone) is at most `seconds` and max() keeps `seconds`: no division.
      const double v = joint_velocity_[K];
      const double product = seconds * v;
      if (product >= 1e-300 && product < 1e300 && step < product * (1.0 - 1e-15)) return;
      seconds = std::max(seconds, step / v);
    };
    for_each_joint(joint_words_, feed_rule);
    const double minutes = seconds / 60.0;
    if (inverse_time_) {
      feed_whole = whole_floor(1.0 / minutes, 4);
    } else {
      // Klipper without XYZ: the largest of the extra axes' steps, E among them
      // (toolhead.py, Move: move_d = max(abs(axes_d[3:]))).
      const double e_step = std::abs(value_of(e_whole, kExtrusionDecimals));
      const double length_moved = linear2 > 0.0 ? std::sqrt(linear2)
                                  : klipper_
                                      ? std::max({std::abs(deltas[3]), std::abs(deltas[4]), e_step})
                                  : angular2 > 0.0 ? std::sqrt(angular2)
                                                   : e_step;
      double feed = length_moved / minutes;
      if (klipper_) feed = klipper_cruise_feed(feed, length_moved, m.peak_over_mean_speed, deltas);
      feed_whole = whole_floor(feed, 2);
    }
  }

  const auto joint_word = [&]<std::size_t K>() {
    constexpr int decimals = K < 3 ? kLinearDecimals : kAngleDecimals;
    if (word_written[K]) append_word<decimals>(text, length, letters[K], target[K]);
  };
  for_each_joint(joint_words_, joint_word);
  if (extrudes) {
    if (grbl_) {
      const std::string& axes = profile_.board.extruder_axes;
      const std::size_t k = tool_ == Tool::support && axes.size() > 1 ? 1 : 0;
      double& total = e_totals_[k];
      total = rounded(total + value_of(e_whole, kExtrusionDecimals), kExtrusionDecimals);
      append_word<kExtrusionDecimals>(text, length, axes.empty() ? 'E' : axes[k],
                                      whole_round(total, kExtrusionDecimals));
    } else {
      append_word<kExtrusionDecimals>(text, length, 'E', e_whole);
    }
  }
  if (!timed) {
    std::string start = text.substr(0, length) + " F";
    append_number(start, profile_.feeds.travel_mm_s * 60.0, 2);
    if (inverse_time_) line("G94");
    line(start);
    if (inverse_time_) line("G93");
    return;
  }
  if (inverse_time_) {
    append_word<4>(text, length, 'F', feed_whole);
  } else {
    append_word<2>(text, length, 'F', feed_whole);
  }
  text[length++] = '\n';
  write_line(text.data(), length);
}

void GcodeWriter::end() {
  heater("M104 S0 T0");
  if (profile_.support_extruder) heater("M104 S0 T1");
  if (inverse_time_) line("G94");
  // grbl releases the motors itself after its idle delay ($1); it has no M84.
  if (!grbl_) line("M84");
  line("; end");
}

}  // namespace trunnion::planner
