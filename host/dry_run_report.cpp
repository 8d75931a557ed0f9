#include "host/dry_run_report.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <string_view>

#include "motion/kinematics.hpp"
#include "motion/units.hpp"

namespace trunnion::host {
using motion::kRadiansPerDegree;
namespace {

constexpr const char* kJointNames[5] = {"X", "Y", "Z", "tilt", "C"};
constexpr const char* kJointUnits[5] = {"mm", "mm", "mm", "deg", "deg"};
constexpr const char* kModelColour = "#1f77b4";
constexpr const char* kSupportColour = "#ff7f0e";

std::array<double, 5> display(const motion::JointPosition& j) {
  return {j.linear_mm.x(), j.linear_mm.y(), j.linear_mm.z(), j.tilt_rad / kRadiansPerDegree,
          j.c_rad / kRadiansPerDegree};
}

bool is_rotary(std::size_t joint) {
  return joint >= 3;
}

// Attribute-safe text.
std::string escape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char ch : text) {
    switch (ch) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += ch;
    }
  }
  return out;
}

// Blue (0) → green → yellow → red (1).
std::string ramp(double f) {
  f = std::clamp(f, 0.0, 1.0);
  static constexpr std::array<std::array<double, 3>, 5> stops = {
      {{49, 54, 149}, {69, 117, 180}, {116, 196, 118}, {253, 174, 97}, {215, 48, 39}}};
  const double x = f * (stops.size() - 1);
  const std::size_t i = std::min<std::size_t>(static_cast<std::size_t>(x), stops.size() - 2);
  const double u = x - static_cast<double>(i);
  const auto c = [&](std::size_t k) {
    return static_cast<int>(std::lround(stops[i][k] + u * (stops[i + 1][k] - stops[i][k])));
  };
  return fmt::format("#{:02x}{:02x}{:02x}", c(0), c(1), c(2));
}

std::string svg_open(double width, double height, const std::string& title,
                     const std::string& extra = "") {
  return fmt::format(
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" "
      "viewBox=\"0 0 {0} {1}\" font-family=\"sans-serif\" font-size=\"11\"{3}>\n"
      "<title>{2}</title>\n<rect width=\"{0}\" height=\"{1}\" fill=\"white\"/>\n",
      width, height, escape(title), extra);
}

struct Panel {
  std::string name, unit;
  const DecimatedSeries* series = nullptr;
  std::optional<double> lo, hi;   // soft limits
  std::optional<double> ceiling;  // max velocity
};

struct MarkerSet {
  const char* kind;
  const char* colour;
  const std::vector<DryRunRecorder::Marker>* markers;
};

constexpr double kLeft = 70, kRight = 20, kTop = 48, kPanelH = 120, kGap = 30, kWidth = 960;

// Stacked time panels sharing one time axis, with the markers across all of them.
std::string time_figure(const std::string& title, const std::vector<Panel>& panels,
                        const std::vector<MarkerSet>& markers, double total_s, double bin_s) {
  const double plot_w = kWidth - kLeft - kRight;
  const double height = kTop + panels.size() * (kPanelH + kGap) + 20;
  const double t_max = std::max(total_s, 1e-9);
  const auto tx = [&](double t) { return kLeft + plot_w * t / t_max; };
  std::string svg = svg_open(kWidth, height, title,
                             fmt::format(" data-bin-s=\"{}\" data-total-s=\"{}\"", bin_s, total_s));
  svg += fmt::format("<text x=\"{}\" y=\"18\" font-size=\"14\">{}</text>\n", kLeft, escape(title));
  for (std::size_t p = 0; p < panels.size(); ++p) {
    const Panel& panel = panels[p];
    const double top = kTop + p * (kPanelH + kGap);
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const auto& b : panel.series->bins()) {
      if (!b.used) continue;
      lo = std::min(lo, b.min);
      hi = std::max(hi, b.max);
    }
    for (const auto& v : {panel.lo, panel.hi, panel.ceiling}) {
      if (v) {
        lo = std::min(lo, *v);
        hi = std::max(hi, *v);
      }
    }
    if (panel.ceiling) lo = std::min(lo, 0.0);
    if (!std::isfinite(lo)) lo = 0.0, hi = 1.0;
    if (hi - lo < 1e-9) lo -= 0.5, hi += 0.5;
    const double pad = 0.05 * (hi - lo);
    lo -= pad;
    hi += pad;
    const auto vy = [&](double v) { return top + kPanelH * (hi - v) / (hi - lo); };
    svg += fmt::format(
        "<g data-panel=\"{0}\">\n<rect x=\"{1}\" y=\"{2}\" width=\"{3}\" height=\"{4}\" "
        "fill=\"none\" stroke=\"#999\"/>\n<text x=\"{5}\" y=\"{6:.1f}\">{0} ({7})</text>\n"
        "<text x=\"{8}\" y=\"{9:.1f}\" text-anchor=\"end\">{10:.4g}</text>\n"
        "<text x=\"{8}\" y=\"{11:.1f}\" text-anchor=\"end\">{12:.4g}</text>\n",
        escape(panel.name), kLeft, top, plot_w, kPanelH, kLeft, top - 4, panel.unit, kLeft - 4,
        top + 10, hi, top + kPanelH, lo);
    const auto limit_line = [&](double v, const char* kind) {
      svg += fmt::format(
          "<line class=\"limit\" data-limit=\"{}\" data-value=\"{}\" x1=\"{}\" y1=\"{:.1f}\" "
          "x2=\"{}\" y2=\"{:.1f}\" stroke=\"#d62728\" stroke-dasharray=\"6 3\"/>\n",
          kind, v, kLeft, vy(v), kLeft + plot_w, vy(v));
    };
    if (panel.lo) limit_line(*panel.lo, "min");
    if (panel.hi) limit_line(*panel.hi, "max");
    if (panel.ceiling) limit_line(*panel.ceiling, "max_velocity");
    std::string points;
    const auto& bins = panel.series->bins();
    const double w = panel.series->bin_s();
    for (std::size_t i = 0; i < bins.size(); ++i) {
      if (!bins[i].used) continue;
      const double x = tx((static_cast<double>(i) + 0.5) * w);
      points += fmt::format("{:.1f},{:.1f} ", x, vy(bins[i].min));
      if (bins[i].max != bins[i].min) points += fmt::format("{:.1f},{:.1f} ", x, vy(bins[i].max));
    }
    if (!points.empty()) points.pop_back();
    svg += fmt::format(
        "<polyline data-series=\"{}\" fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1\" "
        "points=\"{}\"/>\n</g>\n",
        escape(panel.name), points);
  }
  // Time axis.
  const double bottom = kTop + panels.size() * (kPanelH + kGap) - kGap;
  for (int k = 0; k <= 5; ++k) {
    const double t = t_max * k / 5.0;
    svg += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" text-anchor=\"middle\">{:.0f} s</text>\n",
                       tx(t), bottom + 14, t);
  }
  // Markers: breaks and tool changes as lines across every panel; singular-cone passages,
  // which can be many and long, as a strip above the first panel.
  for (const MarkerSet& set : markers) {
    const bool strip = std::string_view(set.kind) == "singular";
    const double y0 = strip ? kTop - 26 : kTop, h = strip ? 8 : bottom - kTop;
    for (const DryRunRecorder::Marker& m : *set.markers) {
      const double x0 = tx(m.t0_s), x1 = std::max(tx(m.t1_s), x0 + 0.6);
      svg += fmt::format(
          "<rect class=\"marker\" data-marker=\"{}\" data-t=\"{}\" data-layer=\"{}\" "
          "data-line=\"{}\" x=\"{:.1f}\" y=\"{}\" width=\"{:.1f}\" height=\"{:.1f}\" "
          "fill=\"{}\"{}/>\n",
          set.kind, m.t0_s, m.layer, m.line, x0, y0, x1 - x0, h, set.colour,
          strip ? "" : " fill-opacity=\"0.6\"");
    }
  }
  // Legend.
  double lx = kLeft + 300;
  for (const MarkerSet& set : markers) {
    svg += fmt::format(
        "<rect x=\"{}\" y=\"8\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"{}\" "
        "y=\"17\">{} ({})</text>\n",
        lx, set.colour, lx + 14, set.kind, set.markers->size());
    lx += 150;
  }
  svg += "</svg>\n";
  return svg;
}

struct Bar {
  double value = 0.0;
  std::string colour, label;
};

std::string bar_figure(const std::string& title, const std::string& x_label,
                       const std::string& y_label, const std::vector<Bar>& bars,
                       const std::string& legend = "") {
  const double plot_w = kWidth - kLeft - kRight, plot_h = 240, height = kTop + plot_h + 50;
  double hi = 0.0;
  for (const Bar& b : bars) hi = std::max(hi, b.value);
  if (hi <= 0.0) hi = 1.0;
  std::string svg = svg_open(kWidth, height, title);
  svg += fmt::format("<text x=\"{}\" y=\"18\" font-size=\"14\">{}</text>\n{}", kLeft, escape(title),
                     legend);
  svg += fmt::format(
      "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>\n"
      "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.4g}</text>\n"
      "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">0</text>\n"
      "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n"
      "<text x=\"12\" y=\"{}\" transform=\"rotate(-90 12 {})\" text-anchor=\"middle\">{}</text>\n",
      kLeft, kTop, plot_w, plot_h, kLeft - 4, kTop + 10, hi, kLeft - 4, kTop + plot_h,
      kLeft + plot_w / 2, kTop + plot_h + 36, escape(x_label), kTop + plot_h / 2, kTop + plot_h / 2,
      escape(y_label));
  const double w = plot_w / std::max<std::size_t>(bars.size(), 1);
  for (std::size_t i = 0; i < bars.size(); ++i) {
    const double h = plot_h * bars[i].value / hi;
    svg += fmt::format(
        "<rect class=\"bar\" data-value=\"{}\" x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" "
        "height=\"{:.2f}\" fill=\"{}\"><title>{}</title></rect>\n",
        bars[i].value, kLeft + i * w, kTop + plot_h - h, std::max(w * 0.9, 0.3), h, bars[i].colour,
        escape(bars[i].label));
  }
  if (!bars.empty()) {
    const std::size_t step = std::max<std::size_t>(1, bars.size() / 10);
    for (std::size_t i = 0; i < bars.size(); i += step) {
      svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
                         kLeft + (i + 0.5) * w, kTop + plot_h + 14, escape(bars[i].label));
    }
  }
  svg += "</svg>\n";
  return svg;
}

// The tip paths projected orthographically, coloured by tilt (a ramp) or by tool.
std::string preview_figure(const std::string& title, const DryRunRecorder::Cloud& cloud,
                           double azimuth_deg, double elevation_deg, bool by_tool,
                           double max_tilt_deg) {
  const double az = azimuth_deg * kRadiansPerDegree, el = elevation_deg * kRadiansPerDegree;
  const double size = 720, margin = 20, legend_w = 140;
  const auto project = [&](const DryRunRecorder::TipPoint& p) {
    const double u = -std::sin(az) * p.x + std::cos(az) * p.y;
    const double v = -std::sin(el) * (std::cos(az) * p.x + std::sin(az) * p.y) + std::cos(el) * p.z;
    return std::pair{u, v};
  };
  double u0 = std::numeric_limits<double>::infinity(), u1 = -u0, v0 = u0, v1 = -u0;
  for (const auto& p : cloud.points) {
    const auto [u, v] = project(p);
    u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
  }
  if (cloud.points.empty()) u0 = v0 = 0.0, u1 = v1 = 1.0;
  const double scale = (size - 2 * margin) / std::max({u1 - u0, v1 - v0, 1e-6});
  const auto sx = [&](double u) { return margin + (u - u0) * scale; };
  const auto sy = [&](double v) { return size - margin - (v - v0) * scale; };
  std::string svg = svg_open(
      size + legend_w, size, title,
      fmt::format(" data-points=\"{}\" data-stride=\"{}\"", cloud.points.size(), cloud.stride));
  svg += fmt::format("<text x=\"{}\" y=\"16\" font-size=\"14\">{}</text>\n", margin, escape(title));
  constexpr int kClasses = 10;
  const auto class_of = [&](const DryRunRecorder::TipPoint& p) {
    if (by_tool) return static_cast<int>(p.tool);
    const double f = max_tilt_deg > 0.0 ? std::abs(p.tilt_deg) / max_tilt_deg : 0.0;
    return std::clamp(static_cast<int>(f * kClasses), 0, kClasses - 1);
  };
  const auto colour_of = [&](int c) {
    if (by_tool) return std::string(c == 0 ? kModelColour : kSupportColour);
    return ramp((c + 0.5) / kClasses);
  };
  // Runs of joined points of one colour class become one polyline.
  std::string points;
  int current = -1;
  std::size_t count = 0;
  const auto flush = [&] {
    if (count >= 2) {
      points.pop_back();
      svg +=
          fmt::format("<polyline data-class=\"{}\" fill=\"none\" stroke=\"{}\" points=\"{}\"/>\n",
                      current, colour_of(current), points);
    }
    points.clear();
    count = 0;
  };
  for (std::size_t i = 0; i < cloud.points.size(); ++i) {
    const auto& p = cloud.points[i];
    const int c = class_of(p);
    const auto [u, v] = project(p);
    if (!p.pen_down || c != current) {
      // A new run starts at the previous point when joined, so that runs meet.
      if (p.pen_down && i > 0 && count > 0) {
        const auto [pu, pv] = project(cloud.points[i - 1]);
        flush();
        points = fmt::format("{:.1f},{:.1f} ", sx(pu), sy(pv));
        count = 1;
      } else {
        flush();
      }
      current = c;
    }
    points += fmt::format("{:.1f},{:.1f} ", sx(u), sy(v));
    ++count;
  }
  flush();
  // Legend.
  const double lx = size + 10;
  if (by_tool) {
    svg += fmt::format(
        "<rect x=\"{0}\" y=\"40\" width=\"14\" height=\"14\" fill=\"{1}\"/><text x=\"{2}\" "
        "y=\"51\">model</text>\n<rect x=\"{0}\" y=\"60\" width=\"14\" height=\"14\" "
        "fill=\"{3}\"/><text x=\"{2}\" y=\"71\">support</text>\n",
        lx, kModelColour, lx + 20, kSupportColour);
  } else {
    svg += fmt::format("<text x=\"{}\" y=\"34\">|tilt| (deg)</text>\n", lx);
    for (int c = kClasses - 1; c >= 0; --c) {
      const double y = 40 + (kClasses - 1 - c) * 18;
      svg += fmt::format(
          "<rect class=\"legend\" x=\"{}\" y=\"{}\" width=\"14\" height=\"16\" fill=\"{}\"/>"
          "<text x=\"{}\" y=\"{}\">{:.1f}–{:.1f}</text>\n",
          lx, y, colour_of(c), lx + 20, y + 12, max_tilt_deg * c / kClasses,
          max_tilt_deg * (c + 1) / kClasses);
    }
  }
  svg += fmt::format(
      "<text x=\"{}\" y=\"{}\">azimuth {:.0f}°, elevation {:.0f}°; every {}th print move end"
      "</text>\n</svg>\n",
      margin, size - 4, azimuth_deg, elevation_deg, cloud.stride);
  return svg;
}

}  // namespace

void DecimatedSeries::add(double t_s, double value) {
  if (!std::isfinite(t_s) || !std::isfinite(value) || t_s < 0.0) return;
  std::size_t i = static_cast<std::size_t>(t_s / bin_s_);
  while (i >= max_bins_) {
    // Twice as wide: merge neighbouring pairs.
    std::vector<Bin> merged((bins_.size() + 1) / 2);
    for (std::size_t k = 0; k < bins_.size(); ++k) {
      Bin& m = merged[k / 2];
      const Bin& b = bins_[k];
      if (!b.used) continue;
      m.min = m.used ? std::min(m.min, b.min) : b.min;
      m.max = m.used ? std::max(m.max, b.max) : b.max;
      m.used = true;
    }
    bins_ = std::move(merged);
    bin_s_ *= 2.0;
    i = static_cast<std::size_t>(t_s / bin_s_);
  }
  if (i >= bins_.size()) bins_.resize(i + 1);
  Bin& b = bins_[i];
  b.min = b.used ? std::min(b.min, value) : value;
  b.max = b.used ? std::max(b.max, value) : value;
  b.used = true;
}

DryRunRecorder::DryRunRecorder(const profile::MachineProfile& profile, DryRunOptions options)
    : profile_(profile),
      options_(options),
      position_(5, DecimatedSeries(options.max_bins)),
      velocity_(5, DecimatedSeries(options.max_bins)),
      tip_speed_(options.max_bins),
      extrusion_rate_(options.max_bins) {}

void DryRunRecorder::layer_started(const planner::Layer& layer) {
  layer_ = layer.index;
  if (layers_.size() <= layer_) layers_.resize(layer_ + 1);
  LayerRow& row = layers_[layer_];
  row.name = layer.name;
  row.file = layer.file.filename().string();
  row.tool = layer.tool;
  row.repaired += layer.repaired_normals;
  row.flipped += layer.flipped_normals;
  last_over_line_ = -1;
}

void DryRunRecorder::add_marker(std::vector<Marker>& markers, Marker m, std::size_t& stride,
                                std::size_t& seen) const {
  if (seen++ % stride != 0) return;
  markers.push_back(m);
  if (markers.size() > options_.max_markers) {
    std::vector<Marker> kept;
    for (std::size_t i = 0; i < markers.size(); i += 2) kept.push_back(markers[i]);
    markers = std::move(kept);
    stride *= 2;
  }
}

void DryRunRecorder::add_point(Cloud& cloud, const TipPoint& p) const {
  const bool first_of_run = cloud.gap;
  if (!first_of_run && cloud.seen++ % cloud.stride != 0) return;
  TipPoint q = p;
  q.pen_down = !cloud.gap;
  cloud.gap = false;
  cloud.points.push_back(q);
  if (cloud.points.size() > options_.max_points) {
    std::vector<TipPoint> kept;
    kept.reserve(cloud.points.size() / 2 + 1);
    bool joined = true;
    for (std::size_t i = 0; i < cloud.points.size(); ++i) {
      joined = joined && cloud.points[i].pen_down;
      if (i % 2 == 0 || !cloud.points[i].pen_down) {
        TipPoint k = cloud.points[i];
        k.pen_down = joined && !kept.empty();
        kept.push_back(k);
        joined = true;
      }
    }
    cloud.points = std::move(kept);
    cloud.stride *= 2;
  }
}

void DryRunRecorder::pen_up() {
  all_.gap = true;
  range_.gap = true;
  if (in_singular_) {
    add_marker(singular_, singular_run_, singular_stride_, singular_seen_);
    in_singular_ = false;
  }
}

void DryRunRecorder::move(const planner::Move& m) {
  using planner::MoveKind;
  const double t0 = t_s_, t1 = t_s_ + m.duration_s;
  t_s_ = t1;
  if (m.layer < layers_.size()) layers_[m.layer].time_s += m.duration_s;
  const std::size_t layer =
      std::min<std::size_t>(m.layer, layers_.empty() ? 0 : layers_.size() - 1);
  if (m.kind == MoveKind::tool_change) {
    if (tool_selected_) {
      add_marker(tool_changes_, Marker{t0, t1, m.layer, m.source_line}, tool_stride_, tool_seen_);
    }
    tool_selected_ = true;
    pen_up();
    return;
  }
  if (layers_.empty()) layers_.resize(1);
  LayerRow& row = layers_[layer];
  const std::array<double, 5> b = display(m.end);
  // Waypoints over 0.8 × the deviation bound, once each.
  if (m.deviation_rad > 0.8 * profile_.planning.max_normal_deviation_rad &&
      m.source_line != last_over_line_) {
    if (row.over_deviation++ == 0) row.first_over_line = m.source_line;
    last_over_line_ = m.source_line;
  }
  // Within 2% of a soft limit.
  for (std::size_t j = 0; j < 5; ++j) {
    const motion::JointLimits& l = profile_.limits.joint[j];
    if (l.continuous || !std::isfinite(l.min) || !std::isfinite(l.max)) continue;
    if (is_rotary(j) && profile_.geometry.type == motion::KinematicsType::cartesian) continue;
    const double raw = is_rotary(j) ? b[j] * kRadiansPerDegree : b[j];
    const double margin = 0.02 * (l.max - l.min);
    if (raw < l.min + margin || raw > l.max - margin) {
      if (row.near_limit[j]++ == 0) row.near_limit_line[j] = m.source_line;
    }
  }
  if (!at_) {
    at_ = m.end;
    for (std::size_t j = 0; j < 5; ++j) position_[j].add(t1, b[j]);
    return;
  }
  const std::array<double, 5> a = display(*at_);
  row.c_travel_rad += std::abs(m.end.c_rad - at_->c_rad);
  at_ = m.end;
  for (std::size_t j = 0; j < 5; ++j) {
    position_[j].add(t0, a[j]);
    position_[j].add(t1, b[j]);
    if (m.duration_s > 0.0) {
      const double v = std::abs(b[j] - a[j]) / m.duration_s;
      velocity_[j].add(t0, v);
      velocity_[j].add(t1, v);
    }
  }
  if (m.after_break) {
    if (row.breaks++ == 0) row.first_break_line = m.source_line;
    add_marker(breaks_, Marker{t0, t1, m.layer, m.source_line}, break_stride_, break_seen_);
  }
  if (m.kind != MoveKind::print) {
    if (m.kind == MoveKind::travel) pen_up();
    return;
  }
  if (m.duration_s > 0.0) {
    tip_speed_.add(t0, m.tip_length_mm / m.duration_s);
    tip_speed_.add(t1, m.tip_length_mm / m.duration_s);
    extrusion_rate_.add(t0, m.extrusion_mm / m.duration_s);
    extrusion_rate_.add(t1, m.extrusion_mm / m.duration_s);
  }
  const double tol = profile_.planning.tip_tolerance_mm;
  const std::size_t bin =
      tol > 0.0 ? std::min<std::size_t>(
                      static_cast<std::size_t>(m.tip_error_mm / tol * kTipErrorBins), kTipErrorBins)
                : 0;
  ++tip_error_[bin];
  if (m.singular) {
    if (!in_singular_) singular_run_ = Marker{t0, t1, m.layer, m.source_line};
    singular_run_.t1_s = t1;
    in_singular_ = true;
  } else if (in_singular_) {
    add_marker(singular_, singular_run_, singular_stride_, singular_seen_);
    in_singular_ = false;
  }
  // The tip in the part frame; the support nozzle sits at its offset from the model one.
  motion::JointPosition model_nozzle = m.end;
  if (m.tool == planner::Tool::support && profile_.support_extruder) {
    model_nozzle.linear_mm += profile_.support_extruder->offset_mm;
  }
  const Eigen::Vector3d tip = motion::forward(profile_.geometry, model_nozzle).tip_mm;
  const TipPoint p{static_cast<float>(tip.x()),       static_cast<float>(tip.y()),
                   static_cast<float>(tip.z()),       static_cast<float>(b[3]),
                   static_cast<std::uint8_t>(m.tool), true};
  add_point(all_, p);
  if (options_.layers && m.layer >= options_.layers->first && m.layer <= options_.layers->second) {
    add_point(range_, p);
  } else {
    range_.gap = true;
  }
}

bool DryRunRecorder::write(const std::filesystem::path& dir, const PlanRequest& request,
                           const PlanOutcome& outcome, std::string& error) const {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) {
    error = fmt::format("{}: cannot create the report directory: {}", dir.string(), ec.message());
    return false;
  }
  std::vector<std::pair<std::string, std::string>> files;  // name, content
  const double total = t_s_;
  std::vector<Marker> singular = singular_;
  if (in_singular_) singular.push_back(singular_run_);
  const std::vector<MarkerSet> markers = {{"break", "#d62728", &breaks_},
                                          {"tool_change", "#9467bd", &tool_changes_},
                                          {"singular", "#bcbd22", &singular}};
  const bool rotary = profile_.geometry.type != motion::KinematicsType::cartesian;
  {
    std::vector<Panel> positions, velocities;
    for (std::size_t j = 0; j < 5; ++j) {
      if (is_rotary(j) && !rotary) continue;
      const motion::JointLimits& l = profile_.limits.joint[j];
      const double unit = is_rotary(j) ? 1.0 / kRadiansPerDegree : 1.0;
      Panel p{kJointNames[j], kJointUnits[j], &position_[j], {}, {}, {}};
      if (!l.continuous && std::isfinite(l.min)) p.lo = l.min * unit;
      if (!l.continuous && std::isfinite(l.max)) p.hi = l.max * unit;
      positions.push_back(p);
      Panel v{kJointNames[j], std::string(kJointUnits[j]) + "/s", &velocity_[j], {}, {}, {}};
      if (l.max_velocity > 0.0) v.ceiling = l.max_velocity * unit;
      velocities.push_back(v);
    }
    files.emplace_back("joint_positions.svg",
                       time_figure("Joint positions over time, with soft limits", positions,
                                   markers, total, position_[0].bin_s()));
    files.emplace_back("joint_velocities.svg",
                       time_figure("Joint velocities over time, against max velocity", velocities,
                                   markers, total, velocity_[0].bin_s()));
    files.emplace_back(
        "tip_speed.svg",
        time_figure("Tip speed and extrusion rate (print moves)",
                    {Panel{"tip speed", "mm/s", &tip_speed_, {}, {}, {}},
                     Panel{"extrusion rate", "mm filament/s", &extrusion_rate_, {}, {}, {}}},
                    markers, total, tip_speed_.bin_s()));
  }
  const std::string tool_legend = fmt::format(
      "<rect x=\"600\" y=\"8\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"614\" "
      "y=\"17\">model</text><rect x=\"670\" y=\"8\" width=\"10\" height=\"10\" fill=\"{}\"/>"
      "<text x=\"684\" y=\"17\">support</text>\n",
      kModelColour, kSupportColour);
  {
    std::vector<Bar> time_bars, c_bars;
    for (std::size_t i = 0; i < layers_.size(); ++i) {
      const LayerRow& r = layers_[i];
      const std::string colour = r.tool == planner::Tool::model ? kModelColour : kSupportColour;
      time_bars.push_back({r.time_s, colour, fmt::format("{}", i)});
      c_bars.push_back({r.c_travel_rad / kRadiansPerDegree, colour, fmt::format("{}", i)});
    }
    files.emplace_back("layer_time.svg", bar_figure("Time per layer", "layer (print order)", "s",
                                                    time_bars, tool_legend));
    files.emplace_back("c_travel.svg", bar_figure("C-axis travel per layer", "layer (print order)",
                                                  "deg", c_bars, tool_legend));
  }
  {
    const auto& dev = outcome.stats.deviation;
    std::vector<Bar> bars;
    const double bound = profile_.planning.max_normal_deviation_rad / kRadiansPerDegree;
    for (double lo = 0.0; lo < std::max(dev.max() / kRadiansPerDegree, 0.5); lo += 0.5) {
      bars.push_back({static_cast<double>(dev.count_between(lo, lo + 0.5)),
                      lo + 0.5 > 0.8 * bound ? "#d62728" : kModelColour,
                      fmt::format("{:.1f}", lo)});
    }
    files.emplace_back(
        "deviation_histogram.svg",
        bar_figure(fmt::format("Normal deviation per waypoint (bound {:.1f}°)", bound),
                   "deviation (deg, 0.5° bins)", "waypoints", bars));
    std::vector<Bar> tip;
    const double tol = profile_.planning.tip_tolerance_mm;
    for (std::size_t i = 0; i <= kTipErrorBins; ++i) {
      tip.push_back({static_cast<double>(tip_error_[i]),
                     i < kTipErrorBins ? kModelColour : "#d62728",
                     i < kTipErrorBins ? fmt::format("{:.3f}", tol * i / kTipErrorBins)
                                       : std::string(">tol")});
    }
    files.emplace_back("tip_error_histogram.svg",
                       bar_figure(fmt::format("Tip error per print move (tolerance {} mm)", tol),
                                  "worst tip distance from the segment (mm)", "moves", tip));
  }
  double max_tilt = 0.0;
  for (const auto& p : all_.points)
    max_tilt = std::max(max_tilt, static_cast<double>(std::abs(p.tilt_deg)));
  if (max_tilt <= 0.0) max_tilt = 1.0;
  const double az = options_.view_azimuth_deg, el = options_.view_elevation_deg;
  files.emplace_back("preview_tilt.svg",
                     preview_figure("Tip paths coloured by tilt", all_, az, el, false, max_tilt));
  files.emplace_back("preview_tool.svg",
                     preview_figure("Tip paths coloured by tool", all_, az, el, true, max_tilt));
  std::string range_label;
  if (options_.layers) {
    range_label = fmt::format("layers {} to {}", options_.layers->first, options_.layers->second);
    files.emplace_back("preview_layers_tilt.svg",
                       preview_figure("Tip paths coloured by tilt, " + range_label, range_, az, el,
                                      false, max_tilt));
    files.emplace_back("preview_layers_tool.svg",
                       preview_figure("Tip paths coloured by tool, " + range_label, range_, az, el,
                                      true, max_tilt));
  }

  // index.html
  const planner::PlanStatistics& s = outcome.stats;
  std::string html =
      "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
      "<title>Dry-run report</title>\n<style>\n"
      "body{font-family:sans-serif;margin:2em;max-width:1000px;color:#222}\n"
      "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:2px 8px;"
      "text-align:left}th{background:#f3f3f3}td.num{text-align:right}\n"
      "img{max-width:100%;border:1px solid #eee;margin:0.5em 0}\n"
      "</style>\n</head>\n<body>\n";
  html += fmt::format(
      "<h1>Dry-run report: {}</h1>\n<p>Profile <b>{}</b>, G-code {}."
      "</p>\n",
      escape((request.job.parent_path().filename() / request.job.filename()).generic_string()),
      escape(profile_.name),
      request.gcode_out.empty()
          ? std::string("not kept (no <code>-o</code>)")
          : "<code>" + escape(request.gcode_out.filename().string()) + "</code>");
  html += "<h2>Summary</h2>\n<table id=\"summary\">\n";
  const auto row = [&html](const std::string& key, const std::string& label, auto value,
                           const std::string& shown) {
    html += fmt::format(
        "<tr><th>{}</th><td class=\"num\" data-key=\"{}\" data-value=\"{}\">{}</td></tr>\n",
        escape(label), key, value, escape(shown));
  };
  row("estimated_time_s", "estimated time", outcome.time_s,
      fmt::format("{:.0f} s ({:.2f} h)", outcome.time_s, outcome.time_s / 3600.0));
  row("filament_mm.model", "filament, model", s.filament_mm[0],
      fmt::format("{:.1f} mm", s.filament_mm[0]));
  row("filament_mm.support", "filament, support", s.filament_mm[1],
      fmt::format("{:.1f} mm", s.filament_mm[1]));
  row("layers", "layers", s.layers, fmt::format("{}", s.layers));
  row("moves", "moves", s.moves, fmt::format("{}", s.moves));
  row("waypoints", "waypoints", s.waypoints, fmt::format("{}", s.waypoints));
  row("tool_changes", "tool changes", s.tool_changes, fmt::format("{}", s.tool_changes));
  row("breaks", "breaks", s.breaks, fmt::format("{}", s.breaks));
  if (outcome.board) {
    const BoardRun& b = *outcome.board;
    row("simulation.board_time_s", "board time (simulated)", b.board_time_s,
        fmt::format("{:.0f} s ({:.2f} h){}", b.board_time_s, b.board_time_s / 3600.0,
                    b.finished ? "" : ", did not finish"));
    row("simulation.underruns", "underruns", b.underruns, fmt::format("{}", b.underruns));
    row("simulation.resends", "resends", b.resends, fmt::format("{}", b.resends));
    row("simulation.limit_errors", "moves outside the board's limits", b.limit_errors,
        fmt::format("{}", b.limit_errors));
    html += "</table>\n";
  } else {
    html +=
        "<tr><th>underruns</th><td data-key=\"underruns\">n/a (planned only; "
        "<code>trunnion sim</code> runs the simulated board and fills this)</td></tr>\n"
        "</table>\n";
  }

  // Warnings.
  struct Warning {
    std::size_t layer;
    std::string kind;
    std::uint64_t count;
    int line;
  };
  std::vector<Warning> warnings;
  for (std::size_t i = 0; i < layers_.size(); ++i) {
    const LayerRow& r = layers_[i];
    if (r.repaired) warnings.push_back({i, "repaired normals", r.repaired, 0});
    if (r.flipped) warnings.push_back({i, "flipped normals", r.flipped, 0});
    if (r.over_deviation)
      warnings.push_back({i, "deviation over 0.8 × bound", r.over_deviation, r.first_over_line});
    if (r.breaks) warnings.push_back({i, "breaks", r.breaks, r.first_break_line});
    for (std::size_t j = 0; j < 5; ++j) {
      if (r.near_limit[j])
        warnings.push_back({i, fmt::format("{} within 2% of a soft limit", kJointNames[j]),
                            r.near_limit[j], r.near_limit_line[j]});
    }
  }
  for (const planner::HeadCollision& c : s.first_head_collisions) {
    warnings.push_back({c.layer_index, "head touches printed material", 1, c.source_line});
  }
  std::stable_sort(warnings.begin(), warnings.end(),
                   [](const Warning& a, const Warning& b) { return a.layer < b.layer; });
  // The table goes after the figures: an operator looks first, then reads.
  std::string warnings_html;
  warnings_html += fmt::format("<h2>Warnings</h2>\n<p>{} rows.", warnings.size());
  if (s.head_collisions > 0) {
    warnings_html += fmt::format(
        " Head collisions: {} touching, {} avoided, {} unavoidable (the first {} "
        "listed).",
        s.head_collisions, s.head_collisions_avoided, s.head_collisions_unavoidable,
        s.first_head_collisions.size());
  }
  warnings_html +=
      "</p>\n<table id=\"warnings\">\n<tr><th>layer</th><th>file</th><th>warning</th>"
      "<th>count</th><th>first waypoint</th></tr>\n";
  constexpr std::size_t kShown = 1000;
  for (std::size_t k = 0; k < std::min(kShown, warnings.size()); ++k) {
    const Warning& w = warnings[k];
    const std::string file = w.layer < layers_.size() ? layers_[w.layer].file : "";
    warnings_html += fmt::format(
        "<tr><td class=\"num\">{}</td><td>{}</td><td>{}</td><td class=\"num\">{}</td><td>{}</td>"
        "</tr>\n",
        w.layer, escape(file), escape(w.kind), w.count,
        w.line > 0 ? escape(fmt::format("{}:{}", file, w.line)) : std::string("—"));
  }
  warnings_html += "</table>\n";
  if (warnings.size() > kShown) {
    warnings_html += fmt::format("<p>{} more rows not shown.</p>\n", warnings.size() - kShown);
  }

  const auto figure = [&html](const std::string& file, const std::string& caption) {
    html += fmt::format(
        "<figure><img src=\"{0}\" alt=\"{1}\"><figcaption>{1}</figcaption>"
        "</figure>\n",
        file, escape(caption));
  };
  html += "<h2>Joints</h2>\n";
  figure("joint_positions.svg",
         "Joint positions (min/max per time bin) with soft limits; markers: breaks, tool "
         "changes, singular-cone passages");
  figure("joint_velocities.svg", "Joint velocities (joint step ÷ move duration) against max");
  html += "<h2>Tip and extrusion</h2>\n";
  figure("tip_speed.svg", "Tip speed and extrusion rate of print moves");
  figure("layer_time.svg", "Time per layer, model (blue) and support (orange)");
  html += "<h2>Accuracy</h2>\n";
  figure("deviation_histogram.svg", "Normal deviation per waypoint, 0.5° bins");
  figure("tip_error_histogram.svg", "Tip error per print move");
  figure("c_travel.svg", "C-axis travel per layer");
  html += "<h2>Preview</h2>\n";
  figure("preview_tilt.svg", "Tip paths, part frame, coloured by tilt");
  figure("preview_tool.svg", "Tip paths, part frame, coloured by tool");
  if (options_.layers) {
    figure("preview_layers_tilt.svg", "Tip paths of " + range_label + ", coloured by tilt");
    figure("preview_layers_tool.svg", "Tip paths of " + range_label + ", coloured by tool");
  }
  html += warnings_html;
  html += "</body>\n</html>\n";
  files.emplace_back("index.html", std::move(html));

  for (const auto& [name, content] : files) {
    std::ofstream out(dir / name, std::ios::binary | std::ios::trunc);
    out << content;
    if (!out) {
      error = fmt::format("{}: cannot write", (dir / name).string());
      return false;
    }
  }
  return true;
}

}  // namespace trunnion::host
