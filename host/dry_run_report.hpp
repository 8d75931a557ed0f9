// The dry-run report (docs/dry-run-report.md): a MoveSink after TrajectoryTiming that records
// the timed moves, decimated as they come (memory stays bounded for any job), and writes
// DIR/index.html with SVG figures beside it. Pure data collection and text; no Asio.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "host/plan_command.hpp"
#include "machine_profiles/profile.hpp"
#include "planner/plan.hpp"

namespace trunnion::host {

// Passes every layer start and move to two sinks, in order.
class FanOutSink final : public planner::MoveSink {
 public:
  FanOutSink(planner::MoveSink& first, planner::MoveSink& second) : a_(first), b_(second) {}
  void layer_started(const planner::Layer& layer) override {
    a_.layer_started(layer);
    b_.layer_started(layer);
  }
  void move(const planner::Move& move) override {
    a_.move(move);
    b_.move(move);
  }

 private:
  planner::MoveSink& a_;
  planner::MoveSink& b_;
};

struct DryRunOptions {
  double view_azimuth_deg = 30.0;
  double view_elevation_deg = 25.0;
  std::optional<std::pair<std::size_t, std::size_t>> layers;  // print-order indices, inclusive
  std::size_t max_bins = 2000;                                // per time series
  std::size_t max_points = 50000;                             // per 3D preview
  std::size_t max_markers = 2000;                             // per marker kind
};

// A value over time as min/max per fixed time bin; the bin width doubles when needed.
class DecimatedSeries {
 public:
  explicit DecimatedSeries(std::size_t max_bins = 2000, double bin_s = 0.5)
      : max_bins_(max_bins), bin_s_(bin_s) {}
  void add(double t_s, double value);
  double bin_s() const { return bin_s_; }
  struct Bin {
    double min = 0.0, max = 0.0;
    bool used = false;
  };
  const std::vector<Bin>& bins() const { return bins_; }

 private:
  std::size_t max_bins_;
  double bin_s_;
  std::vector<Bin> bins_;
};

class DryRunRecorder final : public planner::MoveSink {
 public:
  DryRunRecorder(const profile::MachineProfile& profile, DryRunOptions options = {});

  void layer_started(const planner::Layer& layer) override;
  void move(const planner::Move& move) override;

  // Writes DIR/index.html and the figures. Returns false with `error` when it cannot.
  bool write(const std::filesystem::path& dir, const PlanRequest& request,
             const PlanOutcome& outcome, std::string& error) const;

  struct Marker {
    double t0_s = 0.0, t1_s = 0.0;
    std::size_t layer = 0;
    int line = 0;
  };
  struct LayerRow {
    std::string name;
    std::string file;
    planner::Tool tool = planner::Tool::model;
    double time_s = 0.0;
    double c_travel_rad = 0.0;
    std::uint64_t repaired = 0, flipped = 0;
    std::uint64_t over_deviation = 0;  // waypoints with deviation > 0.8 × bound
    std::uint64_t breaks = 0;
    int first_break_line = 0;
    int first_over_line = 0;
    std::array<std::uint64_t, 5> near_limit{};  // move ends within 2% of a soft limit
    std::array<int, 5> near_limit_line{};       // the first such waypoint
  };
  struct TipPoint {
    float x, y, z, tilt_deg;
    std::uint8_t tool;
    bool pen_down;  // joined to the previous kept point
  };
  // Every k-th print move end, k doubling when the cloud grows past its bound.
  struct Cloud {
    std::vector<TipPoint> points;
    std::size_t stride = 1;
    std::size_t seen = 0;
    bool gap = true;
  };

  double time_s() const { return t_s_; }
  const std::vector<Marker>& breaks() const { return breaks_; }
  const std::vector<LayerRow>& layer_rows() const { return layers_; }
  static constexpr std::size_t kTipErrorBins = 40;

 private:
  void add_marker(std::vector<Marker>& markers, Marker m, std::size_t& stride,
                  std::size_t& seen) const;
  void add_point(Cloud& cloud, const TipPoint& p) const;
  void pen_up();

  const profile::MachineProfile& profile_;
  DryRunOptions options_;
  double t_s_ = 0.0;
  std::optional<motion::JointPosition> at_;
  std::vector<DecimatedSeries> position_, velocity_;  // X Y Z (mm) tilt C (deg)
  DecimatedSeries tip_speed_, extrusion_rate_;
  std::vector<Marker> breaks_, tool_changes_, singular_;
  std::size_t break_stride_ = 1, break_seen_ = 0, tool_stride_ = 1, tool_seen_ = 0,
              singular_stride_ = 1, singular_seen_ = 0;
  bool in_singular_ = false;
  bool tool_selected_ = false;  // the first tool change only selects: no marker
  Marker singular_run_;
  std::vector<LayerRow> layers_;
  std::size_t layer_ = 0;
  int last_over_line_ = -1;
  std::array<std::uint64_t, kTipErrorBins + 1> tip_error_{};  // last bin: above the tolerance
  Cloud all_, range_;
};

}  // namespace trunnion::host
