# The lowest library for machines: byte streams, GPIO lines and the clock. Only system
# libraries below.
trunnion_library(trunnion_hal
  SOURCES clock.cpp descriptor_stream.cpp pty.cpp serial_port.cpp sim_link.cpp
          gpio.cpp gpiod_chip.cpp sim_gpio.cpp
  DEPENDS Boost::headers PkgConfig::LIBSERIALPORT PkgConfig::LIBGPIOD fmt::fmt Threads::Threads)
