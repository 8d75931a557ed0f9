#include "host/job_validation.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "host/journal.hpp"
#include "host/plan_command.hpp"
#include "host/text_escape.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"
#include "planner/timing.hpp"

namespace trunnion::host {

namespace fs = std::filesystem;

namespace {

constexpr std::uint64_t kFnvPrime = 1099511628211ull;

// FNV-1a's xor-multiply over 8-byte words, the tail byte by byte.
std::uint64_t hash_words(const char* data, std::size_t size, std::uint64_t h) {
  std::size_t i = 0;
  for (; i + 8 <= size; i += 8) {
    std::uint64_t word;
    std::memcpy(&word, data + i, 8);
    h ^= word;
    h *= kFnvPrime;
  }
  for (; i < size; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= kFnvPrime;
  }
  return h;
}

bool hash_file(const fs::path& path, std::uint64_t& h, std::string& error) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    error = path.string() + ": " + std::strerror(errno);
    return false;
  }
  std::vector<char> buffer(1 << 20);
  std::uint64_t size = 0;
  for (;;) {
    const ssize_t n = ::read(fd, buffer.data(), buffer.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      error = path.string() + ": " + std::strerror(errno);
      ::close(fd);
      return false;
    }
    if (n == 0) break;
    h = hash_words(buffer.data(), static_cast<std::size_t>(n), h);
    size += static_cast<std::uint64_t>(n);
  }
  ::close(fd);
  // The length too, so that a read that splits words differently cannot collide by accident.
  h = hash_words(reinterpret_cast<const char*>(&size), sizeof size, h);
  return true;
}

// The regular files under `dir`, relative, in name order.
std::vector<fs::path> files_under(const fs::path& dir, std::error_code& ec) {
  std::vector<fs::path> files;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it->is_regular_file(ec)) files.push_back(fs::relative(it->path(), dir, ec));
  }
  std::sort(files.begin(), files.end());
  return files;
}

double wall_now() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

}  // namespace

std::optional<std::uint64_t> job_content_hash(const fs::path& job, std::string& error) {
  std::uint64_t h = fnv1a("");
  std::error_code ec;
  if (!fs::is_directory(job, ec)) {
    if (!hash_file(job, h, error)) return std::nullopt;
    return h;
  }
  const std::vector<fs::path> files = files_under(job, ec);
  if (ec) {
    error = job.string() + ": " + ec.message();
    return std::nullopt;
  }
  for (const fs::path& file : files) {
    const std::string name = file.generic_string();
    h = fnv1a(std::string_view(name.c_str(), name.size() + 1), h);  // with its '\0'
    if (!hash_file(job / file, h, error)) return std::nullopt;
  }
  return h;
}

std::optional<std::uint64_t> job_signature(const fs::path& job) {
  std::error_code ec;
  const auto stamp = [&](const fs::path& file, std::uint64_t h) -> std::optional<std::uint64_t> {
    const std::uintmax_t size = fs::file_size(file, ec);
    if (ec) return std::nullopt;
    const auto written = fs::last_write_time(file, ec).time_since_epoch().count();
    if (ec) return std::nullopt;
    const std::uint64_t words[2] = {static_cast<std::uint64_t>(size),
                                    static_cast<std::uint64_t>(written)};
    return hash_words(reinterpret_cast<const char*>(words), sizeof words, h);
  };
  std::uint64_t h = fnv1a("");
  if (!fs::is_directory(job, ec)) return ec ? std::nullopt : stamp(job, h);
  const std::vector<fs::path> files = files_under(job, ec);
  if (ec) return std::nullopt;
  for (const fs::path& file : files) {
    const std::string name = file.generic_string();
    h = fnv1a(std::string_view(name.c_str(), name.size() + 1), h);
    const std::optional<std::uint64_t> next = stamp(job / file, h);
    if (!next) return std::nullopt;
    h = *next;
  }
  return h;
}

double HeaterModel::seconds(double from_c, double to_c) const {
  const double gap = to_c - from_c;
  if (gap <= window_c) return 0.0;
  return tau_s * std::log(gap / window_c);
}

void PlannedTimeSink::move(const planner::Move& move) {
  time_s_ += move.duration_s;
  ++moves_;
  if (move.kind != planner::MoveKind::tool_change) return;
  ++tool_changes_;
  const bool support = move.tool == planner::Tool::support && profile_.support_extruder;
  const profile::Extruder& e = support ? *profile_.support_extruder : profile_.model_extruder;
  const std::size_t k = support ? 1 : 0;
  if (tool_changes_ == 1) {
    first_target_c_ = e.temperature_c;
  } else {
    const HeaterModel heater;
    later_heating_s_ += heater.seconds(
        used_[k] ? std::max(e.standby_temperature_c, heater.ambient_c) : heater.ambient_c,
        e.temperature_c);
  }
  used_[k] = true;
}

std::optional<ValidationRecord> validate_job(const profile::MachineProfile& profile,
                                             const fs::path& job_path,
                                             const std::function<bool()>& stop) {
  const double started = wall_now();
  ValidationRecord record;
  record.job = job_path.filename().string();
  std::vector<Diagnostic> errors;
  const auto invalid = [&] {
    std::string text = format_diagnostics(errors);
    while (!text.empty() && text.back() == '\n') text.pop_back();
    record.valid = false;
    record.diagnostics = text;
    record.validation_s = wall_now() - started;
    return record;
  };
  PlanRequest request;
  request.job = job_path;
  std::unique_ptr<planner::JobSource> job = open_job(profile, request, errors);
  if (!job) return invalid();
  record.layers = job->layer_count();
  PlannedTimeSink sink(profile);
  planner::TrajectoryTiming timing(profile, sink);
  planner::Planner planner(profile, timing);
  planner::Layer layer;
  for (std::size_t i = 0; i < job->layer_count(); ++i) {
    if (stop()) return std::nullopt;
    if (!job->next(layer, errors) || !planner.plan_layer(layer, errors)) return invalid();
  }
  if (stop()) return std::nullopt;
  planner.finish();
  timing.finish();
  record.valid = true;
  record.planned_total_s = sink.time_s();
  record.moves = sink.moves();
  record.tool_changes = sink.tool_changes();
  record.first_target_c = sink.first_target_c();
  record.later_heating_s = sink.later_heating_s();
  record.validation_s = wall_now() - started;
  return record;
}

// ---- the store --------------------------------------------------------------------------------

std::string encode_validation_records(const std::deque<ValidationRecord>& records) {
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (const ValidationRecord& r : records) {
    list.push_back({{"job", r.job},
                    {"content_hash", r.content_hash},
                    {"profile_hash", r.profile_hash},
                    {"valid", r.valid},
                    {"planned_total_s", r.planned_total_s},
                    {"layers", r.layers},
                    {"moves", r.moves},
                    {"tool_changes", r.tool_changes},
                    {"first_target_c", r.first_target_c},
                    {"later_heating_s", r.later_heating_s},
                    {"diagnostics", r.diagnostics},
                    {"validation_s", r.validation_s}});
  }
  const nlohmann::ordered_json out = {{"trunnion_validated", 1}, {"records", list}};
  return dump_json(out, 1) + "\n";
}

std::optional<std::deque<ValidationRecord>> decode_validation_records(std::string_view text,
                                                                      std::string& error) {
  const std::optional<nlohmann::json> parsed = parse_state_file(text, "trunnion_validated", error);
  if (!parsed) return std::nullopt;
  const nlohmann::json& in = *parsed;
  std::deque<ValidationRecord> records;
  try {
    for (const nlohmann::json& r : in.at("records")) {
      ValidationRecord v;
      v.job = r.at("job").get<std::string>();
      v.content_hash = r.at("content_hash").get<std::uint64_t>();
      v.profile_hash = r.at("profile_hash").get<std::uint64_t>();
      v.valid = r.at("valid").get<bool>();
      v.planned_total_s = r.at("planned_total_s").get<double>();
      v.layers = r.at("layers").get<std::uint64_t>();
      v.moves = r.at("moves").get<std::uint64_t>();
      v.tool_changes = r.at("tool_changes").get<std::uint64_t>();
      v.first_target_c = r.value("first_target_c", 0.0);
      v.later_heating_s = r.value("later_heating_s", 0.0);
      v.diagnostics = r.at("diagnostics").get<std::string>();
      v.validation_s = r.at("validation_s").get<double>();
      records.push_back(std::move(v));
    }
  } catch (const nlohmann::json::exception& e) {
    error = std::string("a record's field is missing or of the wrong type: ") + e.what();
    return std::nullopt;
  }
  return records;
}

bool ValidationStore::load(std::string& error) {
  std::string text;
  if (!read_text_file(file_, text)) return true;  // none yet
  std::optional<std::deque<ValidationRecord>> records = decode_validation_records(text, error);
  if (!records) {
    error = file_.string() + ": " + error;
    return false;
  }
  const std::lock_guard lock(mutex_);
  records_ = std::move(*records);
  return true;
}

std::optional<ValidationRecord> ValidationStore::find(std::uint64_t content_hash,
                                                      std::uint64_t profile_hash) const {
  const std::lock_guard lock(mutex_);
  for (auto it = records_.rbegin(); it != records_.rend(); ++it) {
    if (it->content_hash == content_hash && it->profile_hash == profile_hash) return *it;
  }
  return std::nullopt;
}

bool ValidationStore::put(const ValidationRecord& record, std::string& error) {
  std::string text;
  {
    const std::lock_guard lock(mutex_);
    std::erase_if(records_, [&](const ValidationRecord& r) {
      return r.content_hash == record.content_hash && r.profile_hash == record.profile_hash;
    });
    records_.push_back(record);
    while (records_.size() > 256) records_.pop_front();
    text = encode_validation_records(records_);
  }
  return write_file_atomically(file_, text, error);
}

// ---- the background validator -----------------------------------------------------------------

JobValidator::JobValidator(const profile::MachineProfile& profile, std::uint64_t profile_hash,
                           ValidationStore& store, std::function<void(const std::string&)> done)
    : profile_(profile), profile_hash_(profile_hash), store_(store), done_(std::move(done)) {
  thread_ = std::thread([this] { run(); });
}

JobValidator::~JobValidator() {
  {
    const std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void JobValidator::request(const std::string& name, const fs::path& path) {
  {
    const std::lock_guard lock(mutex_);
    if (!pending_.insert(name).second) return;
    queue_.emplace_back(name, path);
  }
  wake_.notify_all();
}

JobValidator::JobState JobValidator::state_of(const std::string& name, const fs::path& path) const {
  JobState s;
  const std::optional<std::uint64_t> signature = job_signature(path);
  const std::lock_guard lock(mutex_);
  if (signature) {
    const auto known = hashes_.find(path.string());
    if (known != hashes_.end() && known->second.signature == *signature) {
      s.content_hash = known->second.content_hash;
      s.record = store_.find(known->second.content_hash, profile_hash_);
    }
  }
  if (validating_ == name) {
    s.state = "validating";
  } else if (pending_.count(name)) {
    s.state = "queued";
  } else if (s.record) {
    s.state = s.record->valid ? "valid" : "invalid";
  } else {
    s.state = signature ? "unvalidated" : "unreadable";
  }
  // A record of an older version of the job is not this job's.
  if (s.state == "validating" || s.state == "queued") s.record.reset();
  return s;
}

std::optional<std::uint64_t> JobValidator::content_hash(const fs::path& path, std::string& error) {
  const std::optional<std::uint64_t> signature = job_signature(path);
  if (signature) {
    const std::lock_guard lock(mutex_);
    const auto known = hashes_.find(path.string());
    if (known != hashes_.end() && known->second.signature == *signature) {
      return known->second.content_hash;
    }
  }
  const std::optional<std::uint64_t> hash = job_content_hash(path, error);
  // Cached only when the job did not change while it was read.
  if (hash && signature && job_signature(path) == signature) {
    const std::lock_guard lock(mutex_);
    hashes_[path.string()] = Known{*signature, *hash};
  }
  return hash;
}

void JobValidator::run() {
  for (;;) {
    std::pair<std::string, fs::path> next;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      next = std::move(queue_.front());
      queue_.pop_front();
      validating_ = next.first;
    }
    std::string error;
    const std::optional<std::uint64_t> hash = content_hash(next.second, error);
    std::optional<ValidationRecord> record;
    if (hash && !store_.find(*hash, profile_hash_)) {
      record = validate_job(profile_, next.second, [this] { return stopping_.load(); });
      if (record) {
        record->job = next.first;
        record->content_hash = *hash;
        record->profile_hash = profile_hash_;
        // A job changed while it was validated: its record is for bytes no longer there.
        std::string ignored;
        if (job_signature(next.second) && content_hash(next.second, ignored) == hash) {
          store_.put(*record, error);
        }
      }
    }
    {
      const std::lock_guard lock(mutex_);
      validating_.clear();
      pending_.erase(next.first);
    }
    if (stopping_) return;
    if (done_) done_(next.first);
  }
}

}  // namespace trunnion::host
