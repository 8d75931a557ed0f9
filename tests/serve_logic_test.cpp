// The daemon's pure parts: the state machine, the API request parser and its helpers, the
// position tracker with jogs and park/unpark, the journal. No threads, no sockets.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "drivers/line_streamer.hpp"
#include "host/api.hpp"
#include "host/job_validation.hpp"
#include "host/journal.hpp"
#include "host/line_queue.hpp"
#include "host/machine_position.hpp"
#include "host/printer_state.hpp"
#include "host/virtual_port.hpp"
#include "job_test_support.hpp"
#include "serve_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

using nlohmann::json;
using S = PrinterState;
using E = PrinterEvent;

TEST(PrinterStateMachine, FollowsAPrintFromConnectToDone) {
  PrinterStateMachine m;
  EXPECT_EQ(m.state(), S::disconnected);
  EXPECT_TRUE(m.handle(E::connect, "port", 0.0));
  EXPECT_TRUE(m.handle(E::connected, "answered", 1.0));
  EXPECT_TRUE(m.handle(E::home, "G28", 2.0));
  EXPECT_EQ(m.state(), S::homing);
  EXPECT_TRUE(m.handle(E::command_done, "homed", 3.0));
  EXPECT_TRUE(m.handle(E::start_print, "job", 4.0));
  EXPECT_TRUE(m.handle(E::pause, "operator", 5.0));
  EXPECT_EQ(m.state(), S::paused);
  EXPECT_TRUE(m.handle(E::resume, "operator", 6.0));
  EXPECT_TRUE(m.handle(E::finish, "all lines", 7.0));
  EXPECT_EQ(m.state(), S::done);
  // A finished job leaves the printer ready for the next.
  EXPECT_TRUE(accepts_commands(m.state()));
  EXPECT_TRUE(m.handle(E::start_print, "again", 8.0));
  ASSERT_EQ(m.history().size(), 9u);
  EXPECT_EQ(describe(m.history()[2]), "idle -> homing (home: G28)");
}

TEST(PrinterStateMachine, RefusesWhatTheTableDoesNotAllow) {
  PrinterStateMachine m;
  EXPECT_FALSE(m.handle(E::start_print, "", 0));  // not connected
  m.handle(E::connect, "", 0);
  m.handle(E::connected, "", 0);
  EXPECT_FALSE(m.handle(E::resume, "", 0));  // nothing paused
  EXPECT_FALSE(m.handle(E::cancel, "", 0));
  m.handle(E::start_print, "", 0);
  EXPECT_FALSE(m.handle(E::home, "", 0));  // no homing mid-print
  EXPECT_FALSE(m.handle(E::start_print, "", 0));
  EXPECT_FALSE(m.handle(E::reset, "", 0));
  EXPECT_EQ(m.state(), S::printing);
  EXPECT_EQ(m.history().size(), 3u);  // refusals leave no trace
}

TEST(PrinterStateMachine, EmergencyStopFromEveryStateAndOnlyResetLeavesIt) {
  for (int i = 0; i <= static_cast<int>(S::e_stopped); ++i) {
    const S s = static_cast<S>(i);
    EXPECT_EQ(transition(s, E::emergency_stop), S::e_stopped) << state_name(s);
  }
  EXPECT_EQ(transition(S::e_stopped, E::link_lost), std::nullopt);
  EXPECT_EQ(transition(S::e_stopped, E::start_print), std::nullopt);
  EXPECT_EQ(transition(S::e_stopped, E::reset), S::connecting);
  EXPECT_EQ(transition(S::printing, E::link_lost), S::disconnected);
  EXPECT_EQ(parse_state("e-stopped"), S::e_stopped);
  EXPECT_EQ(parse_state("nonsense"), std::nullopt);
}

TEST(PrinterStateMachine, KeepsABoundedHistory) {
  PrinterStateMachine m(4);
  m.handle(E::connect, "", 0);
  for (int i = 0; i < 10; ++i) m.handle(E::emergency_stop, std::to_string(i), i);
  EXPECT_EQ(m.history().size(), 4u);
  EXPECT_EQ(m.reason(), "9");
}

TEST(ApiRequest, ParsesAKnownMethodWithItsParams) {
  const ApiParse p = parse_api_request(
      R"({"id": 7, "method": "jog", "params": {"axis": "X", "distance": -2.5, "frame": "part"}})");
  ASSERT_TRUE(p.request);
  EXPECT_EQ(p.request->id, 7);
  EXPECT_EQ(p.request->method, "jog");
  EXPECT_EQ(p.request->params["distance"], -2.5);
  const ApiParse bare = parse_api_request(R"({"method":"status.query"})");
  ASSERT_TRUE(bare.request);
  EXPECT_TRUE(bare.request->id.is_null());
  EXPECT_TRUE(bare.request->params.is_object());
}

TEST(ApiRequest, AnswersEveryMistakeWithItsOwnError) {
  const auto code = [](std::string_view line) {
    const ApiParse p = parse_api_request(line);
    EXPECT_FALSE(p.request) << line;
    return p.error_response["error"]["code"].get<int>();
  };
  EXPECT_EQ(code("not json"), -32700);
  EXPECT_EQ(code("[1,2]"), -32600);
  EXPECT_EQ(code(R"({"id": {}, "method": "info"})"), -32600);
  EXPECT_EQ(code(R"({"id": 1})"), -32600);
  EXPECT_EQ(code(R"({"method": "print.explode"})"), -32601);
  EXPECT_EQ(code(R"({"method": "jog", "params": []})"), -32602);
  EXPECT_EQ(code(R"({"method": "jog", "params": {"axis": "X"}})"), -32602);  // no distance
  EXPECT_EQ(code(R"({"method": "jog", "params": {"axis": "X", "distance": "far"}})"), -32602);
  EXPECT_EQ(code(R"({"method": "home", "params": {"speed": 3}})"), -32602);  // unknown param
  const ApiParse p = parse_api_request(R"({"id": "a", "method": "gcode.script"})");
  EXPECT_EQ(p.error_response["id"], "a");
  EXPECT_EQ(p.error_response["error"]["message"], "gcode.script: \"script\" is required");
}

TEST(ApiJobPath, StaysInsideTheJobsDirectory) {
  testing::ScratchDirectory scratch;
  const auto jobs = scratch.path() / "jobs";
  std::filesystem::create_directories(jobs / "part");
  scratch.write("secret.gcode", "G28\n");
  std::filesystem::create_symlink(scratch.path() / "secret.gcode", jobs / "link.gcode");
  std::string error;
  const auto inside = job_path_inside(jobs, "part", error);
  ASSERT_TRUE(inside) << error;
  EXPECT_EQ(*inside, std::filesystem::weakly_canonical(jobs / "part"));
  const std::vector<std::string> escapes = {"../secret.gcode",
                                            "part/../../secret.gcode",
                                            (scratch.path() / "secret.gcode").string(),
                                            "link.gcode",
                                            "",
                                            "."};
  for (const std::string& escape : escapes) {
    error.clear();
    EXPECT_FALSE(job_path_inside(jobs, escape, error)) << escape;
    EXPECT_FALSE(error.empty());
  }
  EXPECT_NE(error.find("outside the jobs directory"), std::string::npos) << error;
}

TEST(ApiStatusDiff, HoldsOnlyWhatChanged) {
  const json before = {{"state", "printing"}, {"job", {{"layer", 3}, {"layers", 17}}}, {"x", 1}};
  const json after = {{"state", "printing"}, {"job", {{"layer", 4}, {"layers", 17}}}};
  const json diff = status_diff(before, after);
  EXPECT_EQ(diff, (json{{"job", {{"layer", 4}}}, {"x", nullptr}}));
  EXPECT_TRUE(status_diff(after, after).empty());
  // Applying the diff as a merge patch gives the new status.
  json patched = before;
  patched.merge_patch(diff);
  EXPECT_EQ(patched, after);
}

TEST(GcodePositionTracker, FollowsAbsoluteRelativeAndSetPositions) {
  GcodePositionTracker t('B');
  t.feed("G90");
  t.feed("M83");
  t.feed("G1 X10 Y-5 Z3 B12.5 C-90 E1.5 F1200");
  t.feed("G1 E0.5");
  EXPECT_DOUBLE_EQ(t.position().joints[3], 12.5);
  EXPECT_DOUBLE_EQ(t.position().e, 2.0);
  EXPECT_DOUBLE_EQ(t.feed_rate(), 1200.0);
  t.feed("G91");
  t.feed("G1 X1 C10");
  EXPECT_DOUBLE_EQ(t.position().joints[0], 11.0);
  EXPECT_DOUBLE_EQ(t.position().joints[4], -80.0);
  t.feed("G90");
  t.feed("G92 E0");
  EXPECT_DOUBLE_EQ(t.position().e, 0.0);
  t.feed("T1");
  t.feed("M109 S215 T1");
  t.feed("M140 S60");
  EXPECT_EQ(t.tool(), 1);
  EXPECT_DOUBLE_EQ(t.hotend_targets()[1], 215.0);
  EXPECT_DOUBLE_EQ(t.bed_target(), 60.0);
  EXPECT_TRUE(t.take_m114("X:1.000 Y:2.000 Z:3.000 B:4.0000 C:5.0000 E:6.00000 Count X:0"));
  EXPECT_DOUBLE_EQ(t.position().joints[4], 5.0);
  EXPECT_DOUBLE_EQ(t.position().e, 6.0);
  EXPECT_FALSE(t.take_m114("ok T:20"));
  EXPECT_FALSE(t.take_m114("X:1 Y:2 Z:zz B:0 C:0"));
  EXPECT_DOUBLE_EQ(t.position().joints[0], 1.0);
}

TEST(Jog, StaysWithinTheSoftLimits) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  AxesPosition at;
  at.joints = {0.0, 0.0, 50.0, 0.0, 0.0};
  const double x_max = p.limits.joint[0].max;
  JogPlan ok = plan_jog(p, at, {'X', 10.0, 5.0, JogFrame::machine});
  ASSERT_TRUE(ok.error.empty()) << ok.error;
  ASSERT_EQ(ok.commands.size(), 2u);
  EXPECT_EQ(ok.commands[1], "G1 X10 Y0 Z50 B0 C0 F300");
  JogPlan beyond = plan_jog(p, at, {'X', x_max + 1.0, 5.0, JogFrame::machine});
  EXPECT_TRUE(beyond.commands.empty());
  EXPECT_NE(beyond.error.find("outside the soft limits"), std::string::npos) << beyond.error;
  const double tilt_max_deg = p.limits.joint[3].max * 180.0 / 3.14159265358979323846;
  EXPECT_FALSE(plan_jog(p, at, {'B', tilt_max_deg + 1.0, 0.0, JogFrame::machine}).error.empty());
  EXPECT_FALSE(plan_jog(p, at, {'Q', 1.0, 0.0, JogFrame::machine}).error.empty());
  EXPECT_FALSE(plan_jog(p, at, {'C', 1.0, 0.0, JogFrame::part}).error.empty());
  // The part frame with the table tilted: the tip moves along part X, so several joints move.
  at.joints[3] = 20.0;
  JogPlan part = plan_jog(p, at, {'X', 5.0, 0.0, JogFrame::part});
  ASSERT_TRUE(part.error.empty()) << part.error;
  GcodePositionTracker t('B');
  t.feed(part.commands[1]);
  EXPECT_DOUBLE_EQ(t.position().joints[3], 20.0);
  EXPECT_GT(std::abs(t.position().joints[2] - 50.0) + std::abs(t.position().joints[0]), 1.0);
}

TEST(Park, ResumeReturnsToTheExactPointWithAllFiveAxes) {
  const profile::MachineProfile p = testing::shipped_profile("bc-table-reference");
  for (const bool relative_e : {true, false}) {
    GcodePositionTracker t('B');
    t.feed("G90");
    t.feed(relative_e ? "M83" : "M82");
    t.feed("G1 X-24.5 Y-7.9 Z38.7 B-5.5 C12.25 E3 F1612.6");
    const GcodePositionTracker saved = t;
    for (const std::string& c : park_commands(p, t, 1.0, 5.0)) t.feed(c);
    EXPECT_NEAR(t.position().joints[2], 43.7, 1e-9);
    EXPECT_NEAR(t.position().e, 2.0, 1e-9);
    t.feed("G1 X0 Y0 B0 C0 F3000");  // the operator jogs while paused
    for (const std::string& c : unpark_commands(p, saved, 1.0, 5.0)) t.feed(c);
    for (std::size_t k = 0; k < 5; ++k) {
      EXPECT_NEAR(t.position().joints[k], saved.position().joints[k], 1e-9) << k;
    }
    EXPECT_NEAR(t.position().e, saved.position().e, 1e-9);
    EXPECT_EQ(t.relative_extrusion(), relative_e);
    EXPECT_DOUBLE_EQ(t.feed_rate(), 1612.6);
  }
}

TEST(Journal, RoundTripsAndRefusesDamage) {
  JobJournal j;
  j.job = "/srv/jobs/part";
  j.profile_hash = fnv1a("profile text");
  j.lines_hash = 0xffffffffffffffffull;
  j.lines_total = 41100;
  j.lines_acknowledged = 1234;
  j.lines_executed = 1200;
  j.lines_sent = 1234;
  j.position = {1.5, -2.25, 30.0, -5.5189, 720.0};
  j.e = 12.5;
  j.tool = 1;
  j.targets = {205.0, 215.0, 60.0};
  j.state = "printing";
  j.layer = 4;
  std::string error;
  const std::optional<JobJournal> back = decode_journal(encode_journal(j), error);
  ASSERT_TRUE(back) << error;
  EXPECT_EQ(back->lines_hash, j.lines_hash);
  EXPECT_EQ(back->lines_acknowledged, 1234u);
  EXPECT_EQ(back->position, j.position);
  EXPECT_EQ(back->targets, j.targets);
  EXPECT_EQ(back->job, j.job);
  EXPECT_FALSE(decode_journal("{\"trunnion_journal\": 1}", error));
  EXPECT_FALSE(decode_journal("{\"trunnion_journal\": 2}", error));
  EXPECT_FALSE(decode_journal(encode_journal(j).substr(0, 40), error));
  j.lines_executed = 2000;
  EXPECT_FALSE(decode_journal(encode_journal(j), error));
  EXPECT_NE(error.find("lines_executed"), std::string::npos);
  // The write-ahead bound: at least what was acknowledged; a journal without it (written
  // before it existed) bounds at the acknowledged lines and their hash.
  j.lines_executed = 1200;
  j.lines_sent = 1240;
  j.sent_hash = 99;
  const std::optional<JobJournal> ahead = decode_journal(encode_journal(j), error);
  ASSERT_TRUE(ahead) << error;
  EXPECT_EQ(ahead->lines_sent, 1240u);
  EXPECT_EQ(ahead->sent_hash, 99u);
  j.lines_sent = 1000;
  EXPECT_FALSE(decode_journal(encode_journal(j), error));
  EXPECT_NE(error.find("lines_sent"), std::string::npos);
  nlohmann::json old = nlohmann::json::parse(encode_journal(*ahead));
  old.erase("lines_sent");
  old.erase("sent_hash");
  const std::optional<JobJournal> before = decode_journal(old.dump(), error);
  ASSERT_TRUE(before) << error;
  EXPECT_EQ(before->lines_sent, 1234u);
  EXPECT_EQ(before->sent_hash, j.lines_hash);
}

TEST(Journal, AtomicWriteReplacesTheWholeFile) {
  testing::ScratchDirectory scratch;
  const auto path = scratch.path() / "journal.json";
  std::string error;
  ASSERT_TRUE(write_file_atomically(path, std::string(10000, 'a'), error)) << error;
  ASSERT_TRUE(write_file_atomically(path, "short", error)) << error;
  std::ifstream in(path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text, "short");
  EXPECT_FALSE(std::filesystem::exists(path.string() + ".tmp"));
  EXPECT_FALSE(write_file_atomically(scratch.path() / "no" / "dir", "x", error));
  EXPECT_FALSE(error.empty());
}

// A job's content hash follows its bytes and its files' names, not their dates; the
// signature (stat only) follows any write.
TEST(JobValidation, HashesFollowTheJobsBytes) {
  testing::ScratchDirectory scratch;
  const auto dir = scratch.path() / "job";
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "1.txt") << "0 0 1 0 0 1\n1 0 1 0 0 1\n";
  std::ofstream(dir / "2.txt") << "0 0 2 0 0 1\n";
  std::string error;
  const std::optional<std::uint64_t> first = job_content_hash(dir, error);
  ASSERT_TRUE(first) << error;
  const std::optional<std::uint64_t> signature = job_signature(dir);
  ASSERT_TRUE(signature);
  EXPECT_EQ(job_content_hash(dir, error), first);
  EXPECT_EQ(job_signature(dir), signature);
  // The same bytes written again: the same content, another signature (a newer date).
  std::filesystem::last_write_time(
      dir / "2.txt", std::filesystem::file_time_type::clock::now() + std::chrono::seconds(5));
  EXPECT_EQ(job_content_hash(dir, error), first);
  EXPECT_NE(job_signature(dir), signature);
  // One byte changed, a file renamed, a file added: each another content.
  std::ofstream(dir / "2.txt") << "0 0 3 0 0 1\n";
  const std::optional<std::uint64_t> changed = job_content_hash(dir, error);
  EXPECT_NE(changed, first);
  std::filesystem::rename(dir / "2.txt", dir / "3.txt");
  EXPECT_NE(job_content_hash(dir, error), changed);
  std::ofstream(dir / "4.txt");
  const std::optional<std::uint64_t> added = job_content_hash(dir, error);
  EXPECT_NE(added, changed);
  // A single file job hashes its bytes; a missing one says why.
  std::ofstream(scratch.path() / "a.gcode") << "G1 X1\n";
  EXPECT_TRUE(job_content_hash(scratch.path() / "a.gcode", error));
  EXPECT_FALSE(job_content_hash(scratch.path() / "none.gcode", error));
  EXPECT_NE(error.find("none.gcode"), std::string::npos) << error;
  EXPECT_FALSE(job_signature(scratch.path() / "none.gcode"));
}

// The records survive a restart (a new store on the same file) and refuse a damaged file.
TEST(JobValidation, StoreKeepsRecordsByContentAndProfile) {
  testing::ScratchDirectory scratch;
  const auto file = scratch.path() / "validated.json";
  ValidationRecord valid;
  valid.job = "dome";
  valid.content_hash = 0xfedcba9876543210ull;
  valid.profile_hash = 7;
  valid.valid = true;
  valid.planned_total_s = 3639.25;
  valid.layers = 1000;
  valid.moves = 1000999;
  ValidationRecord invalid = valid;
  invalid.profile_hash = 8;
  invalid.valid = false;
  invalid.diagnostics = "dome/2.txt:3: outside the soft limits";
  {
    ValidationStore store(file);
    std::string error;
    ASSERT_TRUE(store.load(error)) << error;  // none yet
    ASSERT_TRUE(store.put(valid, error)) << error;
    ASSERT_TRUE(store.put(invalid, error)) << error;
    valid.planned_total_s = 3640.0;  // validated again: replaces, does not add
    ASSERT_TRUE(store.put(valid, error)) << error;
  }
  ValidationStore again(file);
  std::string error;
  ASSERT_TRUE(again.load(error)) << error;
  const std::optional<ValidationRecord> a = again.find(valid.content_hash, 7);
  ASSERT_TRUE(a);
  EXPECT_TRUE(a->valid);
  EXPECT_EQ(a->planned_total_s, 3640.0);
  EXPECT_EQ(a->layers, 1000u);
  const std::optional<ValidationRecord> b = again.find(valid.content_hash, 8);
  ASSERT_TRUE(b);
  EXPECT_FALSE(b->valid);
  EXPECT_EQ(b->diagnostics, invalid.diagnostics);
  EXPECT_FALSE(again.find(valid.content_hash, 9));
  EXPECT_FALSE(again.find(1, 7));
  std::ofstream(file) << "{\"trunnion_validated\": 1, \"records\": [{\"job\": 3}]}";
  ValidationStore damaged(file);
  EXPECT_FALSE(damaged.load(error));
  EXPECT_NE(error.find("validated.json"), std::string::npos) << error;
  EXPECT_FALSE(damaged.find(valid.content_hash, 7));
}

// The validation pass's planned time is the streamed plan's: the same planner, only no G-code.
TEST(JobValidation, ValidatesAJobAndFindsWhatBreaksIt) {
  testing::ScratchDirectory scratch;
  const auto dir = scratch.path() / "job";
  testing::write_waypoint_layers(dir, 60);
  const profile::MachineProfile profile = testing::shipped_profile("bc-table-reference");
  const std::optional<ValidationRecord> ok = validate_job(profile, dir, [] { return false; });
  ASSERT_TRUE(ok);
  EXPECT_TRUE(ok->valid) << ok->diagnostics;
  EXPECT_EQ(ok->layers, 2u);
  EXPECT_GT(ok->moves, 100u);
  EXPECT_GT(ok->planned_total_s, 1.0);
  EXPECT_GE(ok->tool_changes, 1u);
  EXPECT_FALSE(validate_job(profile, dir, [] { return true; }));  // stopped: no record
  std::ofstream(dir / "2.txt", std::ios::app) << "900 0 10 0 0 1\n";
  const std::optional<ValidationRecord> bad = validate_job(profile, dir, [] { return false; });
  ASSERT_TRUE(bad);
  EXPECT_FALSE(bad->valid);
  EXPECT_NE(bad->diagnostics.find("2.txt:61:"), std::string::npos) << bad->diagnostics;
}

TEST(LineQueue, BoundsWhatThePlannerHoldsAhead) {
  LineQueue q(3);
  EXPECT_TRUE(q.push("a"));
  EXPECT_TRUE(q.push("b"));
  EXPECT_TRUE(q.push("c"));
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(q.take(2), (std::vector<std::string>{"a", "b"}));
  EXPECT_TRUE(q.push("d"));
  EXPECT_FALSE(q.drained());
  q.close();
  EXPECT_EQ(q.take(10), (std::vector<std::string>{"c", "d"}));
  EXPECT_TRUE(q.drained());
  EXPECT_FALSE(q.error());
  LineQueue cancelled(1);
  cancelled.cancel();
  EXPECT_FALSE(cancelled.push("x"));
}

}  // namespace
}  // namespace trunnion::host

namespace trunnion::host {
namespace {

std::string numbered(long n, const std::string& command) {
  return drivers::numbered_line(n, command);
}

TEST(VirtualPort, ParsesLinesWithAndWithoutNumbersAndChecksums) {
  const HostLine plain = parse_host_line("  G1 X1 Y2 ; travel\r");
  EXPECT_FALSE(plain.number);
  EXPECT_FALSE(plain.has_checksum);
  EXPECT_EQ(plain.command, "G1 X1 Y2");
  const HostLine n = parse_host_line(numbered(-1, "M110"));
  ASSERT_TRUE(n.number);
  EXPECT_EQ(*n.number, -1);
  EXPECT_TRUE(n.checksum_ok);
  EXPECT_EQ(n.command, "M110");
  EXPECT_FALSE(parse_host_line("N5 G1 X1*0").checksum_ok);
  EXPECT_FALSE(parse_host_line("N G1*1").checksum_ok);
}

TEST(VirtualPort, SpeaksEnoughMarlinForAHost) {
  VirtualMarlin v;
  VirtualBoardState s;
  s.joints[3] = 12.5;
  s.hotend[0] = 204.5;
  s.hotend_target[0] = 205.0;
  EXPECT_EQ(v.receive(numbered(-1, "M110"), s).lines, (std::vector<std::string>{"ok"}));
  EXPECT_EQ(v.last_line(), -1);
  const VirtualReply g = v.receive(numbered(0, "G28"), s);
  EXPECT_TRUE(g.lines.empty());  // its ok comes when the daemon has it done
  EXPECT_EQ(g.forward, "G28");
  // A wrong number or checksum asks for the expected line again.
  const VirtualReply skipped = v.receive(numbered(2, "G1 X1"), s);
  EXPECT_FALSE(skipped.forward);
  ASSERT_EQ(skipped.lines.size(), 3u);
  EXPECT_EQ(skipped.lines[1], "Resend: 1");
  EXPECT_EQ(v.receive("N1 G1 X1*99", s).lines[1], "Resend: 1");
  EXPECT_EQ(v.receive("N1 G1 X1", s).lines[0], "Error:No Checksum with line number, Last Line: 0");
  EXPECT_EQ(v.receive(numbered(1, "G1 X1"), s).forward, "G1 X1");
  const VirtualReply temps = v.receive("M105", s);
  ASSERT_EQ(temps.lines.size(), 1u);
  EXPECT_EQ(temps.lines[0].rfind("ok T:204.50 /205.00 B:", 0), 0u) << temps.lines[0];
  const VirtualReply where = v.receive(numbered(2, "M114"), s);
  ASSERT_EQ(where.lines.size(), 2u);
  EXPECT_EQ(where.lines[0], "X:0.000 Y:0.000 Z:0.000 E:0.00000 B:12.5000 C:0.0000");
  EXPECT_NE(v.receive("M115", s).lines[0].find("FIRMWARE_NAME:trunnion"), std::string::npos);
  EXPECT_TRUE(v.receive("M112", s).emergency_stop);
}

}  // namespace
}  // namespace trunnion::host
