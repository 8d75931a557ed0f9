// `trunnion stream --profile P [--dialect D] --port PORT FILE.gcode`
#pragma once

#include <filesystem>
#include <optional>
#include <ostream>
#include <string>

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
};

// Streams the file to the board; progress and the outcome go to `err`. Returns 0 only when
// every line was acknowledged and the board reported no error; SIGINT sends M112.
int stream_gcode(const profile::MachineProfile& profile, const StreamRequest& request,
                 std::ostream& err);

// The summary line of a finished stream, shared by the command and the tests.
std::string stream_summary(const drivers::LineStreamer& streamer, double seconds);
std::string grbl_stream_summary(const drivers::GrblStreamer& streamer, double seconds);

}  // namespace trunnion::host
