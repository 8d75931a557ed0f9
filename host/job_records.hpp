// The daemon's records of jobs in its state directory: the journal of the job printing
// (journal.json, and journal.sent, the write-ahead bound of the lines that may have reached
// the board; docs/operator.md), and the validated jobs (validated.json, filled by the
// validator thread from the jobs directory; "Validated jobs" there).
#pragma once

#include <boost/asio/io_context.hpp>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "host/job_validation.hpp"
#include "host/journal.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::host {

struct JobRecordsSettings {
  std::filesystem::path state_dir;
  std::filesystem::path jobs_dir;
  double journal_interval_s = 0.5;  // the journal is due again after this
  double job_scan_s = 2.0;          // the jobs directory is looked at this often; 0: never
  // Wall seconds (steady): the journal's and the scan's intervals are measured on it.
  std::function<double()> wall_seconds;
};

class JobRecords {
 public:
  // `profile` must outlive the records. Validation results reach the waiters through `io`.
  JobRecords(boost::asio::io_context& io, const profile::MachineProfile& profile,
             std::uint64_t profile_hash, JobRecordsSettings settings, std::ostream& log);
  ~JobRecords();
  JobRecords(const JobRecords&) = delete;
  JobRecords& operator=(const JobRecords&) = delete;

  // ---- the journal
  std::filesystem::path journal_path() const;
  // The interval since the last synced write has passed.
  bool journal_due() const;
  // Writes `journal` atomically (synced unless `sync` is false); an error is logged.
  void write_journal(const JobJournal& journal, bool sync = true);
  // The journal found in the state directory, when it is whole and for this profile (else
  // logged and nullopt), with the write-ahead bound when that is further.
  std::optional<JobJournal> load_journal();
  // The journal and its write-ahead bound, once the job is done or cancelled.
  void remove_journal();
  // The write-ahead bound: `lines_sent` job commands may have reached the board, `hash` of
  // them. One fixed-size record rewritten in place by a single pwrite.
  void write_sent_bound(std::uint64_t lines_sent, std::uint64_t hash);
  // A new job starts: a bound left by another job's crash is not its.
  void forget_sent_bound();

  // ---- validated jobs
  // Loads validated.json and starts the validator thread.
  void start_validator();
  // Stops the validator thread (waits at most for the layer being validated).
  void stop_validator();
  JobValidator::JobState state_of(const std::string& name, const std::filesystem::path& path) const;
  void request(const std::string& name, const std::filesystem::path& path);
  // Validates the job unless it is known; `answer` hears (on the loop) once its record for
  // what it holds now is known, at once when it is.
  void when_validated(const std::string& name, const std::filesystem::path& path,
                      std::function<void(const ValidationRecord*)> answer);
  // The job's record, by the hash of what the job holds now.
  struct Lookup {
    std::optional<std::uint64_t> content_hash;
    std::optional<ValidationRecord> record;
    std::string error;
  };
  Lookup validation_of(const std::filesystem::path& path);
  // Keeps the record a job's start validated; false with `error` when it was not written.
  // Thread-safe.
  bool keep(const ValidationRecord& record, std::string& error);
  // Every settings.job_scan_s: a job added to or changed in the jobs directory is validated.
  void scan_jobs();
  // A job's validation for the API (docs/api.md, job.list).
  static nlohmann::json validation_json(const JobValidator::JobState& v);

 private:
  std::filesystem::path sent_path() const;
  std::optional<std::pair<std::uint64_t, std::uint64_t>> read_sent_bound() const;
  void on_validated(const std::string& name);

  boost::asio::io_context& io_;
  const profile::MachineProfile& profile_;
  std::uint64_t profile_hash_;
  JobRecordsSettings settings_;
  std::ostream& log_;
  double last_journal_wall_ = 0.0;
  double last_scan_wall_ = -1e9;
  int sent_fd_ = -1;
  std::unique_ptr<ValidationStore> store_;
  std::unique_ptr<JobValidator> validator_;
  // Requests waiting for their job's validation, by job name.
  std::map<std::string, std::vector<std::function<void(const ValidationRecord*)>>> waiters_;
};

}  // namespace trunnion::host
