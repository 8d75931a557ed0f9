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
  EXPECT_EQ(parse_grbl_reply("<Run|MPos:0,0,0|Bf:14,100|Ln:42|FS:1200,0>").status.line_number, 42);
  EXPECT_FALSE(parse_grbl_reply("<Run|MPos:0,0,0|Ln:x|FS:1200,0>").status.line_number);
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
  streamer.on_reply("ok", 0.2);
  EXPECT_EQ(streamer.next_bytes(0.2), "G1 X4444\n");
  streamer.on_reply("ok", 0.3);
  EXPECT_EQ(streamer.state(), GrblState::done);
}

// Short of a later line's Ln:, an unanswered line while grbl reports Idle is lost once the
// reply timeout (and its dwell) has passed without an answer.
TEST(GrblStreamer, ALineUnansweredWhileIdlePastItsDwellFailsTheStream) {
  GrblStreamerConfig config;
  config.reply_timeout_s = 1.0;
  GrblStreamer streamer({"G4 P2"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?G4 P2\n");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,122|FS:0,0>", 0.1);
  for (double t = 0.25; t < 2.9; t += 0.25) {
    EXPECT_EQ(streamer.next_bytes(t), "?");
    streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,127|FS:0,0>", t);
    streamer.on_time(t);
    ASSERT_EQ(streamer.state(), GrblState::streaming) << "within the dwell and the timeout";
  }
  ASSERT_TRUE(streamer.deadline());
  EXPECT_DOUBLE_EQ(*streamer.deadline(), 3.0);
  streamer.on_time(3.0);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("line 1 unanswered for 3.0 s while grbl reports 'Idle'"),
            std::string::npos)
      << streamer.failure();
}

// `$$` after the handshake, before any line: each setting below what the profile needs is
// named, with the value to set.
TEST(GrblStreamer, SettingsTooLowForTheProfileFailBeforeAnyLine) {
  GrblStreamerConfig config;
  config.handshake = true;
  config.settings_needed = {{110, 9000.0, "X max rate (mm/min) for joints.x.max_velocity 150 mm/s"},
                            {120, 2000.0, "X acceleration"},
                            {113, 7200.0, "B max rate"}};
  GrblStreamer streamer({"G1 X1 F100"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:100,1023|FS:0,0>", 0.1);
  EXPECT_EQ(streamer.next_bytes(0.1), "$$\n");
  for (const char* line : {"$0=5.0", "$110=500.000", "$113=36000.000", "$120=2000.000", "ok"}) {
    streamer.on_reply(line, 0.2);
  }
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_EQ(streamer.failure(),
            "grbl's settings are too low for this profile (1):\n  $110=500.000 is below "
            "9000.000: X max rate (mm/min) for joints.x.max_velocity 150 mm/s; set $110=9000.000");
  EXPECT_EQ(streamer.next_bytes(0.3), "");

  GrblStreamer enough({"G1 X1 F100"}, config);
  enough.next_bytes(0.0);
  enough.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:100,1023|FS:0,0>", 0.1);
  EXPECT_EQ(enough.next_bytes(0.1), "$$\n");
  for (const char* line : {"$110=9000", "$113=36000", "$120=2000", "ok"})
    enough.on_reply(line, 0.2);
  EXPECT_EQ(enough.next_bytes(0.2), "G1 X1 F100\n");
  enough.on_reply("ok", 0.3);
  EXPECT_EQ(enough.state(), GrblState::done) << enough.failure();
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

// A streamer that took the handshake at the origin and wrote every line (numbered), with
// the first `answered` of them answered, then lost its link and got it back at 2 s.
GrblStreamer reconnected_after(const std::vector<std::string>& commands, std::size_t answered) {
  GrblStreamerConfig config;
  config.handshake = true;
  config.number_lines = true;
  GrblStreamer streamer(commands, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 0.1);
  std::string expected;
  for (std::size_t i = 0; i < commands.size(); ++i) {
    expected += "N" + std::to_string(i + 1) + " " + commands[i] + "\n";
  }
  EXPECT_EQ(streamer.next_bytes(0.1), expected);
  for (std::size_t i = 0; i < answered; ++i) streamer.on_reply("ok", 0.2);
  streamer.hold_for_reconnect();
  EXPECT_EQ(streamer.next_bytes(1.0), "") << "nothing while the link is away";
  EXPECT_FALSE(streamer.deadline()) << "no timeout while the link is away";
  streamer.reconnected(2.0);
  return streamer;
}

TEST(GrblStreamer, AfterAReconnectOnlyTheLinesGrblNeverGotGoAgain) {
  GrblStreamer streamer = reconnected_after({"G90", "G1 X1 F100", "G1 X2", "G1 X3", "G1 X4"}, 1);
  EXPECT_EQ(streamer.next_bytes(2.0), "?") << "a status query, and no line";
  // Still running line 3: lines 1 to 3 reached grbl.
  streamer.on_reply("<Run|MPos:1.500,0.000,0.000,0.000,0.000|Bf:14,128|Ln:3|FS:100,0>", 2.1);
  EXPECT_EQ(streamer.next_bytes(2.2), "");
  // A late answer for a line grbl still had: not counted against any line yet.
  streamer.on_reply("ok", 2.3);
  EXPECT_EQ(streamer.acknowledged_lines(), 1u);
  EXPECT_EQ(streamer.next_bytes(2.3), "?");
  // Idle at X3 with an empty buffer: lines 1 to 4 ran, line 5 never arrived.
  streamer.on_reply("<Idle|MPos:3.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 2.4);
  EXPECT_FALSE(streamer.recovering());
  EXPECT_EQ(streamer.acknowledged_lines(), 4u);
  EXPECT_EQ(streamer.answers_lost(), 3u);
  EXPECT_EQ(streamer.lines_resent(), 1u);
  EXPECT_EQ(streamer.next_bytes(2.4), "N5 G1 X4\n");
  streamer.on_reply("ok", 2.5);
  EXPECT_EQ(streamer.state(), GrblState::done) << streamer.failure();
}

TEST(GrblStreamer, AfterAReconnectLinesThatDoNotMoveTheAxesCannotBeToldApart) {
  // T0 leaves the axes where G1 X1 put them: whether it ran is not known.
  GrblStreamer streamer = reconnected_after({"G90", "G1 X1 F100", "T0", "G1 X2"}, 1);
  EXPECT_EQ(streamer.next_bytes(2.0), "?");
  streamer.on_reply("<Idle|MPos:1.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 2.1);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("cannot be told to have run lines 3 to 3"), std::string::npos)
      << streamer.failure();
  EXPECT_EQ(streamer.next_bytes(2.2), "");
}

TEST(GrblStreamer, AfterAReconnectAPositionNoLineLeavesFailsTheStream) {
  GrblStreamer streamer = reconnected_after({"G90", "G1 X1 F100", "G1 X2"}, 1);
  EXPECT_EQ(streamer.next_bytes(2.0), "?");
  streamer.on_reply("<Idle|MPos:7.000,0.000,0.000,0.000,0.000|Bf:15,128|FS:0,0>", 2.1);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("lost or changed on the way"), std::string::npos)
      << streamer.failure();
}

TEST(GrblStreamer, AfterAReconnectHalfALineInGrblsBufferFailsTheStream) {
  GrblStreamer streamer = reconnected_after({"G90", "G1 X1 F100", "G1 X2"}, 1);
  for (int i = 0; i < 3; ++i) {
    const double t = 2.0 + 0.3 * i;
    EXPECT_EQ(streamer.next_bytes(t), "?");
    streamer.on_reply("<Idle|MPos:1.000,0.000,0.000,0.000,0.000|Bf:15,122|FS:0,0>", t + 0.1);
  }
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_NE(streamer.failure().find("holds 6 bytes of a line cut by the disconnect"),
            std::string::npos)
      << streamer.failure();
}

// grblHAL reports Idle, its buffer empty, between taking a line and answering it
// (tests/data/grblhal/xyzac5-dwell.wire): no lost answer, and not done. Answers are lost
// only once grbl has been idle with every line taken (Ln: the last), its buffer empty and
// the axes where the last line leaves them for the reply timeout past the dwells unanswered.
TEST(GrblStreamer, AnIdleReportBeforeAnOkIsNoLostAnswer) {
  GrblStreamerConfig config;
  config.handshake = true;
  config.number_lines = true;
  config.reply_timeout_s = 1.0;
  GrblStreamer streamer({"G90", "G1 X1 F100", "G1 X2", "G4 P1"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,127|FS:0,0>", 0.1);
  EXPECT_EQ(streamer.next_bytes(0.3), "?N1 G90\nN2 G1 X1 F100\nN3 G1 X2\nN4 G4 P1\n");
  streamer.on_reply("ok", 0.4);
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,127|Ln:2|FS:0,0>", 0.45);
  EXPECT_EQ(streamer.acknowledged_lines(), 1u) << "line 2 is taken, not yet answered";
  streamer.on_reply("ok", 0.5);
  streamer.on_reply("ok", 0.6);  // line 3's; line 4's (the dwell) is lost
  for (double t = 0.75; t < 2.6; t += 0.25) {
    EXPECT_EQ(streamer.next_bytes(t), "?");
    streamer.on_reply("<Idle|MPos:2.000,0.000,0.000,0.000,0.000|Bf:15,127|Ln:4|FS:0,0>", t);
    streamer.on_time(t);
    ASSERT_EQ(streamer.state(), GrblState::streaming) << "within the dwell and the timeout";
  }
  EXPECT_EQ(streamer.answers_lost(), 0u);
  streamer.on_time(2.6);
  EXPECT_EQ(streamer.state(), GrblState::done) << streamer.failure();
  EXPECT_EQ(streamer.answers_lost(), 1u);
}

}  // namespace
}  // namespace trunnion::drivers

namespace trunnion::drivers {
namespace {

// The daemon's M114 on grbl: once every line is answered, `?` until grbl no longer moves;
// that report ends the stream and says where the axes stopped.
TEST(GrblStreamer, StatusAtEndWaitsUntilGrblStopsMoving) {
  GrblStreamerConfig config;
  config.status_at_end = true;
  GrblStreamer streamer({"G1 X10 F600"}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?G1 X10 F600\n");
  streamer.on_reply("<Idle|MPos:0.000,0.000,0.000,0.000,0.000|Bf:15,127|FS:0,0>", 0.01);
  streamer.on_reply("ok", 0.02);
  EXPECT_EQ(streamer.state(), GrblState::streaming);
  EXPECT_EQ(streamer.next_bytes(0.03), "?");
  streamer.on_reply("<Run|MPos:4.000,0.000,0.000,0.000,0.000|Bf:14,127|FS:600,0>", 0.04);
  EXPECT_EQ(streamer.state(), GrblState::streaming);
  EXPECT_EQ(streamer.next_bytes(0.5), "?");
  streamer.on_reply("<Idle|MPos:10.000,0.000,0.000,0.000,0.000|Bf:15,127|FS:0,0>", 1.1);
  ASSERT_EQ(streamer.state(), GrblState::done);
  EXPECT_EQ(streamer.last_status()->machine_position[0], 10.0);
}

// A status read alone, on a board still answering lines a host that died had sent: those
// answers and a boot banner are not failures; an alarm report ends it (the host decides).
TEST(GrblStreamer, AStatusReadAloneLetsOtherLinesAnswersPass) {
  GrblStreamerConfig config;
  config.status_at_end = true;
  GrblStreamer streamer({}, config);
  EXPECT_EQ(streamer.next_bytes(0.0), "?");
  streamer.on_reply("ok", 0.01);
  streamer.on_reply("error:20", 0.02);
  streamer.on_reply("GrblHAL 1.1f ['$' or '$HELP' for help]", 0.03);
  EXPECT_EQ(streamer.state(), GrblState::streaming) << streamer.failure();
  EXPECT_EQ(streamer.next_bytes(0.04), "?");
  streamer.on_reply("<Alarm|MPos:1.000,2.000,3.000,0.000,0.000|Bf:15,127|FS:0,0>", 0.05);
  EXPECT_EQ(streamer.state(), GrblState::done);
  EXPECT_EQ(streamer.last_status()->state, "Alarm");
  EXPECT_TRUE(streamer.line_errors().empty());
}

// Which lines grbl refused, by index: the first error and those its error lock refused.
TEST(GrblStreamer, RefusedLinesAreTheErrorAnswers) {
  GrblStreamer streamer({"G1 X1 F600", "G1 X2 E1", "G1 X3"});
  streamer.next_bytes(0.0);
  streamer.on_reply("ok", 0.01);
  streamer.on_reply("error:36", 0.02);
  streamer.on_reply("error:36", 0.03);
  EXPECT_EQ(streamer.state(), GrblState::failed);
  EXPECT_EQ(streamer.refused_lines(), (std::vector<std::size_t>{1, 2}));
}

}  // namespace
}  // namespace trunnion::drivers
