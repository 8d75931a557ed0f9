// `trunnion print --profile P --port PORT JOB`: a print without a daemon. The job is planned
// completely first (every error and limit found before any byte reaches the board), then
// printed by an in-process daemon (host/daemon.hpp) on a private socket: the same streaming,
// pause/park, journal and recovery as `trunnion serve`, with a progress bar and a summary.
#pragma once

#include <atomic>
#include <filesystem>
#include <optional>
#include <ostream>
#include <string>

#include "machine_profiles/profile.hpp"

namespace trunnion::host {

struct PrintRequest {
  std::filesystem::path profile_path;
  std::filesystem::path job;
  std::optional<std::string> port;  // the profile's unless given
  std::optional<unsigned> baud;
  std::filesystem::path state_dir;  // the journal; default_state_dir()/print unless given
  bool resume = false;              // continue the job the journal holds (after a crash)
  // Ctrl-C presses, counted by the caller's SIGINT handler: the first pauses (the lines in
  // flight finish, the head parks), the second cancels (park, hotends off).
  const std::atomic<int>* interrupts = nullptr;
  int stdin_fd = -1;         // while paused, a line read here (Enter) resumes; -1: none
  bool progress_bar = true;  // a bar rewritten in place (a terminal); else a line per layer
};

// Returns 0 when the job printed to the end, 1 when it could not be planned or printed,
// 130 when it was cancelled by Ctrl-C.
int print_standalone(const profile::MachineProfile& profile, const PrintRequest& request,
                     std::ostream& out, std::ostream& err);

}  // namespace trunnion::host
