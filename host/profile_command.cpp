#include "host/profile_command.hpp"

#include <fmt/format.h>

#include "machine_profiles/profile.hpp"

namespace trunnion::host {

int check_profiles(const std::vector<std::filesystem::path>& files, std::ostream& out,
                   std::ostream& err) {
  int status = 0;
  for (const auto& file : files) {
    const profile::LoadResult result = profile::load_profile(file);
    if (result.profile) {
      out << fmt::format("{}: ok ({})\n", file.string(), result.profile->name);
    } else {
      err << format_diagnostics(result.errors);
      status = 1;
    }
  }
  return status;
}

}  // namespace trunnion::host
