# handeye::sim_camera: the mask as a simulated camera sees it (renderer with ground truth) and a
# GigE Vision camera on loopback serving rendered frames (Aravis fake camera), and the frames of a
# still scene prepared ahead (still_scene_frames.hpp).
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc)
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)

add_library(handeye_sim_camera
  src/renderer.cpp
  src/gige_camera.cpp
  src/still_scene_frames.cpp
)
add_library(handeye::sim_camera ALIAS handeye_sim_camera)
target_include_directories(handeye_sim_camera PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(handeye_sim_camera SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(handeye_sim_camera
  PUBLIC handeye_vision handeye::core
  PRIVATE handeye::io_json opencv_core opencv_imgproc nlohmann_json::nlohmann_json PkgConfig::ARAVIS)
target_compile_features(handeye_sim_camera PUBLIC cxx_std_20)
handeye_set_warnings(handeye_sim_camera)
if(HANDEYE_SANITIZE MATCHES "thread")
  # The renderer is pure arithmetic; instrumented it would take seconds a frame and prove nothing,
  # and OpenCV's thread pool (oneTBB, uninstrumented) synchronises where TSan cannot see: serial.
  set_source_files_properties(src/renderer.cpp PROPERTIES COMPILE_OPTIONS "-fno-sanitize=thread"
                                                          COMPILE_DEFINITIONS HANDEYE_RENDER_SERIAL)
endif()

# handeye-sim-camera: serves a rendered mask (or a PNG) as a GigE Vision camera on 127.0.0.1 for a
# bounded time.
add_executable(handeye-sim-camera src/main.cpp)
target_link_libraries(handeye-sim-camera PRIVATE handeye_sim_camera CLI11::CLI11)
handeye_set_warnings(handeye-sim-camera)
