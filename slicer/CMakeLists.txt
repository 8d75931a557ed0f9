# Tetrahedral models into curved layers and toolpaths (docs/slicing.md). Pure computation: the
# model and field come in as values (jobs/tet_model.hpp reads them). HOT: slicing is as much
# arithmetic as planning.
trunnion_library(trunnion_slicer HOT
  SOURCES tet_mesh.cpp iso_layers.cpp layer_toolpaths.cpp
  DEPENDS trunnion_jobs trunnion_io trunnion_motion Eigen3::Eigen fmt::fmt)
