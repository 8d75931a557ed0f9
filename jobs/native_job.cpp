#include "jobs/native_job.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <system_error>
#include <utility>

#include "io/checked_yaml.hpp"
#include "io/line_numbers.hpp"
#include "io/text_file.hpp"

namespace trunnion::planner {
namespace {

using checked_yaml::Range;
using checked_yaml::Reporter;
using checked_yaml::Section;

constexpr std::string_view kManifestName = "job.yaml";
const Range kBeadSize{0.0, 10.0, true};
constexpr std::string_view kLineForm = "'x y z nx ny nz [w=<mm>] [h=<mm>] [travel]'";

Diagnostic located(std::string_view file, const YAML::Mark& mark, std::string message) {
  return Diagnostic{std::string(file), mark.line >= 0 ? mark.line + 1 : 0,
                    mark.column >= 0 ? mark.column + 1 : 0, std::move(message)};
}

void read_layer_entry(Section& s, std::string_view source_name, const JobManifest& job,
                      JobManifest::LayerEntry& entry) {
  entry.file = s.text("file", "", true);
  entry.location = located(source_name, s.value_mark("file"), "");
  if (!entry.file.empty()) {
    const std::filesystem::path file(entry.file);
    bool escapes = file.is_absolute();
    for (const auto& part : file) escapes = escapes || part == "..";
    if (escapes) {
      s.reporter().error(s.value_mark("file"),
                         fmt::format("'{}' is '{}', expected a path inside the job directory",
                                     s.child_path("file"), entry.file));
    }
  }
  entry.tool = s.choice<Tool>("tool", {{"model", Tool::model}, {"support", Tool::support}}, false)
                   .value_or(Tool::model);
  entry.width_mm = s.number("width", job.default_width_mm, kBeadSize);
  entry.height_mm = s.number("height", job.default_height_mm, kBeadSize);
  s.finish();
}

void read_manifest(Section& root, std::string_view source_name, JobManifest& job) {
  root.choice<bool>("format", {{"trunnion-job", true}}, true);
  root.choice<int>("version", {{"1", 1}}, true);
  job.name = root.text("name", "", true);
  job.y_up = root.choice<bool>("frame", {{"z-up", false}, {"y-up", true}}, false).value_or(false);
  root.choice<bool>("units", {{"mm", true}}, false);

  Section defaults = root.child("defaults", false);
  job.default_width_mm = defaults.number("width", 0.0, kBeadSize);
  job.default_height_mm = defaults.number("height", 0.0, kBeadSize);
  defaults.finish();

  const auto layers = root.take("layers", true);
  if (layers) {
    if (!layers->IsSequence() || layers->size() == 0) {
      root.reporter().error(root.value_mark("layers"),
                            "'layers' must be a non-empty list of {file, tool} entries");
    } else {
      for (std::size_t i = 0; i < layers->size(); ++i) {
        const YAML::Node element = (*layers)[i];
        Section entry_section(root.reporter(), std::optional<YAML::Node>(element),
                              fmt::format("layers[{}]", i), element.Mark());
        JobManifest::LayerEntry entry;
        read_layer_entry(entry_section, source_name, job, entry);
        job.layers.push_back(std::move(entry));
      }
    }
  }
  root.finish();
}

}  // namespace

ManifestResult parse_job_manifest(std::string_view yaml_text, std::string_view source_name) {
  Reporter reporter(source_name, "the job manifest");
  YAML::Node document;
  try {
    document = YAML::Load(std::string(yaml_text));
  } catch (const YAML::Exception& e) {
    reporter.error(e.mark, "not valid YAML: " + e.msg);
    return ManifestResult{std::nullopt, std::move(reporter.errors())};
  }
  YAML::Mark start;
  start.line = 0;
  start.column = 0;
  if (!document.IsMap()) {
    reporter.error(document.Mark().line >= 0 ? document.Mark() : start,
                   "a job manifest must be a YAML mapping with at least format, version, name "
                   "and layers");
    return ManifestResult{std::nullopt, std::move(reporter.errors())};
  }
  JobManifest job;
  Section root(reporter, std::optional<YAML::Node>(document), "", start);
  read_manifest(root, source_name, job);
  if (!reporter.errors().empty()) return ManifestResult{std::nullopt, std::move(reporter.errors())};
  return ManifestResult{std::move(job), {}};
}

bool parse_native_layer(std::string_view text, const JobManifest& manifest,
                        const JobManifest::LayerEntry& entry, Layer& layer,
                        std::vector<Diagnostic>& errors) {
  layer.waypoints.clear();
  layer.repaired_normals = 0;
  layer.flipped_normals = 0;
  const std::string file = layer.file.string();
  const std::size_t errors_before = errors.size();

  for_each_line(text, [&](std::string_view line, int number) {
    if (is_blank_or_comment(line)) return;
    const auto fail = [&](std::string_view field, std::string message) {
      const int column = static_cast<int>(field.data() - line.data()) + 1;
      errors.push_back(Diagnostic{file, number, field.empty() ? 0 : column, std::move(message)});
    };
    std::size_t position = 0;
    double v[6] = {};
    for (int k = 0; k < 6; ++k) {
      const auto field = next_field(line, position);
      if (!field) {
        fail({}, fmt::format("expected 6 numbers, found {}; expected {}", k, kLineForm));
        return;
      }
      // Normals may be nan or inf: that is a bad normal, repaired below when it can be.
      const auto value = parse_number(*field, k < 3 ? NonFinite::reject : NonFinite::accept);
      if (!value) {
        fail(*field, fmt::format("'{}' is not a {}number, expected {}", *field,
                                 k < 3 ? "finite " : "", kLineForm));
        return;
      }
      v[k] = *value;
    }
    Waypoint w;
    w.position_mm = {v[0], v[1], v[2]};
    w.normal = {v[3], v[4], v[5]};
    w.width_mm = entry.width_mm;
    w.height_mm = entry.height_mm;
    w.source_line = number;
    while (const auto field = next_field(line, position)) {
      if (*field == "travel") {
        w.travel_before = true;
        continue;
      }
      const bool is_width = field->starts_with("w=");
      if (is_width || field->starts_with("h=")) {
        const auto value = parse_number(field->substr(2));
        if (!value || *value <= 0.0 || *value > kBeadSize.max) {
          fail(*field, fmt::format("'{}' is not a bead {} in mm, expected a number above 0 and up "
                                   "to {}",
                                   *field, is_width ? "width" : "height", kBeadSize.max));
          return;
        }
        (is_width ? w.width_mm : w.height_mm) = *value;
        continue;
      }
      fail(*field, fmt::format("unknown field '{}', expected w=<mm>, h=<mm> or travel", *field));
      return;
    }
    if (manifest.y_up) {
      w.position_mm = y_up_to_z_up(w.position_mm);
      w.normal = y_up_to_z_up(w.normal);
    }
    layer.waypoints.push_back(w);
  });
  if (errors.size() != errors_before) return false;
  if (layer.waypoints.empty()) {
    errors.push_back(Diagnostic{
        file, 0, 0, fmt::format("the layer has no waypoints, expected lines {}", kLineForm)});
    return false;
  }
  layer.waypoints.front().travel_before = true;
  return repair_normals(layer, errors);
}

std::unique_ptr<NativeJob> NativeJob::open(const std::filesystem::path& path,
                                           std::vector<Diagnostic>& errors) {
  std::error_code ec;
  const bool is_directory = std::filesystem::is_directory(path, ec);
  const std::filesystem::path manifest_path = is_directory ? path / kManifestName : path;
  const std::filesystem::path directory = is_directory ? path : path.parent_path();
  std::string text;
  if (!read_text_file(manifest_path, text)) {
    errors.push_back(Diagnostic{manifest_path.string(), 0, 0,
                                fmt::format("cannot read the job manifest, expected a directory "
                                            "with a {} (see docs/job-format.md)",
                                            kManifestName)});
    return nullptr;
  }
  ManifestResult parsed = parse_job_manifest(text, manifest_path.string());
  if (!parsed.manifest) {
    errors.insert(errors.end(), parsed.errors.begin(), parsed.errors.end());
    return nullptr;
  }
  bool all_found = true;
  for (const JobManifest::LayerEntry& entry : parsed.manifest->layers) {
    if (!std::filesystem::is_regular_file(directory / entry.file, ec)) {
      Diagnostic missing = entry.location;
      missing.message = fmt::format("layer file '{}' does not exist in {}, expected a file there",
                                    entry.file, directory.string());
      errors.push_back(std::move(missing));
      all_found = false;
    }
  }
  if (!all_found) return nullptr;
  return std::unique_ptr<NativeJob>(new NativeJob(std::move(*parsed.manifest), directory));
}

bool NativeJob::next(Layer& layer, std::vector<Diagnostic>& errors) {
  if (next_index_ >= manifest_.layers.size()) return false;
  const std::size_t index = next_index_++;
  const JobManifest::LayerEntry& entry = manifest_.layers[index];
  const std::filesystem::path file = directory_ / entry.file;
  layer.name = file.stem().string();
  layer.file = file;
  layer.index = index;
  layer.tool = entry.tool;
  layer.source_layer = static_cast<int>(index);
  layer.source_piece = 0;
  if (!read_text_file(file, text_)) {
    layer.waypoints.clear();
    errors.push_back(Diagnostic{file.string(), 0, 0, "cannot read the layer file"});
    return false;
  }
  return parse_native_layer(text_, manifest_, entry, layer, errors);
}

}  // namespace trunnion::planner
