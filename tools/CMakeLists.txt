add_executable(trunnion trunnion/main.cpp trunnion/operator_cli.cpp)
target_link_libraries(trunnion PRIVATE trunnion_host CLI11::CLI11)

add_executable(trunnion-simboard trunnion-simboard/main.cpp)
target_link_libraries(trunnion-simboard PRIVATE trunnion_sim CLI11::CLI11)
