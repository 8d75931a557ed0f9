trunnion_library(trunnion_motion
  SOURCES kinematics.cpp trajectory.cpp
  DEPENDS Eigen3::Eigen)
