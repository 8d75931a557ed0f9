# Board protocols over hal byte streams: the line and grbl streamers and their sessions,
# configured from a machine profile. Above hal, gcode and machine_profiles.
trunnion_library(trunnion_drivers
  SOURCES marlin_reply.cpp line_streamer.cpp link_session.cpp stream_session.cpp board_profile.cpp
          grbl_streamer.cpp grbl_session.cpp gpio_devices.cpp
  DEPENDS trunnion_hal trunnion_gcode trunnion_io trunnion_profiles fmt::fmt)
