# handeye_camera: cameras behind one interface (handeye/camera/camera.hpp): a directory of
# images, GigE Vision through Aravis (by address only), V4L2 memory-mapped streaming.
# Aravis is PRIVATE and its headers SYSTEM (an imported pkg-config target).
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)

add_library(handeye_camera
  src/camera.cpp
  src/gige_camera.cpp
  src/v4l2_camera.cpp
  src/watched_camera.cpp
)
add_library(handeye::camera ALIAS handeye_camera)
target_include_directories(handeye_camera PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_camera PUBLIC handeye_vision PRIVATE PkgConfig::ARAVIS spdlog::spdlog)
target_compile_features(handeye_camera PUBLIC cxx_std_20)
handeye_set_warnings(handeye_camera)
