// A whole file read by path into memory, for the readers of line-oriented inputs.
#pragma once

#include <filesystem>
#include <string>

namespace trunnion {

// Replaces `text` with the bytes of the file; false when it cannot be read. Reusing one
// string across files keeps its capacity, so reading many files allocates little.
bool read_text_file(const std::filesystem::path& path, std::string& text);

}  // namespace trunnion
