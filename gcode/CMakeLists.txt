# G-code as text: words of a line, the line checksum. Pure, no dependencies of its own.
trunnion_library(trunnion_gcode SOURCES words.cpp)
