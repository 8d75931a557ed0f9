trunnion_library(trunnion_motion HOT
  SOURCES kinematics.cpp trajectory.cpp
  DEPENDS Eigen3::Eigen)
