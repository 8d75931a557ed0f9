# The lowest library: byte streams and the clock. Only system libraries below it.
trunnion_library(trunnion_hal
  SOURCES clock.cpp descriptor_stream.cpp pty.cpp serial_port.cpp sim_link.cpp
  DEPENDS Boost::headers PkgConfig::LIBSERIALPORT Threads::Threads)

add_subdirectory(sim)
