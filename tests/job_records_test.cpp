// The daemon's job records on a scratch state directory, on a clock the test moves: the
// journal and its write-ahead bound, and the validated jobs of the jobs directory.
#include "host/job_records.hpp"

#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <chrono>
#include <fstream>
#include <sstream>

#include "job_test_support.hpp"
#include "shipped_profile.hpp"

namespace trunnion::host {
namespace {

class JobRecordsTest : public ::testing::Test {
 protected:
  JobRecordsTest() {
    std::filesystem::create_directories(scratch.path() / "state");
    std::filesystem::create_directories(scratch.path() / "jobs");
  }

  std::unique_ptr<JobRecords> make(std::uint64_t profile_hash = 42) {
    JobRecordsSettings settings;
    settings.state_dir = scratch.path() / "state";
    settings.jobs_dir = scratch.path() / "jobs";
    settings.journal_interval_s = 0.5;
    settings.job_scan_s = 2.0;
    settings.wall_seconds = [this] { return clock_s; };
    return std::make_unique<JobRecords>(io, profile, profile_hash, settings, log);
  }

  // A job of two short layers that plans on the reference profile.
  std::filesystem::path write_job(const std::string& name) {
    const auto dir = scratch.path() / "jobs" / name;
    std::filesystem::create_directories(dir);
    for (int layer = 1; layer <= 2; ++layer) {
      std::ifstream in(std::string(TRUNNION_SOURCE_DIR) + "/examples/model_1/waypoint/" +
                       std::to_string(layer) + ".txt");
      std::ofstream out(dir / (std::to_string(layer) + ".txt"));
      std::string line;
      for (int i = 0; i < 20 && std::getline(in, line); ++i) out << line << '\n';
    }
    return dir;
  }

  // Runs the loop until `done` (the validator thread posts its results to it); 60 s is a
  // failure.
  void run_until(const std::function<bool()>& done) {
    bool late = false;
    boost::asio::steady_timer deadline(io, std::chrono::seconds(60));
    deadline.async_wait([&](const boost::system::error_code& ec) {
      if (!ec) late = true;  // a cancelled wait runs later, after this frame
    });
    while (!done() && !late) io.run_one();
    deadline.cancel();
    EXPECT_TRUE(done()) << "not within 60 s";
  }

  static JobJournal journal() {
    JobJournal j;
    j.job = "/jobs/part";
    j.profile_hash = 42;
    j.lines_acknowledged = 120;
    j.lines_sent = 120;
    j.lines_hash = fnv1a("G1 X1\n");
    j.sent_hash = j.lines_hash;
    j.position = {1, 2, 3, 0.5, 0.25};
    j.state = "printing";
    j.layer = 3;
    return j;
  }

  testing::ScratchDirectory scratch;
  profile::MachineProfile profile = testing::shipped_profile("bc-table-reference");
  boost::asio::io_context io;
  std::ostringstream log;
  double clock_s = 100.0;
};

TEST_F(JobRecordsTest, JournalRoundTripsAndIsDueAfterItsInterval) {
  auto records = make();
  EXPECT_FALSE(records->load_journal());
  EXPECT_TRUE(records->journal_due());
  records->write_journal(journal());
  EXPECT_FALSE(records->journal_due());
  clock_s += 0.4;
  EXPECT_FALSE(records->journal_due());
  clock_s += 0.1;
  EXPECT_TRUE(records->journal_due());
  const std::optional<JobJournal> back = records->load_journal();
  ASSERT_TRUE(back);
  EXPECT_EQ(back->job, "/jobs/part");
  EXPECT_EQ(back->lines_acknowledged, 120u);
  EXPECT_EQ(back->lines_sent, 120u);
  EXPECT_EQ(back->position[3], 0.5);
  EXPECT_NE(log.str().find("found the journal of /jobs/part: 120 lines acknowledged (layer 4)"),
            std::string::npos)
      << log.str();
}

TEST_F(JobRecordsTest, WriteAheadBoundRaisesWhatTheJournalSaysWasSent) {
  auto records = make();
  records->write_journal(journal());
  records->write_sent_bound(150, 777);
  std::optional<JobJournal> back = records->load_journal();
  ASSERT_TRUE(back);
  EXPECT_EQ(back->lines_sent, 150u);
  EXPECT_EQ(back->sent_hash, 777u);
  EXPECT_EQ(back->lines_acknowledged, 120u);
  // A bound below the journal's own says nothing new.
  records->write_sent_bound(100, 5);
  back = records->load_journal();
  EXPECT_EQ(back->lines_sent, 120u);
  // A damaged record is not used.
  records->write_sent_bound(150, 777);
  std::fstream(scratch.path() / "state" / "journal.sent", std::ios::in | std::ios::out) << "9";
  back = records->load_journal();
  EXPECT_EQ(back->lines_sent, 120u);
  // A new job's start forgets another job's bound.
  records->write_sent_bound(150, 777);
  records->forget_sent_bound();
  EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.sent"));
  EXPECT_EQ(records->load_journal()->lines_sent, 120u);
}

TEST_F(JobRecordsTest, RemovedJournalAndAnotherProfilesAreNotResumed) {
  make()->write_journal(journal());
  auto other = make(/*profile_hash=*/43);
  EXPECT_FALSE(other->load_journal());
  EXPECT_NE(log.str().find("written for another profile; not resumed"), std::string::npos);
  auto records = make();
  records->write_sent_bound(150, 777);
  records->remove_journal();
  EXPECT_FALSE(std::filesystem::exists(records->journal_path()));
  EXPECT_FALSE(std::filesystem::exists(scratch.path() / "state" / "journal.sent"));
  EXPECT_FALSE(records->load_journal());
  std::ofstream(records->journal_path()) << "{ not a journal";
  EXPECT_FALSE(records->load_journal());
  EXPECT_NE(log.str().find("journal.json: not used:"), std::string::npos) << log.str();
}

TEST_F(JobRecordsTest, ValidatesAJobOnceAndAnswersItsWaiters) {
  auto records = make();
  records->start_validator();
  const auto path = write_job("part");
  EXPECT_EQ(records->state_of("part", path).state, "unvalidated");
  EXPECT_FALSE(records->validation_of(path).record);
  std::vector<bool> answers;
  const auto waiter = [&](const ValidationRecord* r) { answers.push_back(r && r->valid); };
  records->when_validated("part", path, waiter);
  records->when_validated("part", path, waiter);
  run_until([&] { return answers.size() == 2; });
  EXPECT_EQ(answers, (std::vector<bool>{true, true}));
  const JobValidator::JobState v = records->state_of("part", path);
  EXPECT_EQ(v.state, "valid");
  const nlohmann::json listed = JobRecords::validation_json(v);
  EXPECT_EQ(listed["validation"], "valid");
  EXPECT_EQ(listed["layers"], 2);
  const JobRecords::Lookup lookup = records->validation_of(path);
  ASSERT_TRUE(lookup.record);
  EXPECT_TRUE(lookup.record->valid);
  // Known now: answered at once, without the loop.
  records->when_validated("part", path, waiter);
  EXPECT_EQ(answers.size(), 3u);
  EXPECT_NE(log.str().find("serve: validated part: plans"), std::string::npos) << log.str();
  // What the validator recorded is in validated.json for the next daemon.
  records.reset();
  auto next = make();
  next->start_validator();
  EXPECT_TRUE(next->validation_of(path).record);
}

TEST_F(JobRecordsTest, ScansTheJobsDirectoryAtItsInterval) {
  auto records = make();
  records->start_validator();
  const auto first = write_job("first");
  write_job(".hidden");
  records->scan_jobs();
  EXPECT_NE(records->state_of("first", first).state, "unvalidated");
  EXPECT_EQ(records->state_of(".hidden", scratch.path() / "jobs" / ".hidden").state, "unvalidated");
  const auto second = write_job("second");
  clock_s += 1.0;
  records->scan_jobs();  // not yet: every 2 s
  EXPECT_EQ(records->state_of("second", second).state, "unvalidated");
  clock_s += 1.0;
  records->scan_jobs();
  EXPECT_NE(records->state_of("second", second).state, "unvalidated");
  run_until([&] {
    return records->state_of("first", first).state == "valid" &&
           records->state_of("second", second).state == "valid";
  });
}

}  // namespace
}  // namespace trunnion::host
