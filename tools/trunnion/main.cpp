// trunnion: the command line. Thin: each subcommand parses its options and calls host/.
#include <CLI/CLI.hpp>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "drivers/board_profile.hpp"
#include "host/kin_command.hpp"
#include "host/plan_command.hpp"
#include "host/profile_command.hpp"
#include "host/sim_command.hpp"
#include "host/slice_command.hpp"
#include "host/stream_command.hpp"
#include "machine_profiles/profile.hpp"
#include "operator_cli.hpp"

namespace {

// Loads the profile a subcommand was given, or prints why it cannot and returns nullopt.
std::optional<trunnion::profile::MachineProfile> load_or_report(const std::string& path) {
  trunnion::profile::LoadResult result = trunnion::profile::load_profile(path);
  if (!result.profile) std::cerr << trunnion::format_diagnostics(result.errors);
  return std::move(result.profile);
}

// The options `plan` and `sim` share: which profile and job, where the results go.
struct JobOptions {
  std::string profile, job, gcode_out, report_out, trajectory_out, report_dir, preview_layers;
  std::vector<double> translation;
  trunnion::host::PlanRequest request;

  // The request, or nullptr with the problem printed.
  const trunnion::host::PlanRequest* finish() {
    request.job = job;
    request.gcode_out = gcode_out;
    // `--report DIR` is the whole dry-run report; `--report R.json` the JSON alone.
    if (!report_out.empty() && std::filesystem::path(report_out).extension() != ".json") {
      if (!report_dir.empty() && report_dir != report_out) {
        std::cerr << "--report " << report_out << " is a directory; it and --report-dir "
                  << report_dir << " name two places for one report\n";
        return nullptr;
      }
      report_dir = report_out;
      report_out = (std::filesystem::path(report_dir) / "report.json").string();
    }
    if (!report_out.empty()) request.report_out = report_out;
    if (!trajectory_out.empty()) request.trajectory_out = trajectory_out;
    if (!report_dir.empty()) request.report_dir = report_dir;
    if (translation.size() == 3)
      request.translation_mm = {translation[0], translation[1], translation[2]};
    if (!preview_layers.empty()) {
      std::size_t a = 0, b = 0;
      char colon = 0;
      std::istringstream in(preview_layers);
      if (!(in >> a >> colon >> b) || colon != ':' || a > b) {
        std::cerr << "--layers: expected A:B with A <= B, got " << preview_layers << "\n";
        return nullptr;
      }
      request.preview_layers = std::pair{a, b};
    }
    return &request;
  }
};

void add_job_options(CLI::App* command, JobOptions& o, bool output_required) {
  command->add_option("--profile,-p", o.profile, "Machine profile")
      ->required()
      ->check(CLI::ExistingFile);
  command
      ->add_option("job", o.job,
                   "Native job directory (with job.yaml), waypoint directory or planar G-code "
                   "file (.gcode, .gco, .g)")
      ->required()
      ->check(CLI::ExistingPath);
  auto* output = command->add_option("-o,--output", o.gcode_out, "G-code file to write");
  if (output_required) output->required();
  command->add_option("--report", o.report_out,
                      "FILE.json: the JSON report (docs/plan-report.md); any other path: a "
                      "directory for the dry-run report with report.json in it");
  command->add_option(
      "--report-dir", o.report_dir,
      "Directory for the dry-run report: index.html and SVG figures (docs/dry-run-report.md)");
  command->add_option("--view-azimuth", o.request.view_azimuth_deg,
                      "Azimuth of the report's 3D preview, deg (default 30)");
  command
      ->add_option("--view-elevation", o.request.view_elevation_deg,
                   "Elevation of the report's 3D preview, deg (default 25)")
      ->check(CLI::Range(-90.0, 90.0));
  command->add_option("--layers", o.preview_layers,
                      "A:B, layers (0-based print order, inclusive) for an extra preview");
  command->add_flag("--y-up", o.request.y_up, "Waypoint files are Y-up: map y' = -z, z' = y");
  command
      ->add_option("--translate", o.translation,
                   "Extra placement x y z in mm, added to every waypoint")
      ->expected(3);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"trunnion: controller host for multi-axis curved-layer FDM printers"};
  app.require_subcommand(1);
  int status = 0;

  CLI::App* profile = app.add_subcommand("profile", "Machine profiles");
  profile->require_subcommand(1);
  std::vector<std::string> profile_files;
  CLI::App* check =
      profile->add_subcommand("check", "Validate profiles; exit 0 when all are valid");
  check->add_option("files", profile_files, "Profile YAML files")
      ->required()
      ->check(CLI::ExistingFile);
  check->callback([&] {
    status = trunnion::host::check_profiles({profile_files.begin(), profile_files.end()}, std::cout,
                                            std::cerr);
  });

  CLI::App* kin = app.add_subcommand("kin", "Kinematics of a profile as a line filter on stdin");
  kin->require_subcommand(1);
  std::string kin_profile;
  CLI::App* forward = kin->add_subcommand(
      "forward",
      "Read 'X Y Z T C' (mm, deg; T is the tilt joint), print 'x y z nx ny nz' (part frame)");
  CLI::App* inverse = kin->add_subcommand(
      "inverse", "Read 'x y z nx ny nz' (part frame), print both solutions 'X Y Z T C X Y Z T C'");
  for (CLI::App* sub : {forward, inverse}) {
    sub->add_option("--profile,-p", kin_profile, "Machine profile")
        ->required()
        ->check(CLI::ExistingFile);
  }
  forward->callback([&] {
    if (auto p = load_or_report(kin_profile)) {
      status = trunnion::host::kin_forward(*p, std::cin, std::cout, std::cerr);
    } else {
      status = 1;
    }
  });
  inverse->callback([&] {
    if (auto p = load_or_report(kin_profile)) {
      status = trunnion::host::kin_inverse(*p, std::cin, std::cout, std::cerr);
    } else {
      status = 1;
    }
  });

  CLI::App* plan =
      app.add_subcommand("plan", "Plan a curved-layer job into G-code for the profile's board");
  JobOptions plan_options;
  add_job_options(plan, plan_options, true);
  plan->add_option("--trajectory-step", plan_options.request.trajectory_step_s,
                   "Sampling step of --trajectory-out, s")
      ->check(CLI::Range(1e-4, 10.0));
  plan->add_option(
      "--trajectory-out", plan_options.trajectory_out,
      "CSV of the trajectory sampled every --trajectory-step s: t, joints, E, tip speed");
  plan->callback([&] {
    auto p = load_or_report(plan_options.profile);
    const trunnion::host::PlanRequest* request = plan_options.finish();
    status = p && request ? trunnion::host::plan_job(*p, *request, std::cout, std::cerr) : 1;
  });

  CLI::App* sim = app.add_subcommand(
      "sim", "Plan a job and print it on the in-process simulated board, faster than real time");
  JobOptions sim_options;
  add_job_options(sim, sim_options, false);
  trunnion::host::SimRequest sim_request;
  std::string board_log;
  sim->add_option("--board-log", board_log, "The board's log: one line per executed command");
  sim->add_option("--baud", sim_request.baud, "Serial speed of the simulated link (the profile's)");
  sim->callback([&] {
    auto p = load_or_report(sim_options.profile);
    if (!p) {
      status = 1;
      return;
    }
    const trunnion::host::PlanRequest* request = sim_options.finish();
    if (!request) {
      status = 1;
      return;
    }
    sim_request.plan = *request;
    if (!board_log.empty()) sim_request.board_log = board_log;
    status = trunnion::host::simulate_job(*p, sim_request, std::cout, std::cerr);
  });

  CLI::App* slice = app.add_subcommand(
      "slice", "Slice a tetrahedral model along its governing field into a native job");
  trunnion::host::SliceRequest slice_request;
  std::string slice_profile, slice_model, slice_field, slice_out, slice_obj, slice_flip = "auto";
  std::vector<double> slice_translation;
  double rotate_deg[3] = {0.0, 0.0, 0.0};
  double t_min = 0.0, t_max = 0.0, first_layer = 0.0, width = 0.0, infill_angle_deg = 0.0;
  bool keep_position = false, no_infill = false;
  slice->add_option("--profile,-p", slice_profile, "Machine profile")
      ->required()
      ->check(CLI::ExistingFile);
  slice->add_option("model", slice_model, "Tetrahedral model: .tet, or TetGen .node/.ele")
      ->required()
      ->check(CLI::ExistingFile);
  slice->add_option("--field", slice_field, "Governing field, one value per vertex")
      ->required()
      ->check(CLI::ExistingFile);
  slice->add_option("-o,--output", slice_out, "Job directory to write")->required();
  slice->add_option("--layers-obj", slice_obj, "Directory for one OBJ per layer");
  slice->add_flag("--y-up", slice_request.placement.y_up, "The model is Y-up: y' = -z, z' = y");
  slice->add_option("--rotate-x", rotate_deg[0], "Rotation about X after --y-up, deg");
  slice->add_option("--rotate-y", rotate_deg[1], "Rotation about Y, deg");
  slice->add_option("--rotate-z", rotate_deg[2], "Rotation about Z, deg");
  slice
      ->add_option("--flip-field", slice_flip,
                   "auto (the field rises from the platform), yes (max - g) or no")
      ->check(CLI::IsMember({"auto", "yes", "no"}));
  slice->add_flag("--keep-position", keep_position,
                  "Do not centre the model on the platform and put its lowest point at z = 0");
  slice->add_option("--translate", slice_translation, "Extra placement x y z, mm")->expected(3);
  slice->add_option("--t-min", t_min, "Thinnest layer, mm (the profile's min_thickness)")
      ->check(CLI::PositiveNumber);
  slice->add_option("--t-max", t_max, "Thickest layer, mm (the profile's max_thickness)")
      ->check(CLI::PositiveNumber);
  slice->add_option("--first-layer", first_layer, "c: the first layer at g_min + c/2, mm (t_min)")
      ->check(CLI::PositiveNumber);
  slice->add_option("--width", width, "Bead width and path spacing, mm (the profile's)")
      ->check(CLI::PositiveNumber);
  slice->add_option("--contours", slice_request.contours, "Contour-parallel loops per layer")
      ->check(CLI::Range(1, 100));
  slice->add_flag("--no-infill", no_infill, "Contours only");
  slice->add_option("--infill-angle", infill_angle_deg,
                    "Infill direction in XY, deg; turned 90 deg every other layer");
  slice->add_option("--step", slice_request.step_mm, "Waypoint spacing along paths, mm")
      ->check(CLI::Range(0.01, 100.0));
  slice->add_flag("--allow-first-layer-in-air", slice_request.allow_first_layer_in_air,
                  "Write the job even where the first layer is more than t_max above the platform");
  slice->callback([&] {
    auto p = load_or_report(slice_profile);
    if (!p) {
      status = 1;
      return;
    }
    constexpr double kRad = 3.14159265358979323846 / 180.0;
    slice_request.model = slice_model;
    slice_request.field = slice_field;
    slice_request.job_out = slice_out;
    if (!slice_obj.empty()) slice_request.layers_obj = slice_obj;
    slice_request.placement.rotation_rad = {rotate_deg[0] * kRad, rotate_deg[1] * kRad,
                                            rotate_deg[2] * kRad};
    using Flip = trunnion::planner::Placement::FieldFlip;
    slice_request.placement.flip_field = slice_flip == "yes"  ? Flip::yes
                                         : slice_flip == "no" ? Flip::no
                                                              : Flip::automatic;
    slice_request.placement.on_platform = !keep_position;
    if (slice_translation.size() == 3) {
      slice_request.placement.translation_mm = {slice_translation[0], slice_translation[1],
                                                slice_translation[2]};
    }
    if (t_min > 0.0) slice_request.t_min_mm = t_min;
    if (t_max > 0.0) slice_request.t_max_mm = t_max;
    if (first_layer > 0.0) slice_request.first_layer_mm = first_layer;
    if (width > 0.0) slice_request.width_mm = width;
    slice_request.infill = !no_infill;
    slice_request.infill_angle_rad = infill_angle_deg * kRad;
    status = trunnion::host::slice_model(*p, slice_request, std::cout, std::cerr);
  });

  CLI::App* stream =
      app.add_subcommand("stream",
                         "Stream a G-code file to the board; exit 0 when every line was "
                         "acknowledged");
  std::string stream_profile, stream_dialect, stream_port, stream_file;
  unsigned stream_baud = 0;
  stream->add_option("--profile,-p", stream_profile, "Machine profile")
      ->required()
      ->check(CLI::ExistingFile);
  stream->add_option("--dialect", stream_dialect, "Board dialect (the profile's unless given)")
      ->check(CLI::IsMember({"marlin", "reprapfirmware", "grblhal", "klipper"}));
  stream->add_option("--port", stream_port, "Serial port (the profile's unless given)");
  stream->add_option("--baud", stream_baud, "Baud rate (the profile's unless given)");
  double stream_timeout = 5.0;
  stream
      ->add_option("--reply-timeout", stream_timeout,
                   "Seconds of silence before poking the board with M105 (3 pokes, then give up)")
      ->check(CLI::PositiveNumber);
  bool stream_homed = false;
  stream->add_flag("--homed", stream_homed,
                   "The board was homed before: moves need no G28 in the file first");
  stream->add_option("file", stream_file, "G-code file")->required()->check(CLI::ExistingFile);
  stream->callback([&] {
    auto p = load_or_report(stream_profile);
    if (!p) {
      status = 1;
      return;
    }
    trunnion::host::StreamRequest stream_request;
    stream_request.gcode = stream_file;
    stream_request.homed = stream_homed;
    stream_request.streamer = trunnion::drivers::streamer_config(*p);
    stream_request.grbl = trunnion::drivers::grbl_streamer_config(*p);
    stream_request.grbl.settings_needed = trunnion::drivers::grbl_settings_needed(*p);
    stream_request.streamer.reply_timeout_s = stream_timeout;
    stream_request.grbl.reply_timeout_s = stream_timeout;
    if (!stream_port.empty()) stream_request.port = stream_port;
    if (stream_baud != 0) stream_request.baud = stream_baud;
    if (stream_dialect == "marlin") stream_request.dialect = trunnion::profile::Dialect::marlin;
    if (stream_dialect == "reprapfirmware")
      stream_request.dialect = trunnion::profile::Dialect::reprapfirmware;
    if (stream_dialect == "grblhal") stream_request.dialect = trunnion::profile::Dialect::grblhal;
    if (stream_dialect == "klipper") stream_request.dialect = trunnion::profile::Dialect::klipper;
    status = trunnion::host::stream_gcode(*p, stream_request, std::cerr);
  });

  add_operator_commands(app, status);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return status;
}
