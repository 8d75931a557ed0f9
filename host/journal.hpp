// The job journal (docs/operator.md): what a restarted daemon needs to continue a job after
// a crash or `kill -9`. Encoded as one JSON object; written atomically (temporary file,
// fsync, rename, fsync of the directory) so a reader sees the old or the new, never half.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

namespace trunnion::host {

struct JobJournal {
  std::string job;                       // the job as given to print.start
  std::uint64_t profile_hash = 0;        // of the profile file's text
  std::uint64_t lines_hash = 0;          // of the first `lines_acknowledged` commands
  std::uint64_t lines_total = 0;         // 0 while planning has not finished
  std::uint64_t lines_acknowledged = 0;  // job commands the board took, from the first
  std::uint64_t lines_executed = 0;      // known to have run (the board's queue drained)
  // Written ahead of each batch: the job commands that may have reached the board, and their
  // hash. A board that reset after the host died ran all it received: resume after these.
  std::uint64_t lines_sent = 0;
  std::uint64_t sent_hash = 0;
  std::array<double, 5> position{};  // after the last acknowledged line, G-code units
  double e = 0.0;
  double feed = 0.0;
  int tool = 0;
  bool relative_e = false;
  std::array<double, 3> targets{};  // T0, T1, bed (°C)
  std::string state;                // the printer's state when written
  std::uint64_t layer = 0;
};

// FNV-1a, 64 bit: the profile's text, and the commands one by one (each followed by '\n').
std::uint64_t fnv1a(std::string_view bytes, std::uint64_t seed = 14695981039346656037ull);

// A state file's text as a JSON object whose `version_key` is 1 (the journal's and the
// validation records' shared frame); nullopt, with `error`, otherwise.
std::optional<nlohmann::json> parse_state_file(std::string_view text, std::string_view version_key,
                                               std::string& error);

std::string encode_journal(const JobJournal& journal);
// Nullopt, with `error` saying what is wrong, when the text is not a journal.
std::optional<JobJournal> decode_journal(std::string_view text, std::string& error);

// Atomic replace of `path`; false with `error` on any failure (the old file is left).
// Without `sync` the data and the rename are not fsynced: what a process crash (kill -9) leaves
// is still the old or the new file, a power loss may leave the old.
bool write_file_atomically(const std::filesystem::path& path, std::string_view text,
                           std::string& error, bool sync = true);

}  // namespace trunnion::host
