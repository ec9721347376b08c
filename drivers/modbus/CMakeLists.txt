# handeye::modbus: register codec, TOML register maps and the Modbus/TCP robot driver.
# libmodbus and toml++ stay PRIVATE: no header of this library includes them.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus>=3.1)
find_package(tomlplusplus 3 REQUIRED)
find_package(Threads REQUIRED)

add_library(handeye_modbus
  src/codec.cpp
  src/register_map.cpp
  src/transport.cpp
  src/register_image.cpp
  src/handshake.cpp
  src/modbus_robot.cpp
)
add_library(handeye::modbus ALIAS handeye_modbus)
target_include_directories(handeye_modbus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_modbus
  PUBLIC handeye::robot handeye::core
  PRIVATE PkgConfig::LIBMODBUS tomlplusplus::tomlplusplus spdlog::spdlog Threads::Threads)
target_compile_features(handeye_modbus PUBLIC cxx_std_20)
handeye_set_warnings(handeye_modbus)
