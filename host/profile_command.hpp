// `trunnion profile check FILE...`
#pragma once

#include <filesystem>
#include <ostream>
#include <vector>

namespace trunnion::host {

// Prints every error of every file to `err` and one "ok" line per valid file to `out`.
// Returns 0 when all files are valid, 1 otherwise.
int check_profiles(const std::vector<std::filesystem::path>& files, std::ostream& out,
                   std::ostream& err);

}  // namespace trunnion::host
