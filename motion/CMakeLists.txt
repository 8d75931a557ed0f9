trunnion_library(trunnion_motion
  SOURCES kinematics.cpp
  DEPENDS Eigen3::Eigen)
