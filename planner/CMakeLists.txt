trunnion_library(trunnion_planner
  SOURCES rotary_path.cpp plan.cpp gcode_writer.cpp
  DEPENDS trunnion_profiles trunnion_motion fmt::fmt)
