add_executable(kinematics_bench kinematics_bench.cpp)
target_link_libraries(kinematics_bench PRIVATE trunnion_motion benchmark::benchmark benchmark::benchmark_main)

add_executable(links_bench links_bench.cpp)
target_link_libraries(links_bench PRIVATE trunnion_drivers benchmark::benchmark
                                          benchmark::benchmark_main)
