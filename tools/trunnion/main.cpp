// trunnion: the command line. Thin: each subcommand parses its options and calls host/.
#include <CLI/CLI.hpp>
#include <iostream>
#include <sstream>

#include "host/kin_command.hpp"
#include "host/plan_command.hpp"
#include "host/profile_command.hpp"
#include "machine_profiles/profile.hpp"

namespace {

// Loads the profile a subcommand was given, or prints why it cannot and returns nullopt.
std::optional<trunnion::profile::MachineProfile> load_or_report(const std::string& path) {
  trunnion::profile::LoadResult result = trunnion::profile::load_profile(path);
  if (!result.profile) std::cerr << trunnion::format_diagnostics(result.errors);
  return std::move(result.profile);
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
  std::string plan_profile;
  trunnion::host::PlanRequest request;
  std::string job, gcode_out, report_out;
  std::vector<double> translation;
  plan->add_option("--profile,-p", plan_profile, "Machine profile")
      ->required()
      ->check(CLI::ExistingFile);
  plan->add_option("job", job,
                   "Native job directory (with job.yaml), waypoint directory or planar G-code "
                   "file (.gcode, .gco, .g)")
      ->required()
      ->check(CLI::ExistingPath);
  plan->add_option("-o,--output", gcode_out, "G-code file to write")->required();
  plan->add_option("--report", report_out, "JSON report to write (docs/plan-report.md)");
  std::string trajectory_out;
  plan->add_option(
      "--trajectory-out", trajectory_out,
      "CSV of the trajectory sampled every --trajectory-step s: t, joints, E, tip speed");
  plan->add_option("--trajectory-step", request.trajectory_step_s,
                   "Sampling step of --trajectory-out, s")
      ->check(CLI::Range(1e-4, 10.0));
  std::string report_dir, preview_layers;
  plan->add_option("--report-dir", report_dir,
                   "Directory for the dry-run report: index.html and SVG figures "
                   "(docs/dry-run-report.md)");
  plan->add_option("--view-azimuth", request.view_azimuth_deg,
                   "Azimuth of the report's 3D preview, deg (default 30)");
  plan->add_option("--view-elevation", request.view_elevation_deg,
                   "Elevation of the report's 3D preview, deg (default 25)")
      ->check(CLI::Range(-90.0, 90.0));
  plan->add_option("--layers", preview_layers,
                   "A:B, layers (0-based print order, inclusive) for an extra preview");
  plan->add_flag("--y-up", request.y_up, "Waypoint files are Y-up: map y' = -z, z' = y");
  plan->add_option("--translate", translation,
                   "Extra placement x y z in mm, added to every waypoint")
      ->expected(3);
  plan->callback([&] {
    auto p = load_or_report(plan_profile);
    if (!p) {
      status = 1;
      return;
    }
    request.job = job;
    request.gcode_out = gcode_out;
    if (!report_out.empty()) request.report_out = report_out;
    if (!trajectory_out.empty()) request.trajectory_out = trajectory_out;
    if (!report_dir.empty()) request.report_dir = report_dir;
    if (!preview_layers.empty()) {
      std::size_t a = 0, b = 0;
      char colon = 0;
      std::istringstream in(preview_layers);
      if (!(in >> a >> colon >> b) || colon != ':' || a > b) {
        std::cerr << "--layers: expected A:B with A <= B, got " << preview_layers << "\n";
        status = 1;
        return;
      }
      request.preview_layers = std::pair{a, b};
    }
    if (translation.size() == 3)
      request.translation_mm = {translation[0], translation[1], translation[2]};
    status = trunnion::host::plan_job(*p, request, std::cout, std::cerr);
  });

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return status;
}
