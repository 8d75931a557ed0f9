// The planner: a job's layers, in order, become joint-space moves that keep the tip within
// the profile's tolerance of the part-frame path, with volumetric extrusion along it, safe
// travel between sections and velocity-level timing (no joint above its max velocity).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "jobs/job.hpp"
#include "machine_profiles/profile.hpp"
#include "planner/collision.hpp"
#include "planner/program.hpp"
#include "planner/rotary_path.hpp"

namespace trunnion::planner {

class MoveSink {
 public:
  virtual ~MoveSink() = default;
  virtual void layer_started(const Layer& layer) = 0;
  virtual void move(const Move& move) = 0;
};

// Normal deviations in 0.01° bins: p99 without keeping every value.
class DeviationHistogram {
 public:
  void add(double deviation_rad);
  // add(std::acos(cos_deviation)), the same bins and maximum bit for bit, mostly without the
  // angle: acos decreases, so the bin is decided against its edges' cosines, the angle taken
  // only near an edge's cosine or at most a hair above the least cosine so far.
  void add_cosine(double cos_deviation);
  double percentile(double fraction) const;  // radians
  double max() const { return max_; }
  std::uint64_t count() const { return count_; }
  // How many deviations fall in [lo, hi) degrees.
  std::uint64_t count_between(double lo_deg, double hi_deg) const;

 private:
  std::vector<std::uint64_t> bins_ = std::vector<std::uint64_t>(4501, 0);
  std::uint64_t count_ = 0;
  double max_ = 0.0;
  double least_cosine_ = 2.0;  // of those add_cosine took the angle of (none yet: above all)
};

struct PlanStatistics {
  std::uint64_t waypoints = 0;
  std::uint64_t layers = 0;
  std::uint64_t moves = 0;
  std::uint64_t print_moves = 0;
  std::uint64_t breaks = 0;
  std::uint64_t tool_changes = 0;
  std::uint64_t travels = 0;
  std::uint64_t singular_waypoints = 0;
  std::uint64_t repaired_normals = 0;
  std::uint64_t flipped_normals = 0;
  DeviationHistogram deviation;
  double max_tip_error_mm = 0.0;  // the planner's own check at the subdivision samples
  double tilt_travel_rad = 0.0;   // Σ |Δtilt|
  double c_travel_rad = 0.0;      // Σ |ΔC|
  std::uint64_t limit_violations = 0;
  double estimated_time_s = 0.0;
  std::array<double, 5> time_s{};               // per MoveKind
  std::array<double, 2> filament_mm{0.0, 0.0};  // per tool
  // Printed waypoints where the head (profile.head) touched what earlier layers printed.
  std::uint64_t head_collisions = 0;                 // waypoints where the chosen axis would touch
  std::uint64_t head_collisions_avoided = 0;         // cleared by another axis within the bound
  std::uint64_t head_collisions_unavoidable = 0;     // none clears: the plan fails
  std::vector<HeadCollision> first_head_collisions;  // at most kReportedHeadCollisions
};

class Planner {
 public:
  Planner(const profile::MachineProfile& profile, MoveSink& sink);

  // Plans the next layer. On error nothing of the layer reaches the sink, the errors
  // (file:line) are appended and false is returned.
  bool plan_layer(const Layer& layer, std::vector<Diagnostic>& errors);

  // Retract and lift clear at the end of the job.
  void finish();

  // Whether each print Move carries its own tip_error_mm (host/dry_run_report bins them; the
  // G-code and the statistics do not need them). Without, a move that a bound proves within
  // the tolerance and under the job's worst so far skips its subdivision samples and carries
  // NaN: the G-code and every statistic stay the same. On unless a caller turns it off.
  void set_move_tip_errors(bool wanted) { move_tip_errors_ = wanted; }
  // Whether each Move carries its own deviation_rad (host/dry_run_report reads it; the G-code
  // and the statistics do not). Without, it is NaN and the histogram bins the deviation's
  // cosine (the same bins and maximum), one acos a waypoint fewer. On unless turned off.
  void set_move_deviations(bool wanted) { move_deviations_ = wanted; }

  const PlanStatistics& statistics() const { return stats_; }
  // What the planner holds between layers, in bytes: the head check's volume and the previous
  // layer's grid. Bounded by the space printed, not by the number of layers (docs/collision.md).
  std::size_t held_bytes() const;
  const PrintedVolume& printed() const { return printed_; }

 private:
  struct Pose {
    motion::JointPosition joints;
    motion::RotaryAngles rotary;  // joints' tilt and C with their sines
    Eigen::Vector3d tip_mm;       // part frame
  };

  motion::JointPosition tip_joints(const Eigen::Vector3d& tip_mm,
                                   const motion::RotaryAngles& rotary) const;
  Eigen::Vector3d tool_tip(const Eigen::Vector3d& linear_mm,
                           const motion::RotaryAngles& rotary) const;
  void emit(Move move);
  bool inside_soft_limits(const motion::JointPosition& joints) const;
  void check_soft_limits(const motion::JointPosition& joints);
  void retract();
  void lift_clear();
  double travel_time(const motion::JointPosition& from, const motion::JointPosition& to) const;
  void travel_to(const Pose& target);
  void print_segment(const Pose& from, const Pose& to, double extrusion_per_mm, double feed,
                     std::uint32_t layer, int depth);
  void emit_print(const Pose& from, const Pose& to, double extrusion_per_mm, double feed,
                  std::uint32_t layer, double tip_error_mm);
  double joint_time(const motion::JointPosition& from, const motion::JointPosition& to) const;
  double safe_height_mm() const;
  double bead_height(const Eigen::Vector3d& point);
  void remember_printed(const Layer& layer);
  bool clear_head(const Layer& layer, const Waypoint& w, double bead, RotaryChoice& choice);

  const profile::MachineProfile& profile_;
  MoveSink& sink_;
  PlanStatistics stats_;
  std::optional<motion::JointPosition> at_;  // unknown until the first move
  Tool tool_ = Tool::model;
  bool tool_selected_ = false;
  bool retracted_ = false;
  double feed_ = 0.0;  // the current layer's tip feed
  std::uint32_t layer_ = 0;
  // Where the waypoint being planned comes from, for errors found while emitting its moves.
  std::string current_file_;
  int current_line_ = 0;
  bool current_singular_ = false;
  double current_deviation_rad_ = 0.0;
  bool pending_break_ = false;  // the next travel move follows a break
  bool move_tip_errors_ = true;
  bool move_deviations_ = true;
  std::vector<Diagnostic> limit_errors_;
  // The waypoint (file, line) the last limit error was for and which joints (bit per Joint)
  // it has errors for: a move subdivided into steps would report each joint once a step.
  std::string limit_reported_file_;
  int limit_reported_line_ = -1;
  unsigned limit_reported_joints_ = 0;
  std::vector<Diagnostic> head_errors_;
  double printed_radius2_mm2_ = 0.0;  // farthest printed point from the C axis point, squared
  double printed_top_mm_ = -1e9;      // highest printed table-frame z (head-table, cartesian)
  // The previous layer, on a grid of columns (cells in x and y, all z), for bead heights from
  // the layer spacing.
  struct Grid {
    double cell = 1.0;
    double inverse_cell = 1.0;
    std::vector<Eigen::Vector3d> path;  // the layer's points in source order
    // The same, grouped by column (any order within one), each with its index in `path` beside
    // it: the search's last load is in the nearest point's own cache line.
    struct Point {
      Eigen::Vector3d position;
      std::uint32_t source;
    };
    std::vector<Point> points;
    std::vector<std::uint32_t> source_of;  // remember_printed's scratch: a sparse layer's sort
    std::vector<std::uint64_t> columns;    // remember_printed's scratch: each path point's column
    // Where in `path` the last bead_height's nearest point lies (kNoPoint when unknown): the
    // next waypoint's search starts from it.
    static constexpr std::uint32_t kNoPoint = ~std::uint32_t{0};
    std::uint32_t nearest = kNoPoint;
    // Each column's (key: x field << 21 | y field) run [begin, end) of points, open addressing
    // on a power-of-two table (kNoKey where empty): a column costs a probe, not a search.
    struct Run {
      std::uint64_t key;
      std::uint32_t begin, end;
    };
    static constexpr std::uint64_t kNoKey = ~std::uint64_t{0};  // keys have 42 bits
    std::vector<Run> runs;
    // Where the columns fill their xy box densely (at most 8 cells a point, plus a few
    // thousand), the runs laid out over the box instead, x-major, indexed by the key's fields
    // less the box's least: a lookup is an index, no probes. `runs` is empty then. The box has
    // a border of empty cells, so that a cell next to the layer's is in it.
    std::vector<std::pair<std::uint32_t, std::uint32_t>> box;
    std::uint64_t box_x0 = 0, box_y0 = 0, box_nx = 0, box_ny = 0;
    // The least and greatest x and y of the layer's points (mm): a point the largest bead
    // height or more outside them is at least that far from every one of them.
    double x_least = 0.0, x_most = 0.0, y_least = 0.0, y_most = 0.0;
  } previous_layer_;
  std::vector<double> beads_;  // plan_layer's scratch: a section's bead heights
  PrintedVolume printed_;      // every printed waypoint, part frame, for the head collision check
  HeadSolid head_{profile_.head};  // the profile's head, prepared once for clear_head
  HeadSweep head_sweep_{head_};    // clear_head's queries, waypoint after waypoint
};

}  // namespace trunnion::planner
