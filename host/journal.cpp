#include "host/journal.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <nlohmann/json.hpp>

#include "host/text_escape.hpp"

namespace trunnion::host {

std::uint64_t fnv1a(std::string_view bytes, std::uint64_t seed) {
  std::uint64_t h = seed;
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

std::string encode_journal(const JobJournal& j) {
  const nlohmann::ordered_json out = {
      {"trunnion_journal", 1},
      {"job", j.job},
      {"profile_hash", j.profile_hash},
      {"lines_hash", j.lines_hash},
      {"lines_total", j.lines_total},
      {"lines_acknowledged", j.lines_acknowledged},
      {"lines_executed", j.lines_executed},
      {"lines_sent", j.lines_sent},
      {"sent_hash", j.sent_hash},
      {"position", j.position},
      {"e", j.e},
      {"feed", j.feed},
      {"tool", j.tool},
      {"relative_e", j.relative_e},
      {"targets", j.targets},
      {"state", j.state},
      {"layer", j.layer},
  };
  return dump_json(out) + "\n";
}

std::optional<nlohmann::json> parse_state_file(std::string_view text, std::string_view version_key,
                                               std::string& error) {
  nlohmann::json in = nlohmann::json::parse(text.begin(), text.end(), nullptr, false);
  if (in.is_discarded() || !in.is_object()) {
    error = "not a JSON object";
    return std::nullopt;
  }
  const auto version = in.find(version_key);
  if (version == in.end() || !version->is_number_integer() || *version != 1) {
    error = "\"" + std::string(version_key) + "\": expected version 1";
    return std::nullopt;
  }
  return in;
}

std::optional<JobJournal> decode_journal(std::string_view text, std::string& error) {
  const std::optional<nlohmann::json> parsed = parse_state_file(text, "trunnion_journal", error);
  if (!parsed) return std::nullopt;
  const nlohmann::json& in = *parsed;
  JobJournal j;
  try {
    j.job = in.at("job").get<std::string>();
    j.profile_hash = in.at("profile_hash").get<std::uint64_t>();
    j.lines_hash = in.at("lines_hash").get<std::uint64_t>();
    j.lines_total = in.at("lines_total").get<std::uint64_t>();
    j.lines_acknowledged = in.at("lines_acknowledged").get<std::uint64_t>();
    j.lines_executed = in.at("lines_executed").get<std::uint64_t>();
    // Journals written before the write-ahead bound: nothing sent beyond the acknowledged.
    j.lines_sent = in.value("lines_sent", j.lines_acknowledged);
    j.sent_hash = in.value("sent_hash", j.lines_hash);
    j.position = in.at("position").get<std::array<double, 5>>();
    j.e = in.at("e").get<double>();
    j.feed = in.at("feed").get<double>();
    j.tool = in.at("tool").get<int>();
    j.relative_e = in.at("relative_e").get<bool>();
    j.targets = in.at("targets").get<std::array<double, 3>>();
    j.state = in.at("state").get<std::string>();
    j.layer = in.at("layer").get<std::uint64_t>();
  } catch (const nlohmann::json::exception& e) {
    error = std::string("a field is missing or of the wrong type: ") + e.what();
    return std::nullopt;
  }
  if (j.lines_executed > j.lines_acknowledged) {
    error = "lines_executed exceeds lines_acknowledged";
    return std::nullopt;
  }
  if (j.lines_sent < j.lines_acknowledged) {
    error = "lines_sent is less than lines_acknowledged";
    return std::nullopt;
  }
  return j;
}

bool write_file_atomically(const std::filesystem::path& path, std::string_view text,
                           std::string& error, bool sync) {
  const std::filesystem::path temporary = path.string() + ".tmp";
  const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0640);
  if (fd < 0) {
    error = temporary.string() + ": " + std::strerror(errno);
    return false;
  }
  std::size_t written = 0;
  while (written < text.size()) {
    const ssize_t n = ::write(fd, text.data() + written, text.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      error = temporary.string() + ": " + std::strerror(errno);
      ::close(fd);
      return false;
    }
    written += static_cast<std::size_t>(n);
  }
  if ((sync && ::fsync(fd) != 0) || ::close(fd) != 0) {
    error = temporary.string() + ": " + std::strerror(errno);
    return false;
  }
  if (::rename(temporary.c_str(), path.c_str()) != 0) {
    error = path.string() + ": " + std::strerror(errno);
    return false;
  }
  if (!sync) return true;
  const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : ".";
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return true;
}

}  // namespace trunnion::host
