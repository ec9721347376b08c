handeye_add_test(io_tests
  SOURCES session_test.cpp eye_to_hand_files_test.cpp solve_test.cpp solve_command_test.cpp result_test.cpp real_data_solve_test.cpp check_history_test.cpp
  LIBS handeye::io handeye::cli nlohmann_json::nlohmann_json
  LABELS unit)
add_dependencies(io_tests handeyectl)

# write_file_atomic under SIGKILL at random moments and on a full disk (a private tmpfs; skipped
# where no mount namespace can be had).
handeye_add_test(io_durability_tests
  SOURCES durability_test.cpp
  LIBS handeye::io nlohmann_json::nlohmann_json
  LABELS unit)

# The exports read back by their ecosystems' readers: OpenCV's FileStorage (and projectPoints),
# yaml-cpp, tinyxml2.
find_package(OpenCV 4 REQUIRED COMPONENTS core calib3d)
find_package(yaml-cpp REQUIRED)
find_package(tinyxml2 REQUIRED)
handeye_add_test(export_tests
  SOURCES export_test.cpp
  LIBS handeye::io opencv_core opencv_calib3d yaml-cpp tinyxml2::tinyxml2 nlohmann_json::nlohmann_json
  LABELS unit)
target_include_directories(export_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# The pose JSON codec (io/pose_json.hpp).
handeye_add_test(io_pose_json_tests SOURCES pose_json_test.cpp LIBS handeye::io_json LABELS unit)
