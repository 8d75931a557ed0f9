# Fuzz targets, one per parser. Each defines LLVMFuzzerTestOneInput. With the `fuzz` preset
# (clang) they are libFuzzer binaries; in ordinary builds they are linked with a replay
# driver and run over their seed corpus as tests, so every build exercises them.
set(TRUNNION_FUZZ_TARGETS profile_fuzz numbers_fuzz waypoint_line_fuzz job_manifest_fuzz
  gcode_job_fuzz marlin_reply_fuzz simboard_line_fuzz grbl_reply_fuzz grbl_board_fuzz
  tet_mesh_fuzz api_request_fuzz host_line_fuzz state_file_fuzz)
# The lowest library each parser lives in, so the fuzz preset compiles only what it fuzzes.
set(TRUNNION_FUZZ_LIBS_profile_fuzz trunnion_profiles)
set(TRUNNION_FUZZ_LIBS_numbers_fuzz trunnion_io)
set(TRUNNION_FUZZ_LIBS_waypoint_line_fuzz trunnion_jobs)
set(TRUNNION_FUZZ_LIBS_job_manifest_fuzz trunnion_jobs)
set(TRUNNION_FUZZ_LIBS_gcode_job_fuzz trunnion_jobs)
set(TRUNNION_FUZZ_LIBS_tet_mesh_fuzz trunnion_jobs)
set(TRUNNION_FUZZ_LIBS_marlin_reply_fuzz trunnion_drivers)
set(TRUNNION_FUZZ_LIBS_grbl_reply_fuzz trunnion_drivers)
set(TRUNNION_FUZZ_LIBS_simboard_line_fuzz trunnion_sim)
set(TRUNNION_FUZZ_LIBS_grbl_board_fuzz trunnion_sim)

if(TRUNNION_FUZZ)
  # `cmake --build --preset fuzz --target fuzzers` builds the fuzz targets and nothing else.
  add_custom_target(fuzzers DEPENDS ${TRUNNION_FUZZ_TARGETS})
endif()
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
  if(DEFINED TRUNNION_FUZZ_LIBS_${target})
    target_link_libraries(${target} PRIVATE ${TRUNNION_FUZZ_LIBS_${target}})
  else()
    target_link_libraries(${target} PRIVATE trunnion_host)
  endif()
endforeach()
