#include "io/text_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>

namespace trunnion {

bool read_text_file(const std::filesystem::path& path, std::string& text) {
  // One open, one read of the whole file into `text` (plus one to see the end): reading
  // through an istreambuf_iterator went a character at a time into a temporary string,
  // copied after. The size is a hint only (a pipe has none, a file may grow).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  struct stat status {};
  const std::size_t hint = ::fstat(fd, &status) == 0 && status.st_size > 0
                               ? static_cast<std::size_t>(status.st_size)
                               : 0;
  text.resize(hint + 1);
  std::size_t filled = 0;
  bool ok = true;
  for (;;) {
    if (filled == text.size()) text.resize(2 * text.size());
    const ssize_t got = ::read(fd, text.data() + filled, text.size() - filled);
    if (got > 0) {
      filled += static_cast<std::size_t>(got);
    } else if (got == 0) {
      break;
    } else if (errno != EINTR) {
      ok = false;
      break;
    }
  }
  ::close(fd);
  text.resize(filled);
  return ok;
}

}  // namespace trunnion
