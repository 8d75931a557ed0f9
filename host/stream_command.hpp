// `trunnion stream --profile P [--dialect D] --port PORT FILE.gcode`
#pragma once

#include <filesystem>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "drivers/grbl_streamer.hpp"
#include "drivers/line_streamer.hpp"
#include "machine_profiles/profile.hpp"

namespace trunnion::host {

struct StreamRequest {
  std::filesystem::path gcode;
  std::optional<std::string> port;          // the profile's board port unless given
  std::optional<profile::Dialect> dialect;  // the profile's unless given
  std::optional<unsigned> baud;             // the profile's unless given
  drivers::StreamerConfig streamer;
  drivers::GrblStreamerConfig grbl;  // for the grblhal dialect
  double progress_interval_s = 1.0;
  // The board was homed before the stream: moves need no G28 in the file first.
  bool homed = false;
};

// The file's commands checked as a job's (command_checks.hpp) from a board whose position is
// not known and which is homed only when `homed`: one `FILE:LINE: what` per refused line (at
// most 20); empty when every line may go.
std::vector<std::string> check_stream_commands(const profile::MachineProfile& profile,
                                               const std::filesystem::path& file,
                                               const drivers::PreparedGcode& prepared, bool homed);

// Streams the file to the board once every line passed the checks (none is sent otherwise);
// progress and the outcome go to `err`. Returns 0 only when every line was acknowledged and
// the board reported no error; SIGINT sends M112.
int stream_gcode(const profile::MachineProfile& profile, const StreamRequest& request,
                 std::ostream& err);

// The summary line of a finished stream, shared by the command and the tests.
std::string stream_summary(const drivers::LineStreamer& streamer, double seconds);
std::string grbl_stream_summary(const drivers::GrblStreamer& streamer, double seconds);

}  // namespace trunnion::host
