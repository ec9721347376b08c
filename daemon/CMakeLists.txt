# The service (handeyed) and its command-line client (handeyectl).

# The calibration report: a self-contained HTML page (daemon/report/report.hpp) with uPlot
# (third_party/uplot) and the page's own script and styles embedded at build time.
if(TARGET handeye_vision)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
  file(STRINGS "${PROJECT_SOURCE_DIR}/third_party/uplot/VERSION" HANDEYE_UPLOT_VERSION LIMIT_COUNT 1)
  set(report_assets "${CMAKE_CURRENT_BINARY_DIR}/report_assets.cpp")
  set(uplot_dir "${PROJECT_SOURCE_DIR}/third_party/uplot")
  set(report_assets_dir "${CMAKE_CURRENT_SOURCE_DIR}/report/assets")
  set(report_asset_files "${uplot_dir}/uPlot.iife.min.js" "${uplot_dir}/uPlot.min.css" "${report_assets_dir}/report.js"
                         "${report_assets_dir}/report.css")
  add_custom_command(
    OUTPUT "${report_assets}"
    COMMAND "${CMAKE_COMMAND}" "-DOUTPUT=${report_assets}" -DNAMESPACE=handeye::report::assets
            "-DFILES=uplot_js=${uplot_dir}/uPlot.iife.min.js|uplot_css=${uplot_dir}/uPlot.min.css|report_js=${report_assets_dir}/report.js|report_css=${report_assets_dir}/report.css"
            -P "${PROJECT_SOURCE_DIR}/cmake/embed.cmake"
    DEPENDS ${report_asset_files} "${PROJECT_SOURCE_DIR}/cmake/embed.cmake"
    COMMENT "Embedding uPlot ${HANDEYE_UPLOT_VERSION} and the report's script and styles"
    VERBATIM)
  add_library(handeye_report report/src/report.cpp report/src/page.cpp report/src/sections_result.cpp
                             report/src/sections_views.cpp report/src/page_parts.cpp report/src/report_data.cpp
                             "${report_assets}")
  add_library(handeye::report ALIAS handeye_report)
  target_include_directories(handeye_report PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/report/include)
  target_include_directories(handeye_report SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(handeye_report PUBLIC handeye::core handeye::io handeye_vision
                                       PRIVATE nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)
  target_compile_definitions(handeye_report PRIVATE HANDEYE_VERSION="${PROJECT_VERSION}"
                                                    HANDEYE_UPLOT_VERSION="${HANDEYE_UPLOT_VERSION}")
  handeye_set_warnings(handeye_report)
endif()

# handeyectl's commands as a library, so tests run them in-process. `import` reads other tools'
# files: YAML with yaml-cpp, OpenCV FileStorage with OpenCV's core, JSON with nlohmann (all PRIVATE).
find_package(yaml-cpp REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core)
# The control protocol's error kinds: one header, shared by handeyed's answers and handeyectl.
add_library(handeye_wire INTERFACE)
add_library(handeye::wire ALIAS handeye_wire)
target_include_directories(handeye_wire INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/wire/include)

add_library(handeye_cli cli/src/commands.cpp cli/src/client.cpp cli/src/progress.cpp cli/src/image_detector.cpp cli/src/report_command.cpp
                        cli/src/import/document.cpp cli/src/import/conventions.cpp cli/src/import/consistency.cpp
                        cli/src/import/reader_util.cpp cli/src/import/readers_lists.cpp
                        cli/src/import/readers_tools.cpp cli/src/import/import_observe.cpp
                        cli/src/import/import_images.cpp cli/src/import/import_write.cpp cli/src/import/import.cpp)
add_library(handeye::cli ALIAS handeye_cli)
target_include_directories(handeye_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cli/include)
target_include_directories(handeye_cli SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(handeye_cli PUBLIC handeye::core handeye::io handeye::wire
                                  PRIVATE handeye::io_json nlohmann_json::nlohmann_json yaml-cpp opencv_core)
handeye_set_warnings(handeye_cli)
if(TARGET handeye_vision)
  target_link_libraries(handeye_cli PRIVATE handeye_vision handeye::report)
  target_compile_definitions(handeye_cli PRIVATE HANDEYE_HAVE_VISION=1)
endif()

add_executable(handeyectl handeyectl/main.cpp handeyectl/import_command.cpp)
target_link_libraries(handeyectl PRIVATE handeye::cli handeye::io_json CLI11::CLI11)
handeye_set_warnings(handeyectl)
install(TARGETS handeyectl RUNTIME DESTINATION bin)

# The calibration procedure: robot, camera and detector interfaces only.
if(TARGET handeye_robot AND TARGET handeye_camera AND TARGET handeye_vision)
  add_library(handeye_procedure procedure/src/procedure.cpp procedure/src/check.cpp procedure/src/view_steps.cpp procedure/src/view_sequence.cpp)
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
  add_library(handeye_service service/src/config.cpp service/src/service.cpp service/src/server.cpp service/src/motion_gate.cpp
                            service/src/log_limiter.cpp service/src/report_hook.cpp
                            service/src/commands/table.cpp service/src/commands/access.cpp service/src/commands/status.cpp
                            service/src/commands/stored.cpp service/src/commands/motion.cpp service/src/commands/grab.cpp
                            service/src/commands/calibrate.cpp service/src/commands/verify.cpp)
  add_library(handeye::service ALIAS handeye_service)
  target_include_directories(handeye_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/service/include)
  target_link_libraries(handeye_service PUBLIC handeye::procedure handeye::wire
                        PRIVATE handeye::report handeye::io_json tomlplusplus::tomlplusplus Boost::boost
                                PkgConfig::LIBSYSTEMD nlohmann_json::nlohmann_json spdlog::spdlog)
  handeye_set_warnings(handeye_service)

  add_executable(handeyed handeyed/main.cpp handeyed/source_presets.cpp)
  target_link_libraries(handeyed PRIVATE handeye::service handeye_modbus handeye::can CLI11::CLI11 spdlog::spdlog)
  # Presets: installed next to the program (../share/handeye/presets); run from the build tree,
  # the source tree's. That absolute path is defined for one small file only: a path in a -D
  # defeats the compiler cache for every file it is on (cmake/build_paths.cmake).
  set_source_files_properties(handeyed/source_presets.cpp PROPERTIES
                              COMPILE_DEFINITIONS HANDEYE_SOURCE_PRESETS_DIR="${PROJECT_SOURCE_DIR}/config/presets")
  handeye_set_warnings(handeyed)
  install(TARGETS handeyed RUNTIME DESTINATION sbin)
endif()
