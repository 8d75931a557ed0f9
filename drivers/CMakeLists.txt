# Board protocols over hal byte streams. Above hal (and sim/, for the simulated board's
# profile-based configuration) and machine_profiles.
trunnion_library(trunnion_drivers
  SOURCES marlin_reply.cpp line_streamer.cpp link_session.cpp stream_session.cpp board_profile.cpp
          grbl_streamer.cpp grbl_session.cpp gpio_devices.cpp
  DEPENDS trunnion_hal trunnion_sim trunnion_gcode trunnion_profiles fmt::fmt)
