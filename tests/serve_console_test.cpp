// `trunnion console`'s pure parts: what a console line asks the daemon, and which status
// pushes are worth printing above the line being typed.
#include <gtest/gtest.h>

#include "drivers/line_streamer.hpp"
#include "host/client.hpp"
#include "host/console_terminal.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;

TEST(Console, LinesBecomeRequestsOrGcode) {
  EXPECT_EQ(parse_console_line("status").method, "status.query");
  const ConsoleCommand jog = parse_console_line("jog X 5 2 part");
  EXPECT_EQ(jog.method, "jog");
  EXPECT_EQ(jog.params["distance"], 5.0);
  EXPECT_EQ(jog.params["speed"], 2.0);
  EXPECT_EQ(jog.params["frame"], "part");
  EXPECT_FALSE(parse_console_line("jog X").error.empty());
  EXPECT_TRUE(parse_console_line("jog X").method.empty());
  const ConsoleCommand gcode = parse_console_line("M105");
  EXPECT_EQ(gcode.method, "gcode.script");
  EXPECT_EQ(gcode.params["script"], "M105");
  EXPECT_TRUE(parse_console_line("quit").quit);
  EXPECT_TRUE(parse_console_line("   ").method.empty());
}

// Only G, M and T lines (or `raw LINE`, `!LINE`) reach the board; other words are the
// console's own commands, and a word it does not know is an error, not G-code.
TEST(Console, OnlyGcodeLinesGoToTheBoard) {
  EXPECT_EQ(parse_console_line("jobs").method, "job.list");
  const ConsoleCommand validate = parse_console_line("validate part");
  EXPECT_EQ(validate.method, "job.validate");
  EXPECT_EQ(validate.params["job"], "part");
  EXPECT_FALSE(parse_console_line("validate").error.empty());
  EXPECT_FALSE(parse_console_line("help").message.empty());
  for (const char* line : {"G28", "g1 x5 f600", "M105", "T1", "  G90"}) {
    const ConsoleCommand c = parse_console_line(line);
    EXPECT_EQ(c.method, "gcode.script") << line;
  }
  EXPECT_EQ(parse_console_line("raw $X").params["script"], "$X");
  EXPECT_EQ(parse_console_line("!$H").params["script"], "$H");
  for (const char* line : {"frobnicate", "list", "Gx", "X10", "status2"}) {
    const ConsoleCommand c = parse_console_line(line);
    EXPECT_TRUE(c.method.empty()) << line << " went to " << c.method;
    EXPECT_NE(c.error.find("unknown command"), std::string::npos) << line << ": " << c.error;
  }
  EXPECT_FALSE(parse_console_line("raw").error.empty());
}

TEST(Console, LiveStatusTellsStateLayerAndErrorsNotTemperatures) {
  const json idle = {
      {"state", "idle"}, {"board_errors", 0}, {"temperatures", {{"T0", {{"actual", 20.0}}}}}};
  json warmer = idle;
  warmer["temperatures"]["T0"]["actual"] = 21.0;
  EXPECT_EQ(live_status_line(idle, warmer), "");

  json printing = idle;
  printing["state"] = "printing";
  printing["reason"] = "/jobs/part";
  printing["job"] = {{"layer", 1}, {"layers", 4}, {"percent", 25.0}, {"eta_s", 30.0}};
  EXPECT_EQ(live_status_line(idle, printing),
            "state: printing (/jobs/part); layer 1 of 4 [#####...............] 25.0%, ETA 30 s");
  json same_layer = printing;
  same_layer["job"]["percent"] = 26.0;
  EXPECT_EQ(live_status_line(printing, same_layer), "");
  json errors = printing;
  errors["board_errors"] = 2;
  EXPECT_EQ(live_status_line(printing, errors), "board errors: 2");
}

TEST(Console, HistoryLivesUnderXdgStateHome) {
  const char* old = std::getenv("XDG_STATE_HOME");
  const std::string saved = old ? old : "";
  ::setenv("XDG_STATE_HOME", "/tmp/state-home", 1);
  EXPECT_EQ(console_history_path(), "/tmp/state-home/trunnion/console_history");
  if (old) {
    ::setenv("XDG_STATE_HOME", saved.c_str(), 1);
  } else {
    ::unsetenv("XDG_STATE_HOME");
  }
}

// The console's M105 answer printed twice: Marlin answers M105 with "ok T:..." without N even
// when its other oks carry N P B (ADVANCED_OK). The streamer took it for no ok at all, timed
// out, poked with another M105 and got a second answer. It is the M105's ok.
TEST(Console, AnM105AnswerWithoutLineNumberIsItsOkUnderAdvancedOk) {
  drivers::LineStreamer streamer({"M105"});
  EXPECT_EQ(streamer.next_bytes(0.0).rfind("N0 M110", 0), 0u);
  streamer.on_reply("ok N0 P16 B4", 0.01);
  ASSERT_TRUE(streamer.uses_advanced_ok());
  const std::string first = streamer.next_bytes(0.01);
  EXPECT_EQ(first.rfind("N1 M105*", 0), 0u) << first;
  streamer.on_reply("ok T:25.0 /0.0 B:25.0 /0.0 T0:25.0 /0.0 @:0 B@:0", 0.02);
  EXPECT_EQ(streamer.confirmed_lines(), 1u);
  EXPECT_EQ(streamer.state(), drivers::StreamState::done);
  // Nothing more goes out: no poke, no second M105.
  streamer.on_time(10.0);
  EXPECT_EQ(streamer.next_bytes(10.0), "");
  EXPECT_EQ(streamer.statistics().pokes, 0u);
}

}  // namespace
}  // namespace trunnion::host
