# Robot-link benchmarks (Google Benchmark): pose reads over loopback Modbus/TCP through the
# driver vs a bare libmodbus loop on the same registers; CAN frames decoded per second.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus>=3.1)

add_executable(handeye_bench_robot bench_robot.cpp)
target_link_libraries(handeye_bench_robot PRIVATE handeye::modbus handeye::can handeye::sim_robot
                      PkgConfig::LIBMODBUS benchmark::benchmark)
target_link_libraries(handeye_bench_robot PRIVATE handeye_build_paths)  # tests/support/build_paths.hpp
handeye_set_warnings(handeye_bench_robot)
