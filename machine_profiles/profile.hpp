// A machine profile: everything trunnion knows about one printer. Loaded from YAML
// (docs/machine-profile.md); all values here are in internal units (mm, s, rad, °C).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <numbers>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "io/diagnostic.hpp"
#include "motion/kinematics.hpp"
#include "motion/limits.hpp"

namespace trunnion::profile {

enum class Dialect { marlin, reprapfirmware, grblhal, klipper };

struct Extruder {
  double nozzle_diameter_mm = 0.4;
  double line_width_mm = 0.4;  // bead width where the job gives none
  double filament_diameter_mm = 1.75;
  // Where this nozzle's tip is relative to the model nozzle's, machine frame.
  Eigen::Vector3d offset_mm = Eigen::Vector3d::Zero();
  double temperature_c = 200.0;
  double standby_temperature_c = 0.0;
  double retract_length_mm = 1.0;
  double retract_speed_mm_s = 35.0;
  double prime_length_mm = 1.0;
  // The most filament the hotend melts (mm³/s): no planned bead and no command extrudes faster.
  double max_volumetric_flow_mm3_s = 40.0;
};

struct Feeds {
  double model_mm_s = 25.0;
  double support_mm_s = 25.0;
  double first_layer_mm_s = 15.0;
  double travel_mm_s = 80.0;
};

struct LayerThickness {
  double min_mm = 0.2;  // t_min
  double max_mm = 1.2;  // t_max
};

struct PlanningTolerances {
  double singular_cone_rad = 0.0;  // λ
  double max_normal_deviation_rad = 0.0;
  double tip_tolerance_mm = 0.01;
  double travel_clearance_mm = 5.0;  // travel lifts this far above what is printed
  // What a head collision that no axis within the bound avoids does to the plan.
  enum class OnHeadCollision { fail, warn } on_head_collision = OnHeadCollision::fail;
};

enum class HeadShape { cone, cylinder };

// The print head as a solid of revolution about the nozzle axis, apex at the tip, for
// collision checks against printed material (planner/collision.hpp, docs/collision.md).
// At a height h above the tip along the axis, the head's radius is nozzle_radius_mm for
// h <= nozzle_length_mm, above it radius_mm (cylinder) or radius_mm + (h - nozzle_length_mm)
// * tan(half_angle_rad) (cone); nothing of the head is above height_mm.
struct HeadModel {
  HeadShape shape = HeadShape::cone;
  double nozzle_length_mm = 2.0;  // the bare nozzle tip below the heater block
  double nozzle_radius_mm = 0.5;  // the bare nozzle's radius
  double radius_mm = 3.0;         // at nozzle_length_mm above the tip
  double half_angle_rad = 40.0 * std::numbers::pi / 180.0;  // cone only
  double height_mm = 40.0;                                  // how far up the model extends
};

struct Board {
  Dialect dialect = Dialect::marlin;
  std::string port = "/dev/ttyACM0";
  unsigned baud = 115200;
  // The firmware's serial receive buffer (Marlin RX_BUFFER_SIZE: 128 on AVR boards, often 256
  // or more on 32-bit ones; grbl 128): the host keeps at most one byte less in flight.
  unsigned rx_buffer_bytes = 128;
  // What `trunnion serve` does to the heaters when it is told to stop (SIGTERM) during a
  // job, after pausing and parking it: off (hotends and bed to 0) or keep (as they are).
  bool shutdown_heaters_off = true;
  // grblHAL has no E axis: the axis letter of each extruder, model first (the build's extra
  // axes, e.g. U and V), moved in absolute mm of filament and zeroed with G92 on that letter.
  std::string extruder_axes = "UV";
  // Where the heaters live: on this board (Marlin, RepRapFirmware), or nowhere trunnion
  // drives (grblHAL has none: the heater lines stay comments and nothing heats them).
  enum class Heaters { board, none } heaters = Heaters::board;
};

struct GpioLine {
  std::string chip;
  unsigned line = 0;
  bool active_low = false;
};

struct Gpio {
  std::optional<GpioLine> estop;
  std::optional<GpioLine> board_reset;
  std::optional<GpioLine> psu;
  std::optional<GpioLine> filament_runout;
};

// The daemon's API beyond its unix socket (docs/api.md).
struct Api {
  std::string tcp;         // "[ADDRESS:]PORT" of the TCP listener; empty: off
  std::string token_file;  // the TCP token's file; empty: the daemon's own (docs/api.md)
};

struct MachineProfile {
  std::string name;
  std::string description;
  motion::MachineGeometry geometry;
  motion::MachineLimits limits;
  Extruder model_extruder;
  std::optional<Extruder> support_extruder;
  Feeds feeds;
  LayerThickness layers;
  PlanningTolerances planning;
  HeadModel head;
  Board board;
  Gpio gpio;
  Api api;
};

// The G-code letter of the tilt joint: 'A' or 'B' ('B' for cartesian, where it is unused).
char tilt_letter(const MachineProfile& profile);

// A TCP listen address: "PORT" (on 127.0.0.1), "ADDRESS:PORT" or "[IPV6]:PORT".
struct TcpListen {
  std::string address;  // as given; 127.0.0.1 when only a port was
  std::uint16_t port = 0;
};
// nullopt with `error` (what is wrong, what was expected) for anything else.
std::optional<TcpListen> parse_tcp_listen(std::string_view text, std::string& error);

std::string_view dialect_name(Dialect dialect);

// Whether the firmware takes G93 inverse-time feeds (RepRapFirmware, grblHAL); Marlin and
// Klipper get a feed rate the planner fits to each move's duration instead.
bool has_inverse_time(Dialect dialect);

struct LoadResult {
  std::optional<MachineProfile> profile;  // set only when `errors` is empty
  std::vector<Diagnostic> errors;
};

// Parses YAML text; `source_name` is what the diagnostics call the file.
LoadResult parse_profile(std::string_view yaml_text, std::string_view source_name);

// Reads and parses a profile file.
LoadResult load_profile(const std::filesystem::path& path);

}  // namespace trunnion::profile
