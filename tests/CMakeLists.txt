if(TRUNNION_TESTS)
  find_package(GTest REQUIRED)
  include(GoogleTest)

  add_executable(trunnion_unit_tests
    kinematics_test.cpp
    reference_gcode_test.cpp
    profile_test.cpp
    kin_command_test.cpp
    waypoint_job_test.cpp
    native_job_test.cpp
    gcode_job_test.cpp
    plan_replay_test.cpp
    plan_test.cpp
    collision_test.cpp
    huge_pages_test.cpp
    trajectory_test.cpp
    links_streamer_test.cpp
    links_board_test.cpp
    board_planner_test.cpp
    links_end_to_end_test.cpp
    links_pty_test.cpp
    grbl_streamer_test.cpp
    links_gpio_test.cpp
    links_grbl_board_test.cpp
    links_grbl_wire_test.cpp
    links_grbl_faults_test.cpp
    links_grbl_replay_test.cpp
    links_rrf_test.cpp
    links_exactly_once_test.cpp
    dry_run_report_test.cpp
    slice_test.cpp
    klipper_test.cpp)
  target_link_libraries(trunnion_unit_tests PRIVATE trunnion_host GTest::gtest GTest::gtest_main
                                            nlohmann_json::nlohmann_json)
  target_compile_definitions(trunnion_unit_tests PRIVATE
    TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    TRUNNION_SIMBOARD="$<TARGET_FILE:trunnion-simboard>"
    TRUNNION_CLI="$<TARGET_FILE:trunnion>")
  add_dependencies(trunnion_unit_tests trunnion-simboard trunnion)
  gtest_discover_tests(trunnion_unit_tests DISCOVERY_TIMEOUT 60)

  # The daemon (trunnion serve): its pure parts, over its socket, and after a kill -9.
  add_executable(trunnion_serve_tests serve_logic_test.cpp command_checks_test.cpp api_methods_test.cpp
                                      virtual_port_session_test.cpp job_records_test.cpp
                                      serve_socket_test.cpp
                                      serve_recovery_test.cpp serve_tcp_test.cpp
                                      serve_console_test.cpp serve_robust_test.cpp serve_client_test.cpp
                                      print_standalone_test.cpp serve_gpio_test.cpp
                                      serve_grbl_test.cpp)
  target_link_libraries(trunnion_serve_tests PRIVATE trunnion_host GTest::gtest GTest::gtest_main
                                             nlohmann_json::nlohmann_json)
  target_compile_definitions(trunnion_serve_tests PRIVATE
    TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    TRUNNION_SIMBOARD="$<TARGET_FILE:trunnion-simboard>"
    TRUNNION_CLI="$<TARGET_FILE:trunnion>")
  add_dependencies(trunnion_serve_tests trunnion-simboard trunnion)
  # GCC 12 warns falsely inside <regex> (the std::function in its NFA states) at the sanitizer
  # build's -O1; this test uses std::regex for OctoPrint's own M114 pattern.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    set_source_files_properties(command_checks_test.cpp PROPERTIES COMPILE_OPTIONS
                                -Wno-maybe-uninitialized)
  endif()
  # The recovery matrix (tests/serve_recovery_test.cpp) runs a job on a board in wall time per
  # case: label `slow` (`ctest -LE slow` leaves it out), still in the default run.
  gtest_discover_tests(trunnion_serve_tests DISCOVERY_TIMEOUT 60
                       TEST_FILTER "-M/ServeRecoveryMatrix.*")
  gtest_discover_tests(trunnion_serve_tests DISCOVERY_TIMEOUT 60
                       TEST_FILTER "M/ServeRecoveryMatrix.*" PROPERTIES LABELS slow)

  # The include graph against the layer table of docs/architecture.md.
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  add_test(NAME layers.includes
           COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_layers.py
                   ${PROJECT_SOURCE_DIR})
  add_test(NAME layers.self_test
           COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_layers.py --self-test
                   ${PROJECT_SOURCE_DIR})

  # The executable itself: exit codes and messages as a user sees them.
  add_test(NAME cli.profile_check_shipped
           COMMAND trunnion profile check
                   ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${PROJECT_SOURCE_DIR}/machine_profiles/ac-table-trt.yaml
                   ${PROJECT_SOURCE_DIR}/machine_profiles/head-table.yaml
                   ${PROJECT_SOURCE_DIR}/machine_profiles/cartesian.yaml)
  add_test(NAME cli.profile_check_rejects_bad
           COMMAND trunnion profile check ${CMAKE_CURRENT_SOURCE_DIR}/data/profiles/several_errors.yaml)
  set_tests_properties(cli.profile_check_rejects_bad PROPERTIES WILL_FAIL TRUE)
  add_test(NAME cli.help COMMAND trunnion --help)
  add_test(NAME cli.kin_lines
           COMMAND ${CMAKE_COMMAND} -DTRUNNION=$<TARGET_FILE:trunnion>
                   -DPROFILE=${PROJECT_SOURCE_DIR}/machine_profiles/ac-table-trt.yaml
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_kin_lines.cmake)
  # The dry-run report from the command line, and a bad --layers.
  add_test(NAME cli.plan_report_dir
           COMMAND trunnion plan --profile ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${PROJECT_SOURCE_DIR}/examples/model_1/waypoint
                   -o ${CMAKE_CURRENT_BINARY_DIR}/cli_report.gcode
                   --report-dir ${CMAKE_CURRENT_BINARY_DIR}/cli_report --layers 2:5
                   --view-azimuth 45 --view-elevation 30)
  add_test(NAME cli.plan_bad_layers
           COMMAND trunnion plan --profile ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${PROJECT_SOURCE_DIR}/examples/model_1/waypoint
                   -o ${CMAKE_CURRENT_BINARY_DIR}/cli_bad.gcode
                   --report-dir ${CMAKE_CURRENT_BINARY_DIR}/cli_bad --layers 5:2)
  set_tests_properties(cli.plan_bad_layers PROPERTIES WILL_FAIL TRUE)
  # The report's SVG files are read by libxml2's parser too, not only by the test's own checker.
  find_program(XMLLINT xmllint REQUIRED)
  add_test(NAME cli.sim_report
           COMMAND ${CMAKE_COMMAND} -DTRUNNION=$<TARGET_FILE:trunnion> -DXMLLINT=${XMLLINT}
                   -DPROFILE=${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   -DJOB=${PROJECT_SOURCE_DIR}/examples/native_demo
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_sim_report.cmake)
  # `trunnion slice` writes a job that `trunnion plan` takes as is.
  add_test(NAME cli.slice_box
           COMMAND trunnion slice --profile ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${CMAKE_CURRENT_SOURCE_DIR}/data/slice/box.tet
                   --field ${CMAKE_CURRENT_SOURCE_DIR}/data/slice/box_field.txt
                   -o ${CMAKE_CURRENT_BINARY_DIR}/cli_slice_box --layers-obj ${CMAKE_CURRENT_BINARY_DIR}/cli_slice_box_obj
                   --t-max 0.8 --contours 2 --infill-angle 30)
  set_tests_properties(cli.slice_box PROPERTIES FIXTURES_SETUP sliced_box)
  add_test(NAME cli.plan_sliced_box
           COMMAND trunnion plan --profile ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${CMAKE_CURRENT_BINARY_DIR}/cli_slice_box -o ${CMAKE_CURRENT_BINARY_DIR}/cli_slice_box.gcode)
  set_tests_properties(cli.plan_sliced_box PROPERTIES FIXTURES_REQUIRED sliced_box)
  # `trunnion slice` refuses a model with a bad tet (tests/slice_test.cpp checks the message).
  add_test(NAME cli.slice_bad_model
           COMMAND trunnion slice --profile ${PROJECT_SOURCE_DIR}/machine_profiles/bc-table-reference.yaml
                   ${CMAKE_CURRENT_SOURCE_DIR}/data/slice/bad_index.tet
                   --field ${CMAKE_CURRENT_SOURCE_DIR}/data/slice/four_values.txt
                   -o ${CMAKE_CURRENT_BINARY_DIR}/cli_slice_bad)
  set_tests_properties(cli.slice_bad_model PROPERTIES WILL_FAIL TRUE)
endif()

add_subdirectory(fuzz)
