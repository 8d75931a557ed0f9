cmake_minimum_required(VERSION 3.25)
project(trunnion VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(TRUNNION_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(TRUNNION_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(TRUNNION_BENCH "Build the benchmarks" ON)
option(TRUNNION_TESTS "Build the tests" ON)
option(TRUNNION_CCACHE "Compile through ccache when it is installed" ON)

# A clean clone (CI, a fresh checkout, another worktree) then reuses the objects an earlier
# build of the same sources made. BASEDIR and NOHASHDIR make the cache key independent of
# where the clone lives; the price is debug info naming the first clone's build directory.
find_program(TRUNNION_CCACHE_PROGRAM ccache)
if(TRUNNION_CCACHE AND TRUNNION_CCACHE_PROGRAM AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${PROJECT_SOURCE_DIR}
                                  CCACHE_NOHASHDIR=1 ${TRUNNION_CCACHE_PROGRAM})
endif()

include(cmake/TrunnionTargets.cmake)

# Debian 12 packages only, see docs/dependencies.md for why each is here.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Boost 1.74 REQUIRED)  # Asio, header-only
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBSERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(LIBGPIOD REQUIRED IMPORTED_TARGET libgpiod>=1.6)

# Libraries, lowest first: dependencies only point down this list.
add_subdirectory(io)
add_subdirectory(gcode)
add_subdirectory(hal)
add_subdirectory(motion)
add_subdirectory(machine_profiles)
add_subdirectory(jobs)
add_subdirectory(slicer)
add_subdirectory(drivers)
add_subdirectory(sim)
add_subdirectory(planner)
add_subdirectory(host)
add_subdirectory(tools)

if(TRUNNION_TESTS OR TRUNNION_FUZZ)
  enable_testing()
  add_subdirectory(tests)
endif()
if(TRUNNION_BENCH AND NOT TRUNNION_FUZZ)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
