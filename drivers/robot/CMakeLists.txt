# handeye::robot: the robot-link interface the daemon sees (no third-party types), and the blocking
# calls over it (one timeout rule, an abort flag).
add_library(handeye_robot src/robot.cpp src/blocking.cpp)
add_library(handeye::robot ALIAS handeye_robot)
target_include_directories(handeye_robot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_robot PUBLIC handeye::core)
target_compile_features(handeye_robot PUBLIC cxx_std_20)
handeye_set_warnings(handeye_robot)
