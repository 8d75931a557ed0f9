# Text in: whole files read by path, lines and the numbers on them, the checked YAML reader
# and `Diagnostic`, the file:line:col error every reader reports. HOT: the number parsing is
# on the planning path.
trunnion_library(trunnion_io HOT
  SOURCES diagnostic.cpp line_numbers.cpp text_file.cpp
  DEPENDS yaml-cpp fmt::fmt)
