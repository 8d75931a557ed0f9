// The line streamer's pure core, fed reply lines by hand: checksums, resends, duplicates,
// the window, timeouts and pokes, busy, M112. No board, no I/O.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "drivers/line_streamer.hpp"
#include "drivers/marlin_reply.hpp"

namespace trunnion::drivers {
namespace {

std::vector<std::string> moves(int count) {
  std::vector<std::string> commands;
  for (int i = 1; i <= count; ++i) commands.push_back("G1 X" + std::to_string(i));
  return commands;
}

// The numbers of the numbered lines in `bytes`, in order.
std::vector<long> numbers_in(const std::string& bytes) {
  std::vector<long> numbers;
  std::size_t at = 0;
  while ((at = bytes.find('N', at)) != std::string::npos) {
    if (at == 0 || bytes[at - 1] == '\n') numbers.push_back(std::stol(bytes.substr(at + 1)));
    ++at;
  }
  return numbers;
}

// A streamer past its M110, with `count` moves to send.
LineStreamer started(int count, StreamerConfig config = {}) {
  LineStreamer streamer(moves(count), config);
  EXPECT_EQ(streamer.next_bytes(0.0), numbered_line(0, "M110") + "\n");
  streamer.on_reply("ok N0 P16 B3", 0.0);
  return streamer;
}

TEST(LinksChecksum, IsTheXorOfEveryByteBeforeTheStar) {
  // The RepRap wiki's example line.
  EXPECT_EQ(line_checksum("N3 T0"), 57);
  EXPECT_EQ(numbered_line(3, "T0"), "N3 T0*57");
  EXPECT_EQ(line_checksum(""), 0);
}

TEST(LinksPrepare, DropsCommentsAndBlankLinesAndRefusesLinesTooLong) {
  const PreparedGcode prepared = prepare_gcode("; header\nG28 ; home\n\n  G1 X1  \n;end\n");
  EXPECT_EQ(prepared.commands, (std::vector<std::string>{"G28", "G1 X1"}));
  EXPECT_EQ(prepared.source_lines, (std::vector<std::size_t>{2, 4}));
  EXPECT_TRUE(prepared.errors.empty());
  const PreparedGcode too_long = prepare_gcode("G1 X" + std::string(100, '1') + "\n");
  ASSERT_EQ(too_long.errors.size(), 1u);
  EXPECT_NE(too_long.errors[0].find("line 1:"), std::string::npos);
}

TEST(LinksReply, ClassifiesMarlinLines) {
  const MarlinReply advanced = parse_marlin_reply("ok N12 P15 B3\r");
  EXPECT_EQ(advanced.kind, ReplyKind::ok);
  EXPECT_EQ(advanced.line, 12);
  EXPECT_EQ(advanced.planner_free, 15);
  EXPECT_EQ(advanced.buffer_free, 3);
  const MarlinReply temperatures = parse_marlin_reply("ok T:201.3 /205.0 B:60.0 /60.0 @:0");
  EXPECT_TRUE(temperatures.temperatures);
  EXPECT_FALSE(temperatures.buffer_free);  // B: is the bed, not the buffer
  EXPECT_EQ(parse_marlin_reply("Resend: 7").line, 7);
  EXPECT_EQ(parse_marlin_reply("rs 7").kind, ReplyKind::resend);
  EXPECT_EQ(parse_marlin_reply("Rs 2").line, 2);  // the prefix matched without case
  EXPECT_EQ(parse_marlin_reply("RESEND:").kind, ReplyKind::other);
  const MarlinReply mismatch = parse_marlin_reply("Error:checksum mismatch, Last Line: 6");
  EXPECT_EQ(mismatch.kind, ReplyKind::line_error);
  EXPECT_EQ(mismatch.line, 6);
  EXPECT_TRUE(parse_marlin_reply("Error:Printer halted. kill() called!").halted);
  EXPECT_EQ(parse_marlin_reply("busy: processing").kind, ReplyKind::busy);
  EXPECT_EQ(parse_marlin_reply("start").kind, ReplyKind::start);
  EXPECT_EQ(parse_marlin_reply("okay").kind, ReplyKind::other);
}

TEST(LinksStreamer, SendsOnlyTheM110UntilTheBoardAnswersIt) {
  LineStreamer streamer(moves(3));
  EXPECT_EQ(streamer.next_bytes(0.0), "N0 M110*" + std::to_string(line_checksum("N0 M110")) + "\n");
  EXPECT_EQ(streamer.next_bytes(0.0), "");
  // The boot banner before any ok: whatever was sent may be lost, so the M110 goes again.
  streamer.on_reply("start", 0.1);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.1)), (std::vector<long>{0}));
  streamer.on_reply("ok N0 P16 B3", 0.2);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.2)), (std::vector<long>{1, 2, 3}));
}

TEST(LinksStreamer, AdvancedOkWindowKeepsFourLinesInFlight) {
  LineStreamer streamer = started(10);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.0)), (std::vector<long>{1, 2, 3, 4}));
  EXPECT_EQ(streamer.next_bytes(0.0), "");  // window full
  streamer.on_reply("ok N1 P15 B3", 0.1);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.1)), (std::vector<long>{5}));
  // An ok naming a later line confirms everything before it (an ok was lost).
  streamer.on_reply("ok N4 P12 B3", 0.2);
  EXPECT_EQ(streamer.confirmed_lines(), 4u);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.2)), (std::vector<long>{6, 7, 8}));
}

TEST(LinksStreamer, WindowCountsBytesAgainstTheBoardsSerialBuffer) {
  StreamerConfig config;
  config.receive_buffer_bytes = 30;  // two "N1 G1 X1*cs\n" lines (13 bytes each)
  LineStreamer streamer = started(10, config);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.0)), (std::vector<long>{1, 2}));
}

TEST(LinksStreamer, PlainOkCountingRetiresTheOldestLine) {
  LineStreamer streamer(moves(3));
  streamer.next_bytes(0.0);
  streamer.on_reply("ok", 0.0);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.0)), (std::vector<long>{1, 2, 3}));
  streamer.on_reply("ok", 0.1);
  streamer.on_reply("ok", 0.1);
  EXPECT_EQ(streamer.confirmed_lines(), 2u);
  streamer.on_reply("ok", 0.1);
  EXPECT_EQ(streamer.state(), StreamState::done);
  EXPECT_FALSE(streamer.uses_advanced_ok());
}

TEST(LinksStreamer, ResendsFromTheAskedLineAndIgnoresStaleRequests) {
  LineStreamer streamer = started(8);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.0)), (std::vector<long>{1, 2, 3, 4}));
  streamer.on_reply("ok N1 P15 B3", 0.1);
  // Line 2 arrived corrupted; 3 and 4 were already on the wire.
  streamer.on_reply("Error:checksum mismatch, Last Line: 1", 0.1);
  streamer.on_reply("Resend: 2", 0.1);
  streamer.on_reply("ok", 0.1);
  const std::string resent = streamer.next_bytes(0.1);
  EXPECT_EQ(numbers_in(resent).front(), 2);  // the numbers are kept
  for (int stale = 0; stale < 2; ++stale) {  // 3 and 4 fail their number check in turn
    streamer.on_reply("Error:Line Number is not Last Line Number+1, Last Line: 1", 0.1);
    streamer.on_reply("Resend: 2", 0.1);
    streamer.on_reply("ok", 0.1);
  }
  EXPECT_EQ(streamer.statistics().resend_requests, 1u);
  EXPECT_EQ(streamer.statistics().stale_resends_ignored, 2u);
  EXPECT_EQ(streamer.next_bytes(0.1), "");  // not rewound again
  for (int line = 2; line <= 5; ++line) {
    streamer.on_reply("ok N" + std::to_string(line) + " P15 B3", 0.2);
  }
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.2)), (std::vector<long>{6, 7, 8}));
}

TEST(LinksStreamer, NeverWaitsForAnOkToADroppedDuplicate) {
  // A spurious Resend for a line the board already took: the resent lines are duplicates,
  // which the board drops with an ok naming them; the stream completes without waiting.
  LineStreamer streamer = started(3);
  streamer.next_bytes(0.0);
  streamer.on_reply("Resend: 1", 0.0);  // spurious: no Error line
  streamer.on_reply("ok N1 P15 B3", 0.0);
  streamer.on_reply("ok N2 P14 B3", 0.0);
  EXPECT_EQ(numbers_in(streamer.next_bytes(0.0)), (std::vector<long>{1, 2, 3}));
  streamer.on_reply("ok N3 P13 B3", 0.1);  // the original line 3
  EXPECT_EQ(streamer.state(), StreamState::done);
  EXPECT_FALSE(streamer.deadline());
}

TEST(LinksStreamer, PokesWithM105AfterSilenceAndResendsWhatWasNotConfirmed) {
  LineStreamer streamer = started(2);
  streamer.next_bytes(0.0);
  streamer.on_reply("ok N1 P15 B3", 0.1);  // the ok for line 2 is lost
  ASSERT_TRUE(streamer.deadline());
  EXPECT_DOUBLE_EQ(*streamer.deadline(), 5.1);
  streamer.on_time(5.1);
  EXPECT_EQ(streamer.next_bytes(5.1), "\nM105\n");
  EXPECT_EQ(streamer.next_bytes(5.1), "");  // held until the board shows it is alive
  streamer.on_reply("ok T:25.0 /0.0 B:25.0 /0.0", 5.2);
  EXPECT_EQ(numbers_in(streamer.next_bytes(5.2)), (std::vector<long>{2}));
  streamer.on_reply("ok N2 P16 B3", 5.3);  // the board drops the duplicate with an ok
  EXPECT_EQ(streamer.state(), StreamState::done);
  EXPECT_EQ(streamer.statistics().timeouts, 1u);
}

TEST(LinksStreamer, GivesUpAfterBoundedPokesWithAClearError) {
  LineStreamer streamer = started(2);
  streamer.next_bytes(0.0);
  double now = 0.0;
  for (int poke = 0; poke < 3; ++poke) {
    now = *streamer.deadline();
    streamer.on_time(now);
    EXPECT_EQ(streamer.next_bytes(now), "\nM105\n");
  }
  streamer.on_time(*streamer.deadline());
  EXPECT_EQ(streamer.state(), StreamState::failed);
  EXPECT_NE(streamer.failure().find("no reply from the board"), std::string::npos)
      << streamer.failure();
  EXPECT_NE(streamer.failure().find("0 of 2 lines confirmed"), std::string::npos);
}

TEST(LinksStreamer, BusyExtendsTheTimeout) {
  LineStreamer streamer = started(1);
  streamer.next_bytes(0.0);
  streamer.on_reply("busy: processing", 4.0);
  EXPECT_DOUBLE_EQ(*streamer.deadline(), 9.0);
  streamer.on_time(5.0);
  EXPECT_EQ(streamer.statistics().timeouts, 0u);
}

TEST(LinksStreamer, EmergencyStopGoesOutAheadOfAFullWindow) {
  LineStreamer streamer = started(10);
  streamer.next_bytes(0.0);
  EXPECT_EQ(streamer.next_bytes(0.0), "");  // window full
  streamer.emergency_stop();
  EXPECT_EQ(streamer.next_bytes(0.0), "\nM112\n");
  EXPECT_EQ(streamer.state(), StreamState::stopped);
  EXPECT_EQ(streamer.next_bytes(0.0), "");
}

TEST(LinksStreamer, ABoardResetStopsTheStream) {
  LineStreamer streamer = started(10);
  streamer.next_bytes(0.0);
  streamer.on_reply("ok N1 P15 B3", 0.1);
  streamer.on_reply("start", 0.2);
  EXPECT_EQ(streamer.state(), StreamState::failed);
  EXPECT_NE(streamer.failure().find("reset"), std::string::npos);
  EXPECT_NE(streamer.failure().find("1 of 10"), std::string::npos);
  EXPECT_EQ(streamer.next_bytes(0.2), "");
}

TEST(LinksStreamer, BoardErrorsAreKeptAndAHaltFails) {
  LineStreamer streamer = started(2);
  streamer.next_bytes(0.0);
  streamer.on_reply("Error:Move out of soft limits: X500.0000 outside [-200, 200]", 0.1);
  streamer.on_reply("ok N1 P16 B3", 0.1);
  EXPECT_EQ(streamer.board_errors().size(), 1u);
  streamer.on_reply("Error:Printer halted. kill() called!", 0.2);
  EXPECT_EQ(streamer.state(), StreamState::failed);
}

}  // namespace
}  // namespace trunnion::drivers
