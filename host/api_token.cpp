#include "host/api_token.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>

namespace trunnion::host {
namespace {

std::optional<std::string> from_env() {
  const char* value = std::getenv(api_token_env);
  if (value && *value) return std::string(value);
  return std::nullopt;
}

// The first line, without trailing spaces or CR; nullopt with `error` when unreadable or empty.
std::optional<std::string> first_line(const std::filesystem::path& file, std::string& error) {
  std::ifstream in(file);
  if (!in) {
    error = file.string() + ": cannot read the API token: " + std::strerror(errno);
    return std::nullopt;
  }
  std::string line;
  std::getline(in, line);
  while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t')) {
    line.pop_back();
  }
  if (line.empty()) {
    error = file.string() + ":1: the API token is empty; expected the token on the first line";
    return std::nullopt;
  }
  return line;
}

}  // namespace

std::filesystem::path default_token_file(const std::filesystem::path& state_dir) {
  return state_dir / "api_token";
}

std::string generate_token() {
  std::random_device kernel;  // getrandom(2) on Linux with libstdc++
  static constexpr char hex[] = "0123456789abcdef";
  std::string token;
  for (int i = 0; i < 8; ++i) {
    const unsigned word = kernel();
    for (int nibble = 0; nibble < 8; ++nibble) token += hex[(word >> (4 * nibble)) & 0xfu];
  }
  return token;
}

std::optional<std::string> daemon_token(const std::optional<std::filesystem::path>& file,
                                        const std::filesystem::path& generated, std::string& source,
                                        std::string& error) {
  if (std::optional<std::string> token = from_env()) {
    source = std::string("$") + api_token_env;
    return token;
  }
  if (file) {
    source = file->string();
    return first_line(*file, error);
  }
  source = generated.string();
  std::error_code ec;
  if (std::filesystem::exists(generated, ec)) return first_line(generated, error);
  std::filesystem::create_directories(generated.parent_path(), ec);
  const std::string token = generate_token();
  const int fd = ::open(generated.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) {
    error = generated.string() + ": cannot create the API token file: " + std::strerror(errno);
    return std::nullopt;
  }
  const std::string text = token + "\n";
  const bool written = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::fchmod(fd, 0600);  // whatever the umask
  ::close(fd);
  if (!written) {
    error = generated.string() + ": cannot write the API token";
    return std::nullopt;
  }
  return token;
}

std::optional<std::string> client_token(const std::filesystem::path& file, std::string& error) {
  if (std::optional<std::string> token = from_env()) return token;
  return first_line(file, error);
}

}  // namespace trunnion::host
