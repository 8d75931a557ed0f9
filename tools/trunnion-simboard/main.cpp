// trunnion-simboard: the simulated motor board on a pty, for any serial client. Thin: the
// board and its pty live in sim/, the profile's limits come through drivers/.
#include <CLI/CLI.hpp>
#include <iostream>

#include "machine_profiles/profile.hpp"
#include "sim/fault_spec.hpp"
#include "sim/profile_boards.hpp"
#include "sim/pty_board.hpp"

int main(int argc, char** argv) {
  CLI::App app{"trunnion-simboard: a simulated motor board on a pseudo-terminal"};
  std::string link_path, dialect = "marlin", faults, log_path, profile_path;
  unsigned baud = 115200;
  std::uint64_t seed = 1;
  app.add_option("--pty", link_path, "Symlink to create for the pty (clients open this)")
      ->required();
  app.add_option("--dialect", dialect, "Firmware dialect to simulate")
      ->check(CLI::IsMember({"marlin", "reprapfirmware", "grblhal"}));
  app.add_option("--baud", baud, "Baud the board is configured for (a pty carries any)");
  app.add_option("--faults", faults,
                 "Faults: corrupt=R,drop=R,resend=R,lose-ok=R,stall-after=N,reset-after=N,"
                 "disconnect-after=N");
  app.add_option("--log", log_path, "Write one line per executed command here");
  app.add_option("--seed", seed, "Seed of the fault generator");
  app.add_option("--profile", profile_path, "Machine profile for soft limits and acceleration")
      ->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);

  trunnion::sim::PtyBoardOptions options;
  options.link_path = link_path;
  const bool rrf = dialect == "reprapfirmware";
  if (rrf) options.board = trunnion::sim::reprapfirmware_board(options.board);
  if (!profile_path.empty()) {
    trunnion::profile::LoadResult loaded = trunnion::profile::load_profile(profile_path);
    if (!loaded.profile) {
      std::cerr << trunnion::format_diagnostics(loaded.errors);
      return 1;
    }
    options.board = trunnion::sim::board_config(
        *loaded.profile,
        rrf ? trunnion::profile::Dialect::reprapfirmware : trunnion::profile::Dialect::marlin);
    options.grbl = trunnion::sim::grbl_board_config(*loaded.profile);
  }
  const trunnion::sim::FaultSpecResult parsed = trunnion::sim::parse_fault_spec(faults);
  if (!parsed.spec) {
    std::cerr << "trunnion-simboard: --faults: " << parsed.error << '\n';
    return 2;
  }
  // Faults that have no meaning on a dialect are refused, saying which are expected.
  const auto refuse = [](const char* faults, const char* dialect, const char* expected) {
    std::cerr << "trunnion-simboard: --faults: " << faults << " not modelled for --dialect "
              << dialect << "; expected " << expected << '\n';
    return 2;
  };
  if (dialect == "grblhal") {
    options.dialect = trunnion::sim::PtyBoardOptions::Dialect::grblhal;
    // grbl has no resend protocol: it never asks for a line again.
    if (parsed.spec->resend_per_line > 0.0) {
      return refuse("resend is", "grblhal",
                    "corrupt, drop, lose-ok, stall-after, reset-after or disconnect-after");
    }
    options.grbl.faults = *parsed.spec;
    options.grbl.seed = seed;
  }
  if (rrf && (parsed.spec->resend_per_line > 0.0 || parsed.spec->reset_after_lines)) {
    // RepRapFirmware never asks for a line again, and a Duet that resets drops its USB link
    // (use disconnect-after): neither fault has a RepRapFirmware meaning here.
    return refuse("resend and reset-after are", "reprapfirmware",
                  "corrupt, drop, lose-ok, stall-after or disconnect-after");
  }
  options.board.faults = *parsed.spec;
  options.board.seed = seed;
  if (!log_path.empty()) options.log_path = log_path;
  return trunnion::sim::serve_board_on_pty(options, std::cerr);
}
