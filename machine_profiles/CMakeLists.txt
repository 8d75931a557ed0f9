trunnion_library(trunnion_profiles HOT
  SOURCES profile_loader.cpp
  DEPENDS trunnion_motion trunnion_io yaml-cpp fmt::fmt)
