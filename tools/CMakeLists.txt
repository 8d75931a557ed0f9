add_executable(trunnion trunnion/main.cpp)
target_link_libraries(trunnion PRIVATE trunnion_host CLI11::CLI11)
