// The dry-run report (host/dry_run_report): well-formed SVG with the expected series, an
// index.html that references only its own files, a summary that agrees with the JSON report,
// and figures that reflect the data (a known break shows at its time).
#include "host/dry_run_report.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "host/plan_command.hpp"

namespace trunnion {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSource = TRUNNION_SOURCE_DIR;

std::string read(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A strict little XML well-formedness check: one root, balanced and matching tags, quoted
// attributes without duplicates, only the predefined or numeric entities. Returns "" when
// well-formed, else what is wrong.
std::string xml_problem(const std::string& x) {
  std::vector<std::string> open;
  std::size_t i = 0, roots = 0;
  const auto is_name = [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == ':' ||
           c == '.';
  };
  const auto check_text = [&](std::size_t from, std::size_t to) -> std::string {
    for (std::size_t k = from; k < to; ++k) {
      if (x[k] == '<') return "stray <";
      if (x[k] == '&') {
        const std::size_t semi = x.find(';', k);
        if (semi == std::string::npos || semi > to) return "unterminated entity";
        const std::string e = x.substr(k + 1, semi - k - 1);
        if (e != "amp" && e != "lt" && e != "gt" && e != "quot" && e != "apos" &&
            !(e.size() > 1 && e[0] == '#'))
          return "unknown entity &" + e + ";";
      }
    }
    return "";
  };
  if (x.rfind("<?xml", 0) == 0) {
    i = x.find("?>");
    if (i == std::string::npos) return "unterminated declaration";
    i += 2;
  }
  while (i < x.size()) {
    const std::size_t lt = x.find('<', i);
    const std::size_t text_end = lt == std::string::npos ? x.size() : lt;
    if (std::string p = check_text(i, text_end); !p.empty()) return p;
    if (open.empty()) {
      for (std::size_t k = i; k < text_end; ++k)
        if (!std::isspace(static_cast<unsigned char>(x[k]))) return "text outside the root";
    }
    if (lt == std::string::npos) break;
    i = lt + 1;
    if (x.compare(i, 3, "!--") == 0) {
      const std::size_t end = x.find("-->", i);
      if (end == std::string::npos) return "unterminated comment";
      i = end + 3;
      continue;
    }
    const bool closing = i < x.size() && x[i] == '/';
    if (closing) ++i;
    std::size_t n = i;
    while (n < x.size() && is_name(x[n])) ++n;
    if (n == i) return "tag without a name";
    const std::string name = x.substr(i, n - i);
    i = n;
    std::vector<std::string> attributes;
    bool self_closing = false;
    while (true) {
      while (i < x.size() && std::isspace(static_cast<unsigned char>(x[i]))) ++i;
      if (i >= x.size()) return "unterminated tag " + name;
      if (x[i] == '>') {
        ++i;
        break;
      }
      if (x[i] == '/' && !closing && i + 1 < x.size() && x[i + 1] == '>') {
        self_closing = true;
        i += 2;
        break;
      }
      if (closing) return "attributes on a closing tag";
      std::size_t a = i;
      while (a < x.size() && is_name(x[a])) ++a;
      if (a == i) return "bad attribute in " + name;
      const std::string attribute = x.substr(i, a - i);
      if (std::find(attributes.begin(), attributes.end(), attribute) != attributes.end())
        return "duplicate attribute " + attribute;
      attributes.push_back(attribute);
      if (a >= x.size() || x[a] != '=' || a + 1 >= x.size() ||
          (x[a + 1] != '"' && x[a + 1] != '\''))
        return "unquoted attribute " + attribute;
      const char quote = x[a + 1];
      const std::size_t end = x.find(quote, a + 2);
      if (end == std::string::npos) return "unterminated attribute " + attribute;
      if (std::string p = check_text(a + 2, end); !p.empty()) return p + " in " + attribute;
      i = end + 1;
    }
    if (closing) {
      if (open.empty() || open.back() != name) return "mismatched </" + name + ">";
      open.pop_back();
    } else {
      if (open.empty() && ++roots > 1) return "more than one root";
      if (!self_closing) open.push_back(name);
    }
  }
  if (!open.empty()) return "unclosed <" + open.back() + ">";
  if (roots != 1) return "no root";
  return "";
}

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

std::vector<std::string> attribute_values(const std::string& text, const std::string& attribute) {
  // By hand: std::regex recurses per character and overflows the stack on long points.
  std::vector<std::string> values;
  const std::string key = " " + attribute + "=\"";
  for (std::size_t at = text.find(key); at != std::string::npos; at = text.find(key, at + 1)) {
    const std::size_t from = at + key.size();
    values.push_back(text.substr(from, text.find('"', from) - from));
  }
  return values;
}

profile::MachineProfile reference_profile() {
  const auto loaded = profile::load_profile(kSource + "/machine_profiles/bc-table-reference.yaml");
  EXPECT_TRUE(loaded.profile) << format_diagnostics(loaded.errors);
  return loaded.profile.value_or(profile::MachineProfile{});
}

TEST(DryRunReportXml, TheCheckerRejectsWhatIsNotWellFormed) {
  EXPECT_EQ(xml_problem("<a><b x=\"1\"/>t &amp; u</a>"), "");
  EXPECT_NE(xml_problem("<a><b></a>"), "");
  EXPECT_NE(xml_problem("<a x=1/>"), "");
  EXPECT_NE(xml_problem("<a/><b/>"), "");
  EXPECT_NE(xml_problem("<a>&nbsp;</a>"), "");
  EXPECT_NE(xml_problem("<a x=\"1\" x=\"2\"/>"), "");
}

TEST(DryRunReport, Model1FiguresAreWellFormedWithTheirSeriesAndTheSummaryMatchesTheJson) {
  const profile::MachineProfile profile = reference_profile();
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_dry_run_model1";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  host::PlanRequest request;
  request.job = kSource + "/examples/model_1/waypoint";
  request.gcode_out = dir / "out.gcode";
  request.report_out = dir / "report.json";
  request.report_dir = dir / "report";
  request.preview_layers = std::pair<std::size_t, std::size_t>{2, 5};
  std::ostringstream out, err;
  ASSERT_EQ(host::plan_job(profile, request, out, err), 0) << err.str();
  const nlohmann::json report = nlohmann::json::parse(read(dir / "report.json"));

  std::uintmax_t total_bytes = 0;
  std::size_t svgs = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir / "report")) {
    total_bytes += entry.file_size();
    if (entry.path().extension() != ".svg") continue;
    ++svgs;
    EXPECT_EQ(xml_problem(read(entry.path())), "") << entry.path();
  }
  EXPECT_GE(svgs, 9u);
  EXPECT_LT(total_bytes, 10u * 1000u * 1000u);
  RecordProperty("report_bytes", std::to_string(total_bytes));

  // One series per joint, soft limits on the bounded joints, a max velocity on each.
  std::size_t bounded = 0;
  for (const auto& l : profile.limits.joint) bounded += l.continuous ? 0 : 1;
  const std::string positions = read(dir / "report" / "joint_positions.svg");
  EXPECT_EQ(attribute_values(positions, "data-series"),
            (std::vector<std::string>{"X", "Y", "Z", "tilt", "C"}));
  EXPECT_EQ(count(positions, "data-limit=\"min\""), bounded);
  EXPECT_EQ(count(positions, "data-limit=\"max\""), bounded);
  const std::string velocities = read(dir / "report" / "joint_velocities.svg");
  EXPECT_EQ(attribute_values(velocities, "data-series"),
            (std::vector<std::string>{"X", "Y", "Z", "tilt", "C"}));
  EXPECT_EQ(count(velocities, "data-limit=\"max_velocity\""), 5u);
  // Decimated to what a screen shows: at most 2,000 bins, two points each.
  for (const std::string& points : attribute_values(positions, "points")) {
    EXPECT_LE(count(points, ","), 4000u);
  }
  EXPECT_EQ(attribute_values(read(dir / "report" / "tip_speed.svg"), "data-series"),
            (std::vector<std::string>{"tip speed", "extrusion rate"}));
  EXPECT_EQ(count(read(dir / "report" / "layer_time.svg"), "class=\"bar\""),
            report["layers"].get<std::size_t>());
  EXPECT_EQ(count(read(dir / "report" / "c_travel.svg"), "class=\"bar\""),
            report["layers"].get<std::size_t>());
  EXPECT_EQ(count(read(dir / "report" / "deviation_histogram.svg"), "class=\"bar\""),
            report["normal_deviation_histogram"].size());
  for (const char* name : {"preview_tilt.svg", "preview_tool.svg", "preview_layers_tilt.svg"}) {
    const std::string preview = read(dir / "report" / name);
    EXPECT_GT(count(preview, "<polyline"), 0u) << name;
    const auto points = attribute_values(preview, "data-points");
    ASSERT_EQ(points.size(), 1u);
    EXPECT_LE(std::stoul(points[0]), 50000u);
    EXPECT_GT(std::stoul(points[0]), 100u);
  }
  EXPECT_EQ(count(read(dir / "report" / "preview_tilt.svg"), "class=\"legend\""), 10u);

  // index.html: only its own files, nothing from the network, no script.
  const std::string html = read(dir / "report" / "index.html");
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http:"), std::string::npos);
  EXPECT_EQ(html.find("https:"), std::string::npos);
  std::vector<std::string> refs = attribute_values(html, "src");
  for (const auto& r : attribute_values(html, "href")) refs.push_back(r);
  EXPECT_GE(refs.size(), 11u);
  for (const std::string& ref : refs) {
    EXPECT_EQ(ref.find('/'), std::string::npos) << ref;
    EXPECT_EQ(ref.find(':'), std::string::npos) << ref;
    EXPECT_TRUE(std::filesystem::exists(dir / "report" / ref)) << ref;
  }
  // The summary's numbers are the JSON report's.
  const std::vector<std::string> key_names = attribute_values(html, "data-key");
  const std::vector<std::string> key_values = attribute_values(html, "data-value");
  ASSERT_EQ(key_names.size(), key_values.size() + 1);  // underruns has no number
  EXPECT_EQ(key_names.back(), "underruns");
  std::size_t keys = 0;
  for (std::size_t k = 0; k < key_values.size(); ++k) {
    const std::string& key = key_names[k];
    const double value = std::stod(key_values[k]);
    const auto dot = key.find('.');
    const nlohmann::json& expected =
        dot == std::string::npos ? report[key] : report[key.substr(0, dot)][key.substr(dot + 1)];
    ASSERT_TRUE(expected.is_number()) << key;
    EXPECT_DOUBLE_EQ(value, expected.get<double>()) << key;
    ++keys;
  }
  EXPECT_EQ(keys, 8u);
  EXPECT_NE(html.find("underruns"), std::string::npos);
  EXPECT_NE(html.find("n/a (planned only"), std::string::npos);
}

// A C bounded to ±200° on a ring printed three times round: the plan breaks, travels to
// unwind C, and goes on. The trajectory CSV shows when: the unwinding travel is the run of
// samples without extrusion in which C turns by more than 90°; the marker must be there.
TEST(DryRunReport, AKnownBreakIsMarkedAtItsTime) {
  profile::MachineProfile profile = reference_profile();
  profile.limits[motion::Joint::c] =
      motion::JointLimits{-200.0 * kDeg, 200.0 * kDeg, false, 90.0 * kDeg, 900.0 * kDeg};
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_dry_run_break";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "job");
  {
    std::ofstream ring(dir / "job" / "1.txt");
    ring.precision(9);
    const double tilt = 20.0 * kDeg;
    for (int i = 0; i <= 3 * 120; ++i) {
      const double a = 2.0 * std::numbers::pi * i / 120;
      ring << (20.0 * std::cos(a)) << ' ' << (20.0 * std::sin(a)) << " 0.4 "
           << (std::sin(tilt) * std::cos(a)) << ' ' << (std::sin(tilt) * std::sin(a)) << ' '
           << (std::cos(tilt)) << '\n';
    }
  }
  host::PlanRequest request;
  request.job = dir / "job";
  request.gcode_out = dir / "out.gcode";
  request.report_out = dir / "report.json";
  request.report_dir = dir / "report";
  request.trajectory_out = dir / "trajectory.csv";
  std::ostringstream out, err;
  ASSERT_EQ(host::plan_job(profile, request, out, err), 0) << err.str();
  const nlohmann::json report = nlohmann::json::parse(read(dir / "report.json"));
  const std::size_t breaks = report["breaks"].get<std::size_t>();
  ASSERT_GE(breaks, 1u);

  // The unwinding travels from the trajectory.
  std::ifstream csv(dir / "trajectory.csv");
  std::string line;
  std::getline(csv, line);
  std::vector<std::array<double, 8>> rows;
  while (std::getline(csv, line)) {
    std::array<double, 8> r{};
    std::istringstream in(line);
    char comma = 0;
    for (std::size_t k = 0; k < r.size(); ++k) {
      in >> r[k];
      if (k + 1 < r.size()) in >> comma;
    }
    rows.push_back(r);
  }
  std::vector<double> unwinds;
  for (std::size_t i = 0; i + 1 < rows.size();) {
    if (std::abs(rows[i + 1][6] - rows[i][6]) > 1e-7) {
      ++i;
      continue;
    }
    std::size_t j = i;
    double c_lo = rows[i][5], c_hi = rows[i][5];
    while (j + 1 < rows.size() && std::abs(rows[j + 1][6] - rows[j][6]) <= 1e-7) {
      ++j;
      c_lo = std::min(c_lo, rows[j][5]);
      c_hi = std::max(c_hi, rows[j][5]);
    }
    if (c_hi - c_lo > 90.0) unwinds.push_back(rows[i][0]);
    i = j + 1;
  }
  ASSERT_EQ(unwinds.size(), breaks);

  const std::string svg = read(dir / "report" / "joint_positions.svg");
  EXPECT_EQ(xml_problem(svg), "");
  const double bin_s = std::stod(attribute_values(svg, "data-bin-s").at(0));
  std::vector<double> marked;
  const std::vector<std::string> kinds = attribute_values(svg, "data-marker");
  const std::vector<std::string> times = attribute_values(svg, "data-t");
  ASSERT_EQ(kinds.size(), times.size());
  for (std::size_t k = 0; k < kinds.size(); ++k)
    if (kinds[k] == "break") marked.push_back(std::stod(times[k]));
  ASSERT_EQ(marked.size(), breaks);
  for (std::size_t k = 0; k < breaks; ++k) {
    EXPECT_NEAR(marked[k], unwinds[k], bin_s + request.trajectory_step_s) << "break " << k;
  }
  // And the warnings table names the layer's breaks.
  const std::string html = read(dir / "report" / "index.html");
  EXPECT_NE(html.find("<td>breaks</td>"), std::string::npos);
}

// The native demo changes tool once: one tool-change marker (the first selection is not one),
// support bars in the time per layer, and the support preview colour.
TEST(DryRunReport, ToolChangesAreMarkedAndSupportIsColoured) {
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_dry_run_native";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  host::PlanRequest request;
  request.job = kSource + "/examples/native_demo";
  request.gcode_out = dir / "out.gcode";
  request.report_out = dir / "report.json";
  request.report_dir = dir / "report";
  request.view_azimuth_deg = 120.0;
  request.view_elevation_deg = 60.0;
  std::ostringstream out, err;
  ASSERT_EQ(host::plan_job(reference_profile(), request, out, err), 0) << err.str();
  const nlohmann::json report = nlohmann::json::parse(read(dir / "report.json"));
  ASSERT_EQ(report["tool_changes"], 1);
  const std::string positions = read(dir / "report" / "joint_positions.svg");
  EXPECT_EQ(count(positions, "data-marker=\"tool_change\""), 1u);
  EXPECT_GT(count(read(dir / "report" / "layer_time.svg"), "fill=\"#ff7f0e\"><title>"), 0u);
  const std::string preview = read(dir / "report" / "preview_tool.svg");
  EXPECT_EQ(xml_problem(preview), "");
  EXPECT_GT(count(preview, "data-class=\"1\""), 0u) << "support paths";
  EXPECT_GT(count(preview, "data-class=\"0\""), 0u) << "model paths";
  EXPECT_NE(preview.find("azimuth 120°, elevation 60°"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir / "report" / "preview_layers_tilt.svg"));
}

TEST(DryRunReport, ASeriesDoublesItsBinsAndKeepsTheEnvelope) {
  host::DecimatedSeries series(2000, 0.5);
  for (int i = 0; i < 100000; ++i) series.add(0.1 * i, i % 7);
  EXPECT_LE(series.bins().size(), 2000u);
  EXPECT_DOUBLE_EQ(series.bin_s(), 8.0);  // 0.5 s doubled until 10,000 s fit in 2,000 bins
  for (const auto& bin : series.bins()) {
    ASSERT_TRUE(bin.used);
    EXPECT_EQ(bin.min, 0.0);
    EXPECT_EQ(bin.max, 6.0);
  }
}

// Many moves, small bounds: what is kept stays within them, whatever the job's size.
TEST(DryRunReport, MemoryStaysBoundedForALongJob) {
  const profile::MachineProfile profile = reference_profile();
  host::DryRunOptions options;
  options.max_bins = 100;
  options.max_points = 500;
  options.max_markers = 20;
  host::DryRunRecorder recorder(profile, options);
  planner::Layer layer;
  layer.name = "1";
  layer.file = "1.txt";
  recorder.layer_started(layer);
  for (int i = 0; i < 200000; ++i) {
    planner::Move m;
    m.kind = i % 1000 == 0 ? planner::MoveKind::travel : planner::MoveKind::print;
    m.after_break = i % 1000 == 0;
    m.end.linear_mm = {20.0 * std::cos(i * 0.01), 20.0 * std::sin(i * 0.01), 40.0 + i * 1e-4};
    m.end.c_rad = i * 0.01;
    m.tip_length_mm = 0.2;
    m.extrusion_mm = 0.01;
    m.duration_s = 0.01;
    m.singular = i % 100 < 10;
    recorder.move(m);
  }
  const auto dir = std::filesystem::temp_directory_path() / "trunnion_dry_run_bounded";
  std::filesystem::remove_all(dir);
  host::PlanRequest request;
  request.job = "synthetic";
  request.gcode_out = "synthetic.gcode";
  host::PlanOutcome outcome;
  outcome.time_s = recorder.time_s();
  std::string error;
  ASSERT_TRUE(recorder.write(dir, request, outcome, error)) << error;
  const std::string positions = read(dir / "joint_positions.svg");
  EXPECT_EQ(xml_problem(positions), "");
  for (const std::string& points : attribute_values(positions, "points"))
    EXPECT_LE(count(points, ","), 200u);
  const auto kinds = attribute_values(positions, "data-marker");
  EXPECT_LE(std::count(kinds.begin(), kinds.end(), "break"), 21);
  EXPECT_GE(std::count(kinds.begin(), kinds.end(), "break"), 10);
  EXPECT_LE(std::count(kinds.begin(), kinds.end(), "singular"), 21);
  const std::string preview = read(dir / "preview_tilt.svg");
  EXPECT_EQ(xml_problem(preview), "");
  EXPECT_LE(std::stoul(attribute_values(preview, "data-points").at(0)), 500u);
  EXPECT_GE(std::stoul(attribute_values(preview, "data-points").at(0)), 200u);
  EXPECT_GT(std::stoul(attribute_values(preview, "data-stride").at(0)), 100u);
}

}  // namespace
}  // namespace trunnion
