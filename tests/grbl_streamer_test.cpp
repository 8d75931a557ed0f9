// The grbl streamer's pure core: character counting, realtime commands, status, errors.
#include "drivers/grbl_streamer.hpp"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace trunnion::drivers {
namespace {

TEST(GrblReply, ParsesStatusReportsAndResponses) {
  const GrblReply status =
      parse_grbl_reply("<Run|MPos:1.000,-2.500,3.000,90.000,0.000|Bf:14,100|FS:1200,0>\r");
  ASSERT_EQ(status.kind, GrblReplyKind::status);
  EXPECT_EQ(status.status.state, "Run");
  EXPECT_EQ(status.status.machine_position, (std::vector<double>{1.0, -2.5, 3.0, 90.0, 0.0}));
  EXPECT_EQ(status.status.planner_free, 14);
  EXPECT_EQ(status.status.buffer_free, 100);
  EXPECT_EQ(parse_grbl_reply("error:20").code, 20);
  EXPECT_EQ(parse_grbl_reply("ALARM:2").kind, GrblReplyKind::alarm);
  EXPECT_EQ(parse_grbl_reply("GrblHAL 1.1f ['$' or '$HELP' for help]").kind,
            GrblReplyKind::welcome);
  EXPECT_EQ(parse_grbl_reply("[MSG:Reset to continue]").kind, GrblReplyKind::message);
  EXPECT_EQ(parse_grbl_reply("<>").kind, GrblReplyKind::status);
}

TEST(GrblStreamer, CountsCharactersAgainstTheReceiveBuffer) {
  GrblStreamerConfig config;
  config.receive_buffer_bytes = 20;
  config.status_interval_s = 1000.0;
  GrblStreamer streamer({"G1 X1", "G1 X22", "G1 X333", "G1 X4444"}, config);
  // "?" first, then 6 + 7 bytes fit in 20; the third (8) would not.
  EXPECT_EQ(streamer.next_bytes(0.0), "?G1 X1\nG1 X22\n");
  EXPECT_EQ(streamer.bytes_in_flight(), 13u);
  streamer.on_reply("ok", 0.1);  // the oldest line leaves grbl's buffer
  EXPECT_EQ(streamer.next_bytes(0.1), "G1 X333\n");
  streamer.on_reply("ok", 0.2);
  streamer.on_reply("error:20", 0.2);
  EXPECT_EQ(streamer.next_bytes(0.2), "G1 X4444\n");
  streamer.on_reply("ok", 0.3);
  EXPECT_EQ(streamer.state(), GrblState::done);
  EXPECT_EQ(streamer.line_errors(), (std::vector<std::string>{"line 3: error:20"}));
}

TEST(GrblStreamer, RealtimeCommandsGoAheadOfAFullBuffer) {
  GrblStreamerConfig config;
  config.receive_buffer_bytes = 8;
  GrblStreamer streamer({"G1 X1", "G1 X2"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?G1 X1\n");
  streamer.feed_hold();
  EXPECT_EQ(streamer.next_bytes(0.0), "!");
  streamer.on_reply("<Hold:0|MPos:0.000,0.000,0.000|Bf:15,120>", 0.1);
  EXPECT_EQ(streamer.last_status()->state, "Hold:0");
  streamer.resume();
  EXPECT_EQ(streamer.next_bytes(0.1), "~");
  streamer.reset();
  EXPECT_EQ(streamer.next_bytes(0.1), "\x18");
  streamer.on_reply("Grbl 1.1h ['$' for help]", 0.2);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("reset (Ctrl-X) sent"), std::string::npos);
}

TEST(GrblStreamer, PollsStatusAndGivesUpWhenGrblFallsSilent) {
  GrblStreamer streamer({"G1 X1"});
  EXPECT_EQ(streamer.next_bytes(0.0), "?G1 X1\n");
  streamer.on_reply("<Run|MPos:0.000,0.000,0.000>", 0.05);
  EXPECT_EQ(*streamer.deadline(), 0.25);
  EXPECT_EQ(streamer.next_bytes(0.25), "?");
  streamer.on_time(5.05);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("no reply from grbl"), std::string::npos);
}

TEST(GrblStreamer, AnAlarmStopsTheStream) {
  GrblStreamer streamer({"G1 X1000"});
  streamer.next_bytes(0.0);
  streamer.on_reply("ALARM:2", 0.1);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("ALARM:2"), std::string::npos);
}

}  // namespace
}  // namespace trunnion::drivers
