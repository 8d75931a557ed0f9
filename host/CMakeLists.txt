# libedit: line editing and history for `trunnion console` on a terminal (docs/dependencies.md).
pkg_check_modules(LIBEDIT REQUIRED IMPORTED_TARGET libedit)
trunnion_library(trunnion_host
  SOURCES profile_command.cpp kin_command.cpp plan_command.cpp sim_command.cpp stream_command.cpp dry_run_report.cpp
          slice_command.cpp
          printer_state.cpp machine_position.cpp command_checks.cpp api.cpp api_methods.cpp api_server.cpp api_token.cpp text_escape.cpp journal.cpp job_records.cpp job_validation.cpp board_port.cpp board_op.cpp board_link.cpp daemon.cpp daemon_gpio.cpp client.cpp console_terminal.cpp print_command.cpp virtual_port.cpp virtual_port_session.cpp
  DEPENDS trunnion_planner trunnion_slicer trunnion_drivers trunnion_profiles trunnion_motion fmt::fmt nlohmann_json::nlohmann_json
          PkgConfig::LIBEDIT
          # Temporary: `serve --simulate` and `trunnion sim` build their simulated boards here
          # (scripts/check_layers.py names the two files).
          trunnion_sim)
