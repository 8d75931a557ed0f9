# The readers of every input format, from files into values: waypoint directories, native jobs,
# G-code jobs, tet models and fields; the normal repair they share. HOT: a job is read on the
# planning path.
trunnion_library(trunnion_jobs HOT
  SOURCES layer_normals.cpp waypoint_job.cpp native_job.cpp gcode_job.cpp tet_model.cpp
  DEPENDS trunnion_profiles trunnion_io trunnion_motion Eigen3::Eigen yaml-cpp fmt::fmt)
