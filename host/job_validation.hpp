// Jobs validated before print.start (docs/operator.md, "Validated jobs"): the planner runs over
// the whole job into a sink that only sums the planned time, no G-code written, and the result
// (valid, planned time, layers, or the diagnostics) is kept keyed by the job's content hash and
// the profile's hash, persisted under the state directory. A job whose record says valid then
// streams at once; one whose record says invalid is refused with its diagnostics.
#pragma once

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>

#include "machine_profiles/profile.hpp"
#include "planner/plan.hpp"

namespace trunnion::host {

// The job's bytes, hashed with FNV-1a's step over 8-byte words (8 times fewer multiplications
// than the byte-wise fnv1a: about 0.1 s for a 60 MB job). A directory hashes each regular file
// under it in name order, its relative path and its bytes. Nullopt, with `error`, when a file
// cannot be read.
std::optional<std::uint64_t> job_content_hash(const std::filesystem::path& job, std::string& error);

// Cheap to compute (a stat per file, no reading): changes whenever a file of the job is
// written, added, removed or renamed. A content hash computed for one signature stays valid
// while the signature does.
std::optional<std::uint64_t> job_signature(const std::filesystem::path& job);

// Heating time, first order (the profile has no heater model): T(t) approaches the target
// with time constant `tau_s` and counts as reached within `window_c` (Marlin's TEMP_WINDOW),
// so from `from_c` it takes tau ln(gap / window). 15 s is what the simulated board uses and
// about a 40 W hotend's; nothing is known better until the board's reports say.
struct HeaterModel {
  double tau_s = 15.0;
  double window_c = 1.0;
  double ambient_c = 25.0;
  double seconds(double from_c, double to_c) const;
};

// Between the trajectory timing and nothing: the planned time, the moves and tool changes,
// and the heating the tool changes' M109s will wait for after the first (from ambient at a
// tool's first use, from its standby temperature after).
class PlannedTimeSink final : public planner::MoveSink {
 public:
  explicit PlannedTimeSink(const profile::MachineProfile& profile) : profile_(profile) {}
  void layer_started(const planner::Layer&) override {}
  void move(const planner::Move& move) override;
  double time_s() const { return time_s_; }
  std::uint64_t moves() const { return moves_; }
  std::uint64_t tool_changes() const { return tool_changes_; }
  double later_heating_s() const { return later_heating_s_; }
  double first_target_c() const { return first_target_c_; }

 private:
  const profile::MachineProfile& profile_;
  double time_s_ = 0.0;
  std::uint64_t moves_ = 0;
  std::uint64_t tool_changes_ = 0;
  double later_heating_s_ = 0.0;
  double first_target_c_ = 0.0;
  std::array<bool, 2> used_{};
};

struct ValidationRecord {
  std::string job;  // the job's name in the jobs directory, for the operator
  std::uint64_t content_hash = 0;
  std::uint64_t profile_hash = 0;
  bool valid = false;
  double planned_total_s = 0.0;
  std::uint64_t layers = 0;
  std::uint64_t moves = 0;
  std::uint64_t tool_changes = 0;
  double first_target_c = 0.0;   // the first M109's target, heated from wherever it stands
  double later_heating_s = 0.0;  // HeaterModel estimate of the M109s after the first
  std::string diagnostics;       // `file:line: ...` lines when invalid, no trailing newline
  double validation_s = 0.0;     // wall time the validation took
};

// The whole job through the planner into a PlannedTimeSink. Nullopt when `stop` said so
// between layers; otherwise a record (valid or not). The hashes are left to the caller.
std::optional<ValidationRecord> validate_job(const profile::MachineProfile& profile,
                                             const std::filesystem::path& job,
                                             const std::function<bool()>& stop);

// The records, by (content hash, profile hash), in one JSON file written atomically. The
// newest 256 are kept. Thread-safe.
class ValidationStore {
 public:
  explicit ValidationStore(std::filesystem::path file) : file_(std::move(file)) {}
  // Reads the file; false, with `error`, when it exists and is not a store (it is then
  // ignored and rewritten at the next put).
  bool load(std::string& error);
  std::optional<ValidationRecord> find(std::uint64_t content_hash,
                                       std::uint64_t profile_hash) const;
  // Keeps `record` and rewrites the file; false, with `error`, when writing failed (the
  // record is still kept in memory).
  bool put(const ValidationRecord& record, std::string& error);
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
  mutable std::mutex mutex_;
  std::deque<ValidationRecord> records_;  // oldest first
};

std::string encode_validation_records(const std::deque<ValidationRecord>& records);
std::optional<std::deque<ValidationRecord>> decode_validation_records(std::string_view text,
                                                                      std::string& error);

// The background validator: one thread that hashes and validates the jobs it is asked to,
// one at a time, and records the results in the store.
class JobValidator {
 public:
  // `done(name)` is called on the validator's thread after each job's record was stored.
  JobValidator(const profile::MachineProfile& profile, std::uint64_t profile_hash,
               ValidationStore& store, std::function<void(const std::string& name)> done);
  ~JobValidator();
  JobValidator(const JobValidator&) = delete;
  JobValidator& operator=(const JobValidator&) = delete;

  // Queues a job unless it is queued or being validated already.
  void request(const std::string& name, const std::filesystem::path& path);

  struct JobState {
    std::string state;  // "valid", "invalid", "queued", "validating", "unvalidated", "unreadable"
    std::optional<ValidationRecord> record;
    std::optional<std::uint64_t> content_hash;
  };
  // From the hash known for the job's current signature: never reads the job's bytes.
  JobState state_of(const std::string& name, const std::filesystem::path& path) const;
  // The content hash for the job as it is now: from the cache while the signature holds,
  // else read and hashed (and cached). Nullopt with `error` when it cannot be read.
  std::optional<std::uint64_t> content_hash(const std::filesystem::path& path, std::string& error);

 private:
  void run();

  const profile::MachineProfile& profile_;
  std::uint64_t profile_hash_;
  ValidationStore& store_;
  std::function<void(const std::string&)> done_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::pair<std::string, std::filesystem::path>> queue_;
  std::set<std::string> pending_;  // queued or validating, by name
  std::string validating_;
  struct Known {
    std::uint64_t signature = 0;
    std::uint64_t content_hash = 0;
  };
  std::map<std::string, Known> hashes_;  // by path
  std::atomic<bool> stopping_{false};
  std::thread thread_;
};

}  // namespace trunnion::host
