# Detection time per frame (Google Benchmark): a rendered 10 x 10 modified circle grid at
# 640 x 480 and at 2448 x 2048, and a real 640 x 480 view. Targets: 15 ms and 120 ms per frame.
add_executable(bench_vision bench_detection.cpp)
target_link_libraries(bench_vision PRIVATE handeye::vision handeye_sim_camera benchmark::benchmark)
target_link_libraries(bench_vision PRIVATE handeye_build_paths)  # tests/support/build_paths.hpp
handeye_set_warnings(bench_vision)

# Chessboard detection side by side with OpenCV's finders on the same rendered 2 MP and 5 MP frames:
# time per frame, corner error against the renderer's truth, detection rate.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc calib3d)
add_executable(bench_chessboard bench_chessboard.cpp)
target_include_directories(bench_chessboard SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(bench_chessboard PRIVATE handeye::vision handeye_sim_camera benchmark::benchmark
                                               opencv_core opencv_imgproc opencv_calib3d)
handeye_set_warnings(bench_chessboard)

# Trigger-to-frame time over GigE Vision on loopback against the simulated camera.
add_executable(bench_gige bench_gige.cpp)
target_link_libraries(bench_gige PRIVATE handeye::camera handeye_sim_camera benchmark::benchmark)
handeye_set_warnings(bench_gige)
