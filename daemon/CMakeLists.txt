# The service (handeyed) and its command-line client (handeyectl).

# handeyectl's commands as a library, so tests run them in-process. `import` reads other tools'
# files: YAML with yaml-cpp, OpenCV FileStorage with OpenCV's core, JSON with nlohmann (all PRIVATE).
find_package(yaml-cpp REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core)
add_library(handeye_cli cli/src/commands.cpp cli/src/client.cpp cli/src/image_detector.cpp
                        cli/src/import/document.cpp cli/src/import/conventions.cpp cli/src/import/consistency.cpp
                        cli/src/import/reader_util.cpp cli/src/import/readers_lists.cpp
                        cli/src/import/readers_tools.cpp cli/src/import/import_observe.cpp
                        cli/src/import/import_images.cpp cli/src/import/import_write.cpp cli/src/import/import.cpp)
add_library(handeye::cli ALIAS handeye_cli)
target_include_directories(handeye_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cli/include)
target_include_directories(handeye_cli SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(handeye_cli PUBLIC handeye::core handeye::io
                                  PRIVATE nlohmann_json::nlohmann_json yaml-cpp opencv_core)
handeye_set_warnings(handeye_cli)
if(TARGET handeye_vision)
  target_link_libraries(handeye_cli PRIVATE handeye_vision)
  target_compile_definitions(handeye_cli PRIVATE HANDEYE_HAVE_VISION=1)
endif()

add_executable(handeyectl handeyectl/main.cpp handeyectl/import_command.cpp)
target_link_libraries(handeyectl PRIVATE handeye::cli CLI11::CLI11)
handeye_set_warnings(handeyectl)
install(TARGETS handeyectl RUNTIME DESTINATION bin)

# The calibration procedure: robot, camera and detector interfaces only.
if(TARGET handeye_robot AND TARGET handeye_camera AND TARGET handeye_vision)
  add_library(handeye_procedure procedure/src/procedure.cpp)
  add_library(handeye::procedure ALIAS handeye_procedure)
  target_include_directories(handeye_procedure PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/procedure/include)
  target_link_libraries(handeye_procedure PUBLIC handeye::core handeye::io handeye_robot handeye_camera handeye_vision
                                          PRIVATE spdlog::spdlog)
  handeye_set_warnings(handeye_procedure)
endif()

# The service: configuration, request handling, the control socket; and the handeyed program.
if(TARGET handeye_procedure AND TARGET handeye_modbus)
  find_package(tomlplusplus 3 REQUIRED)
  find_package(Boost 1.74 REQUIRED)
  pkg_check_modules(LIBSYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
  add_library(handeye_service service/src/config.cpp service/src/service.cpp service/src/server.cpp)
  add_library(handeye::service ALIAS handeye_service)
  target_include_directories(handeye_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/service/include)
  target_link_libraries(handeye_service PUBLIC handeye::procedure
                        PRIVATE tomlplusplus::tomlplusplus Boost::boost PkgConfig::LIBSYSTEMD
                                nlohmann_json::nlohmann_json spdlog::spdlog)
  handeye_set_warnings(handeye_service)

  add_executable(handeyed handeyed/main.cpp)
  target_link_libraries(handeyed PRIVATE handeye::service handeye_modbus handeye::can CLI11::CLI11 spdlog::spdlog)
  # Presets: installed next to the program (../share/handeye/presets); run from the build tree,
  # the source tree's.
  target_compile_definitions(handeyed PRIVATE HANDEYE_SOURCE_PRESETS_DIR="${PROJECT_SOURCE_DIR}/config/presets")
  handeye_set_warnings(handeyed)
  install(TARGETS handeyed RUNTIME DESTINATION sbin)
endif()
