# Fuzz targets, one per parser. Each defines LLVMFuzzerTestOneInput. With the `fuzz` preset
# (clang) they are libFuzzer binaries; in ordinary builds they are linked with a replay
# driver and run over their seed corpus as tests, so every build exercises them.
set(TRUNNION_FUZZ_TARGETS profile_fuzz numbers_fuzz waypoint_line_fuzz job_manifest_fuzz
  gcode_job_fuzz marlin_reply_fuzz simboard_line_fuzz grbl_reply_fuzz
  api_request_fuzz host_line_fuzz)

foreach(target ${TRUNNION_FUZZ_TARGETS})
  string(REPLACE "_fuzz" "" corpus ${target})
  if(TRUNNION_FUZZ)
    add_executable(${target} ${target}.cpp)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  else()
    add_executable(${target} ${target}.cpp replay_main.cpp)
    add_test(NAME fuzz_replay.${corpus}
             COMMAND ${target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${corpus})
  endif()
  target_link_libraries(${target} PRIVATE trunnion_host)
endforeach()
