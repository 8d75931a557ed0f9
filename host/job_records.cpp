#include "host/job_records.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <boost/asio/post.hpp>
#include <chrono>
#include <cstdlib>
#include <system_error>

#include "host/api.hpp"
#include "io/text_file.hpp"

namespace trunnion::host {

namespace {

double steady_wall_seconds() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

}  // namespace

JobRecords::JobRecords(boost::asio::io_context& io, const profile::MachineProfile& profile,
                       std::uint64_t profile_hash, JobRecordsSettings settings, std::ostream& log)
    : io_(io),
      profile_(profile),
      profile_hash_(profile_hash),
      settings_(std::move(settings)),
      log_(log) {
  if (!settings_.wall_seconds) settings_.wall_seconds = steady_wall_seconds;
}

JobRecords::~JobRecords() {
  validator_.reset();
  if (sent_fd_ >= 0) ::close(sent_fd_);
}

// ---- the journal ------------------------------------------------------------------------------
std::filesystem::path JobRecords::journal_path() const {
  return settings_.state_dir / "journal.json";
}

bool JobRecords::journal_due() const {
  return settings_.wall_seconds() - last_journal_wall_ >= settings_.journal_interval_s;
}

void JobRecords::write_journal(const JobJournal& j, bool sync) {
  if (sync) last_journal_wall_ = settings_.wall_seconds();
  std::string error;
  if (!write_file_atomically(journal_path(), encode_journal(j), error, sync)) {
    log_ << "serve: journal: " << error << std::endl;
  }
}

void JobRecords::remove_journal() {
  std::error_code ec;
  std::filesystem::remove(journal_path(), ec);
  if (sent_fd_ >= 0) ::close(sent_fd_);
  sent_fd_ = -1;
  std::filesystem::remove(sent_path(), ec);
}

std::optional<JobJournal> JobRecords::load_journal() {
  std::string text;
  if (!read_text_file(journal_path(), text)) return std::nullopt;
  std::string error;
  std::optional<JobJournal> j = decode_journal(text, error);
  if (!j) {
    log_ << "serve: " << journal_path().string() << ": not used: " << error << std::endl;
    return std::nullopt;
  }
  if (j->profile_hash != profile_hash_) {
    log_ << "serve: " << journal_path().string() << ": written for another profile; not resumed"
         << std::endl;
    return std::nullopt;
  }
  // The write-ahead record is newer than the journal's own copy when the job got further.
  if (const auto sent = read_sent_bound(); sent && sent->first > j->lines_sent) {
    j->lines_sent = sent->first;
    j->sent_hash = sent->second;
  }
  log_ << fmt::format(
              "serve: found the journal of {}: {} lines acknowledged (layer {}); `trunnion "
              "resume` continues after line {}",
              j->job, j->lines_acknowledged, j->layer + 1, j->lines_acknowledged)
       << std::endl;
  return j;
}

// In a file of its own, one fixed-size record rewritten in place by a single pwrite (a
// process crash cannot tear it; a checksum catches anything else): a syscall per line, where
// rewriting journal.json per line cost the loop 80 % of its lines.
std::filesystem::path JobRecords::sent_path() const {
  return settings_.state_dir / "journal.sent";
}

void JobRecords::write_sent_bound(std::uint64_t lines_sent, std::uint64_t hash) {
  if (sent_fd_ < 0) {
    sent_fd_ = ::open(sent_path().c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0640);
    if (sent_fd_ < 0) return;
  }
  const std::string fields = fmt::format("{:020} {:020}", lines_sent, hash);
  const std::string record = fmt::format("{} {:016x}\n", fields, fnv1a(fields));
  if (::pwrite(sent_fd_, record.data(), record.size(), 0) != static_cast<ssize_t>(record.size())) {
    ::close(sent_fd_);
    sent_fd_ = -1;
  }
}

// The record, when it is whole: (lines sent, their hash).
std::optional<std::pair<std::uint64_t, std::uint64_t>> JobRecords::read_sent_bound() const {
  std::string text;
  if (!read_text_file(sent_path(), text) || text.size() < 59) return std::nullopt;
  const std::string fields = text.substr(0, 41);
  if (fmt::format("{:016x}", fnv1a(fields)) != text.substr(42, 16)) return std::nullopt;
  return std::pair{std::strtoull(fields.c_str(), nullptr, 10),
                   std::strtoull(fields.c_str() + 21, nullptr, 10)};
}

void JobRecords::forget_sent_bound() {
  if (sent_fd_ >= 0) ::close(sent_fd_);
  sent_fd_ = -1;
  std::error_code ignored;
  std::filesystem::remove(sent_path(), ignored);
}

// ---- validated jobs ---------------------------------------------------------------------------
nlohmann::json JobRecords::validation_json(const JobValidator::JobState& v) {
  nlohmann::json out = {{"validation", v.state}};
  if (v.content_hash) out["content_hash"] = fmt::format("{:016x}", *v.content_hash);
  if (v.record) {
    out["valid"] = v.record->valid;
    if (v.record->valid) {
      out["planned_total_s"] = v.record->planned_total_s;
      out["layers"] = v.record->layers;
      out["moves"] = v.record->moves;
      out["tool_changes"] = v.record->tool_changes;
    } else {
      out["diagnostics"] = v.record->diagnostics;
    }
    out["validation_s"] = v.record->validation_s;
  }
  return out;
}

void JobRecords::start_validator() {
  store_ = std::make_unique<ValidationStore>(settings_.state_dir / "validated.json");
  std::string error;
  if (!store_->load(error)) log_ << "serve: " << error << "; starting a new one" << std::endl;
  validator_ = std::make_unique<JobValidator>(
      profile_, profile_hash_, *store_, [this](const std::string& name) {
        boost::asio::post(io_, [this, name] { on_validated(name); });
      });
}

void JobRecords::stop_validator() {
  validator_.reset();
}

JobValidator::JobState JobRecords::state_of(const std::string& name,
                                            const std::filesystem::path& path) const {
  return validator_->state_of(name, path);
}

void JobRecords::request(const std::string& name, const std::filesystem::path& path) {
  validator_->request(name, path);
}

void JobRecords::when_validated(const std::string& name, const std::filesystem::path& path,
                                std::function<void(const ValidationRecord*)> answer) {
  const JobValidator::JobState now = validator_->state_of(name, path);
  if (now.record) {
    answer(&*now.record);
    return;
  }
  waiters_[name].push_back(std::move(answer));
  validator_->request(name, path);
}

void JobRecords::on_validated(const std::string& name) {
  if (!validator_) return;
  const std::filesystem::path path = settings_.jobs_dir / name;
  const JobValidator::JobState v = validator_->state_of(name, path);
  if (v.record && v.record->valid) {
    log_ << fmt::format(
                "serve: validated {}: plans, {:.1f} s planned, {} layers ({:.2f} s to check)", name,
                v.record->planned_total_s, v.record->layers, v.record->validation_s)
         << std::endl;
  } else if (v.record) {
    log_ << "serve: validated " << name << ": does not plan: " << v.record->diagnostics
         << std::endl;
  }
  const auto waiting = waiters_.find(name);
  if (waiting == waiters_.end() || v.state == "queued" || v.state == "validating") {
    return;  // asked again meanwhile: the waiters hear after that one
  }
  auto waiters = std::move(waiting->second);
  waiters_.erase(waiting);
  for (const auto& w : waiters) w(v.record ? &*v.record : nullptr);
}

JobRecords::Lookup JobRecords::validation_of(const std::filesystem::path& path) {
  Lookup l;
  if (!validator_) return l;
  l.content_hash = validator_->content_hash(path, l.error);
  if (l.content_hash) l.record = store_->find(*l.content_hash, profile_hash_);
  return l;
}

bool JobRecords::keep(const ValidationRecord& record, std::string& error) {
  return store_->put(record, error);
}

void JobRecords::scan_jobs() {
  if (!validator_ || settings_.job_scan_s <= 0) return;
  if (settings_.wall_seconds() - last_scan_wall_ < settings_.job_scan_s) return;
  last_scan_wall_ = settings_.wall_seconds();
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(settings_.jobs_dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (job_leaves_jobs_dir(settings_.jobs_dir, entry.path())) continue;
    if (validator_->state_of(name, entry.path()).state == "unvalidated") {
      validator_->request(name, entry.path());
    }
  }
}

}  // namespace trunnion::host
