trunnion_library(trunnion_planner HOT
  SOURCES collision.cpp rotary_path.cpp
          plan.cpp timing.cpp gcode_writer.cpp huge_pages.cpp
  DEPENDS trunnion_jobs trunnion_profiles trunnion_motion yaml-cpp fmt::fmt)
