// Wire transcripts recorded from grblHAL's own Simulator (tests/data/grblhal/README.md),
// replayed against GrblStreamer and against the simulated grbl board: what the real firmware
// answered, in the order it answered, with its status reports where they came.
#include <gtest/gtest.h>

#include <algorithm>
#include <deque>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "drivers/grbl_streamer.hpp"
#include "sim/grbl_board.hpp"

namespace trunnion::test {
namespace {

using sim::GrblBoard;

const std::string kData = std::string(TRUNNION_SOURCE_DIR) + "/tests/data/grblhal/";

// One line of a transcript: `> text` a line the host sent (a newline after it), `>?` the
// realtime status query, `>^X` Ctrl-X, `< text` a line grblHAL sent.
struct WireEvent {
  enum Kind { sent_line, sent_status_query, sent_reset, received } kind;
  std::string text;
};

std::vector<WireEvent> read_wire(const std::string& name) {
  std::ifstream file(kData + name);
  EXPECT_TRUE(file) << "cannot read " << kData + name;
  std::vector<WireEvent> events;
  std::string line;
  while (std::getline(file, line)) {
    if (line == ">?") {
      events.push_back({WireEvent::sent_status_query, ""});
    } else if (line == ">^X") {
      events.push_back({WireEvent::sent_reset, ""});
    } else if (line.rfind("> ", 0) == 0 || line == ">") {
      events.push_back({WireEvent::sent_line, line.size() > 2 ? line.substr(2) : ""});
    } else if (line.rfind("< ", 0) == 0 || line == "<") {
      events.push_back({WireEvent::received, line.size() > 2 ? line.substr(2) : ""});
    }
  }
  return events;
}

// The G-code lines sent, without the `N<k> ` the streamer adds itself.
std::vector<std::string> commands_of(const std::vector<WireEvent>& events) {
  std::vector<std::string> commands;
  for (const WireEvent& e : events) {
    if (e.kind != WireEvent::sent_line) continue;
    const std::size_t space = e.text.find(' ');
    commands.push_back(e.text.rfind('N', 0) == 0 ? e.text.substr(space + 1) : e.text);
  }
  return commands;
}

bool is_answer(const std::string& text) {
  return text == "ok" || text.rfind("error:", 0) == 0;
}

drivers::GrblStreamerConfig recorded_host(const std::string& mpos_axes) {
  drivers::GrblStreamerConfig config;
  config.handshake = true;
  config.number_lines = true;
  config.receive_buffer_bytes = 1023;  // [OPT:...,1024]: the Simulator's 1024-byte ring
  config.mpos_axes = mpos_axes;
  return config;
}

// Replays what grblHAL sent to a streamer given the lines the host sent, 50 ms apart: the
// streamer sends the recorded lines in order and is still streaming until the last answer.
struct Replay {
  drivers::GrblStreamer streamer;
  std::vector<std::string> lines_sent;
  std::size_t answers = 0;
  bool done_early = false;

  Replay(const std::vector<WireEvent>& events, drivers::GrblStreamerConfig config,
         std::vector<std::string> commands, std::size_t answers_to_replay = SIZE_MAX)
      : streamer(std::move(commands), config) {
    double now = 0.0;
    take(streamer.next_bytes(now));
    std::size_t total_answers = 0;
    for (const WireEvent& e : events)
      total_answers += e.kind == WireEvent::received && is_answer(e.text);
    const std::size_t last = std::min(total_answers, answers_to_replay);
    for (const WireEvent& e : events) {
      if (e.kind != WireEvent::received) continue;
      if (answers == last) break;
      now += 0.05;
      streamer.on_time(now);
      if (is_answer(e.text)) ++answers;
      streamer.on_reply(e.text, now);
      if (answers < total_answers && streamer.state() == drivers::GrblState::done) {
        done_early = true;
      }
      take(streamer.next_bytes(now));
    }
  }

  void take(const std::string& bytes) {
    std::string line;
    for (const char c : bytes) {
      if (c == '?') continue;
      if (c == '\n') {
        lines_sent.push_back(line);
        line.clear();
      } else {
        line += c;
      }
    }
  }
};

std::vector<std::string> recorded_lines(const std::vector<WireEvent>& events) {
  std::vector<std::string> lines;
  for (const WireEvent& e : events) {
    if (e.kind == WireEvent::sent_line) lines.push_back(e.text);
  }
  return lines;
}

// A status report that comes before the ok of the line its Ln: names (the dwell: Idle, Ln:3,
// for three seconds before its ok) is no lost answer.
TEST(LinksGrblReplay, ADwellsStatusReportsBeforeItsOkLoseNoAnswer) {
  const std::vector<WireEvent> events = read_wire("xyzac5-dwell.wire");
  Replay replay(events, recorded_host("XYZAC"), commands_of(events));
  EXPECT_FALSE(replay.done_early) << "done before grblHAL answered the dwell";
  EXPECT_EQ(replay.streamer.state(), drivers::GrblState::done) << replay.streamer.failure();
  EXPECT_EQ(replay.streamer.answers_lost(), 0u);
  EXPECT_EQ(replay.lines_sent, recorded_lines(events));
}

TEST(LinksGrblReplay, AFiveAxisProgramWithStatusPollsRunsWhole) {
  for (const auto& [file, axes] :
       {std::pair<std::string, std::string>{"xyzac5-program.wire", "XYZAC"},
        {"xyzbc5-program-bc.wire", "XYZBC"}}) {
    const std::vector<WireEvent> events = read_wire(file);
    Replay replay(events, recorded_host(axes), commands_of(events));
    EXPECT_FALSE(replay.done_early) << file;
    EXPECT_EQ(replay.streamer.state(), drivers::GrblState::done)
        << file << ": " << replay.streamer.failure();
    EXPECT_EQ(replay.streamer.answers_lost(), 0u) << file;
    EXPECT_TRUE(replay.streamer.line_errors().empty()) << file;
    EXPECT_EQ(replay.lines_sent, recorded_lines(events)) << file;
  }
}

// grblHAL's error lock: after `error:36` (an E word) it answers the next G-code line with
// error:36 too, whatever it says. The streamer sends nothing after the error and fails with
// grblHAL's code, its meaning and what to do.
TEST(LinksGrblReplay, AfterAnErrorNothingMoreIsStreamedIntoTheLock) {
  const std::vector<WireEvent> events = read_wire("xyzac5-errors.wire");
  std::vector<std::string> commands = commands_of(events);
  ASSERT_GE(commands.size(), 4u);
  ASSERT_EQ(commands[2], "G1 X2 E1");
  ASSERT_EQ(commands[3], "G1 X3");
  commands.resize(4);  // what grblHAL answered before the host sent $X
  commands.push_back("G1 X5 Y0 Z0 A0 C0 F600");
  commands.push_back("G1 X6 Y0 Z0 A0 C0 F600");
  drivers::GrblStreamerConfig config = recorded_host("XYZAC");
  config.receive_buffer_bytes = 40;  // line 4 goes after the first ok; 5 waits for room
  Replay replay(events, config, commands, 4);
  EXPECT_EQ(replay.answers, 4u);
  EXPECT_EQ(replay.streamer.state(), drivers::GrblState::failed);
  const std::string& failure = replay.streamer.failure();
  EXPECT_NE(failure.find("grbl refused line 3 ('G1 X2 E1'): error:36"), std::string::npos)
      << failure;
  EXPECT_NE(failure.find("'$X'"), std::string::npos) << failure;
  EXPECT_NE(failure.find("1 line(s) it already had were refused"), std::string::npos) << failure;
  EXPECT_EQ(replay.lines_sent.size(), 4u) << "a line went into grblHAL's error lock";
  EXPECT_EQ(replay.streamer.line_errors(),
            (std::vector<std::string>{"line 3: error:36",
                                      "line 4: error:36 (refused by the error lock)"}));
}

// The same transcripts fed to the simulated grbl board: the lines as recorded, its answers
// against grblHAL's. What depends on timing is normalised (tests/data/grblhal/README.md):
// the board's clock moves only where the recording shows the real board had got to (an
// answer not given yet: run to the board's next events until it comes; a Run report with
// Ln:k: until block k runs; an Idle report: until the moves are done); status reports
// compare state, Ln: and, at rest, MPos (not Bf, FS, nor the rotating Ov/WCO/A/TLR fields),
// unless the board has already answered more than the recording shows there; the lines
// answering `$I` are not modelled and skipped.
struct NormalisedStatus {
  std::string state;
  std::string line_number;
  std::string mpos;
};

NormalisedStatus normalised(const std::string& report) {
  const drivers::GrblReply reply = drivers::parse_grbl_reply(report);
  NormalisedStatus status;
  status.state = reply.status.state;
  if (reply.status.line_number) status.line_number = std::to_string(*reply.status.line_number);
  const std::size_t at = report.find("MPos:");
  status.mpos = report.substr(at + 5, report.find('|', at) - at - 5);
  return status;
}

bool answers_dollar_i(const std::string& text) {
  return text.rfind("[VER:", 0) == 0 || text.rfind("[OPT:", 0) == 0 ||
         text.rfind("[AXS:", 0) == 0 || text.rfind("[NEWOPT:", 0) == 0 ||
         text.rfind("[FIRMWARE:", 0) == 0 || text.rfind("[SIGNALS:", 0) == 0 ||
         text.rfind("[NVS STORAGE:", 0) == 0 || text.rfind("[DRIVER", 0) == 0;
}

void replay_on_board(const std::string& file, char tilt) {
  SCOPED_TRACE(file);
  sim::GrblBoardConfig config;
  config.tilt_letter = tilt;
  config.extruder_letters = "";  // the 5-axis builds: no extruder axes
  config.rx_buffer_bytes = 1024;
  config.planner_blocks = 100;
  config.acceleration = 1000.0;  // $120-$122 as recorded ($122 500: Z moves little here)
  GrblBoard board(config);
  board.take_output();  // the boot banner went before the recording began
  double now = 0.0;
  std::deque<std::string> given;
  const auto collect = [&] {
    std::string line;
    for (const char c : board.take_output()) {
      if (c == '\r') continue;
      if (c == '\n') {
        if (line.rfind('<', 0) != 0) given.push_back(line);
        line.clear();
      } else {
        line += c;
      }
    }
  };
  const auto run_until = [&](auto&& reached) {
    for (int step = 0; step < 10000 && !reached(); ++step) {
      const std::optional<double> next = board.next_event();
      if (!next) break;
      now = std::max(now, *next);
      board.advance(now);
      collect();
    }
  };
  bool reset_in_motion = false;
  for (const WireEvent& e : read_wire(file)) {
    switch (e.kind) {
      case WireEvent::sent_line:
        board.receive(e.text + "\n", now);
        collect();
        break;
      case WireEvent::sent_status_query:
        break;  // its report is taken where the recording shows it (the real board lags)
      case WireEvent::sent_reset:
        reset_in_motion = board.state() == "Run";
        board.receive("\x18", now);
        collect();
        break;
      case WireEvent::received: {
        if (answers_dollar_i(e.text)) continue;
        if (e.text.rfind('<', 0) == 0) {
          // The board takes a line the moment it has it; grblHAL a little later. A report
          // while the board has answered more than the recording shows is not compared.
          if (!given.empty()) continue;
          const NormalisedStatus recorded = normalised(e.text);
          if (recorded.state == "Run" && !recorded.line_number.empty()) {
            run_until([&] {
              const NormalisedStatus now_at = normalised(board.status_report());
              return now_at.state != "Run" ||
                     std::stol(now_at.line_number.empty() ? "0" : now_at.line_number) >=
                         std::stol(recorded.line_number);
            });
          }
          if (recorded.state == "Idle") run_until([&] { return board.planner_used() == 0; });
          const NormalisedStatus simulated = normalised(board.status_report());
          EXPECT_EQ(simulated.line_number, recorded.line_number)
              << e.text << " vs " << board.status_report();
          // `Run` with the planner all free (Bf:100): grblHAL finishing the steps of a block it
          // has taken off its planner; the board is done with it at once.
          const bool finishing_steps = recorded.state == "Run" && simulated.state == "Idle" &&
                                       e.text.find("|Bf:100,") != std::string::npos;
          if (finishing_steps) continue;
          EXPECT_EQ(simulated.state, recorded.state) << e.text << " vs " << board.status_report();
          if (recorded.state != "Run" && !reset_in_motion) {
            EXPECT_EQ(simulated.mpos, recorded.mpos) << e.text << " vs " << board.status_report();
          }
          continue;
        }
        run_until([&] { return !given.empty(); });
        ASSERT_FALSE(given.empty()) << "the board never gave '" << e.text << "'";
        EXPECT_EQ(given.front(), e.text);
        given.pop_front();
        break;
      }
    }
  }
  EXPECT_TRUE(given.empty()) << "the board said more: " << given.front();
}

TEST(LinksGrblReplay, TheSimulatedBoardAnswersAsGrblhalDid) {
  replay_on_board("xyzac5-banner.wire", 'A');
  replay_on_board("xyzac5-dwell.wire", 'A');
  replay_on_board("xyzac5-program.wire", 'A');
  replay_on_board("xyzbc5-program-bc.wire", 'B');
  replay_on_board("xyzac5-errors.wire", 'A');
  replay_on_board("xyzac5-reset.wire", 'A');
}

}  // namespace
}  // namespace trunnion::test
