# handeye::vision: images, mask detection and labelling, overlays, the pinhole model and the
# perspective bias of dot centres. OpenCV is PRIVATE: no OpenCV type in a public header.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)

add_library(handeye_vision
  src/image.cpp
  src/detection.cpp
  src/detection/common.cpp
  src/detection/blobs.cpp
  src/detection/grid.cpp
  src/detection/checks.cpp
  src/detection/refinement.cpp
  src/detection/labelling.cpp
  src/detection/dots.cpp
  src/detection/chessboard.cpp
  src/detection/chessboard_corners.cpp
  src/detection/chessboard_refinement.cpp
  src/detection/chessboard_checks.cpp
  src/overlay.cpp
  src/camera_model.cpp
)
add_library(handeye::vision ALIAS handeye_vision)
target_include_directories(handeye_vision PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# OpenCV's headers are SYSTEM so their warnings do not fail the build.
target_include_directories(handeye_vision SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(handeye_vision
  PUBLIC handeye::core
  PRIVATE opencv_core opencv_imgproc opencv_imgcodecs opencv_features2d opencv_calib3d)
target_compile_features(handeye_vision PUBLIC cxx_std_20)
handeye_set_warnings(handeye_vision)
if(HANDEYE_SANITIZE MATCHES "thread")
  # OpenCV's thread pool (oneTBB, uninstrumented) synchronises where TSan cannot see: the chessboard
  # corner fits run serially in that build.
  target_compile_definitions(handeye_vision PRIVATE HANDEYE_VISION_SERIAL)
endif()
