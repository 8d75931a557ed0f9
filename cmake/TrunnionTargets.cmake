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

# trunnion_library(NAME SOURCES... DEPENDS deps...): one library per folder.
function(trunnion_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPENDS" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  target_link_libraries(${name} PUBLIC trunnion_options ${ARG_DEPENDS})
endfunction()
