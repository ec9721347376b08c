# Detection on the real data set, labelling rules and rejections (rendered and edited views),
# chessboards (orientation from the colours, corner accuracy against a bound and cornerSubPix),
# overlays, the renderer, and the accuracy study against the renderer's ground truth. OpenCV is
# linked for the comparison with cornerSubPix.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc)
handeye_add_test(vision_tests
  SOURCES real_data_test.cpp labelling_test.cpp chessboard_test.cpp renderer_test.cpp
          accuracy_test.cpp
  LIBS handeye::vision handeye_sim_camera nlohmann_json::nlohmann_json opencv_core opencv_imgproc
  LABELS unit)
target_include_directories(vision_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
# The chessboard tests look inside the detector's stages (vision/src/detection).
target_include_directories(vision_tests PRIVATE ${PROJECT_SOURCE_DIR}/vision/src)
