trunnion_library(trunnion_host
  SOURCES profile_command.cpp kin_command.cpp plan_command.cpp sim_command.cpp stream_command.cpp dry_run_report.cpp
          slice_command.cpp
          printer_state.cpp machine_position.cpp api.cpp journal.cpp board_port.cpp daemon.cpp client.cpp virtual_port.cpp
  DEPENDS trunnion_planner trunnion_drivers trunnion_profiles trunnion_motion fmt::fmt nlohmann_json::nlohmann_json)
