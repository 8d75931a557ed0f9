add_executable(kinematics_bench kinematics_bench.cpp)
target_link_libraries(kinematics_bench PRIVATE trunnion_motion benchmark::benchmark benchmark::benchmark_main)

add_executable(collision_bench collision_bench.cpp)
target_link_libraries(collision_bench PRIVATE trunnion_planner benchmark::benchmark benchmark::benchmark_main)
target_compile_definitions(collision_bench PRIVATE TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(plan_bench plan_bench.cpp)
target_link_libraries(plan_bench PRIVATE trunnion_planner benchmark::benchmark benchmark::benchmark_main)
target_compile_definitions(plan_bench PRIVATE TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(links_bench links_bench.cpp)
target_link_libraries(links_bench PRIVATE trunnion_drivers trunnion_sim benchmark::benchmark
                                          benchmark::benchmark_main)

# A distribution, not a Google Benchmark figure: each trial is one edge.
add_executable(estop_latency_bench estop_latency_bench.cpp)
target_link_libraries(estop_latency_bench PRIVATE trunnion_host)
target_compile_definitions(estop_latency_bench PRIVATE TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_executable(slice_bench slice_bench.cpp)
target_link_libraries(slice_bench PRIVATE trunnion_host benchmark::benchmark benchmark::benchmark_main)
target_compile_definitions(slice_bench PRIVATE TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# One-shot: a 1 M-waypoint job on the daemon, time to the first motion and memory held.
add_executable(serve_start_bench serve_start_bench.cpp)
target_link_libraries(serve_start_bench PRIVATE trunnion_host)
target_compile_definitions(serve_start_bench PRIVATE TRUNNION_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
