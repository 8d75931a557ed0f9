# One place for the compile options every trunnion target shares.
add_library(trunnion_options INTERFACE)
target_compile_options(trunnion_options INTERFACE -Wall -Wextra -Wpedantic -Werror)
target_include_directories(trunnion_options INTERFACE ${PROJECT_SOURCE_DIR})
if(TRUNNION_SANITIZE)
  target_compile_options(trunnion_options INTERFACE -fsanitize=address,undefined -fno-sanitize-recover=all
                                                    -fno-omit-frame-pointer)
  target_link_options(trunnion_options INTERFACE -fsanitize=address,undefined)
endif()
if(TRUNNION_FUZZ)
  # Coverage instrumentation for the code under test; the fuzz targets add the fuzzer main.
  target_compile_options(trunnion_options INTERFACE -fsanitize=fuzzer-no-link,address,undefined)
  target_link_options(trunnion_options INTERFACE -fsanitize=address,undefined)
endif()

# trunnion_library(NAME [HOT] SOURCES... DEPENDS deps...): one library per folder.
# HOT: the planning pipeline's pure computation (motion/, planner/, the number parsing in
# machine_profiles/), compiled at -O3 and -fno-math-errno in optimised builds: 4 % fewer
# instructions in bench/plan_bench (callgrind) with the same output. No -ffast-math: IEEE
# arithmetic is unchanged; -fno-math-errno only stops libm calls setting errno, which nothing
# reads, so sqrt becomes one instruction with no call for negative arguments.
# Not for the rest: GCC 12 at -O3 gives a false -Wrestrict in std::string's operator+
# (drivers/), which -Werror rejects. Sanitizer and fuzz builds keep their own -O level.
function(trunnion_library name)
  cmake_parse_arguments(ARG "HOT" "" "SOURCES;DEPENDS" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  target_link_libraries(${name} PUBLIC trunnion_options ${ARG_DEPENDS})
  if(ARG_HOT AND NOT TRUNNION_SANITIZE AND NOT TRUNNION_FUZZ)
    target_compile_options(${name} PRIVATE $<$<CONFIG:Release,RelWithDebInfo>:-O3 -fno-math-errno>)
  endif()
endfunction()
