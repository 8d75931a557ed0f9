trunnion_library(trunnion_profiles HOT
  SOURCES diagnostic.cpp line_numbers.cpp profile_loader.cpp
  DEPENDS trunnion_motion yaml-cpp fmt::fmt)
