// The virtual serial port: a pty on which trunnion looks like a Marlin board to OctoPrint,
// Printrun and other hosts, and forwards their G-code into the daemon. This is its protocol,
// pure: a host's line in, the replies and at most one command to forward out.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace trunnion::host {

struct HostLine {
  std::optional<long> number;  // the N word, when present
  bool has_checksum = false;
  bool checksum_ok = true;
  std::string command;  // without N, checksum and comment, trimmed
};

// Parses one line a host sent (without its newline). Never throws.
HostLine parse_host_line(std::string_view line);

// What the virtual board needs to know to answer M105 and M114.
struct VirtualBoardState {
  double hotend[2] = {0.0, 0.0};
  double hotend_target[2] = {0.0, 0.0};
  double bed = 0.0, bed_target = 0.0;
  double joints[5] = {0, 0, 0, 0, 0};  // X Y Z tilt C (mm, degrees)
  double e = 0.0;
  char tilt_letter = 'B';
  // The board has reported them since it connected, reset or refused a move; until then
  // M114 and M105 go to the board and are answered once it has.
  bool position_known = true;
  bool temperatures_known = true;
};

struct VirtualReply {
  std::vector<std::string> lines;      // to the host now
  std::optional<std::string> forward;  // a command for the daemon; its `ok` comes after
  // The forwarded command is M105 or M114: once the board answered, the daemon answers it
  // from its model (virtual_m105/virtual_m114) instead of passing the board's lines on.
  bool answer_from_model = false;
  bool emergency_stop = false;
};

// `ok T:204.50 /205.00 B:...`: Marlin's M105 answer, the ok and the temperatures on one line.
std::string virtual_m105(const VirtualBoardState& state);
// `X:1.000 Y:2.000 Z:3.000 E:0.50000 B:12.5000 C:0.0000`: X Y Z E first, as OctoPrint's
// position pattern (comm.py, regex_position) wants them, the rotaries after E.
std::string virtual_m114(const VirtualBoardState& state);

class VirtualMarlin {
 public:
  // A host line in; `state` answers M105 and M114.
  VirtualReply receive(std::string_view line, const VirtualBoardState& state);
  long last_line() const { return last_; }

 private:
  long last_ = 0;
};

}  // namespace trunnion::host
