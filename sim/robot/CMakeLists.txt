# handeye::sim_robot: simulated robot controller serving Modbus/TCP (libmodbus) on 127.0.0.1,
# and the standalone program handeye-sim-robot.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus>=3.1)
find_package(Threads REQUIRED)

add_library(handeye_sim_robot src/arm_error.cpp src/motion.cpp src/sim_robot.cpp src/sim_can_robot.cpp)
add_library(handeye::sim_robot ALIAS handeye_sim_robot)
target_include_directories(handeye_sim_robot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_sim_robot
  PUBLIC handeye::modbus handeye::can handeye::core
  PRIVATE PkgConfig::LIBMODBUS spdlog::spdlog Threads::Threads)
target_compile_features(handeye_sim_robot PUBLIC cxx_std_20)
handeye_set_warnings(handeye_sim_robot)

add_executable(handeye-sim-robot src/main.cpp)
target_link_libraries(handeye-sim-robot PRIVATE handeye::sim_robot CLI11::CLI11 spdlog::spdlog)
handeye_set_warnings(handeye-sim-robot)
