# handeyectl import: the convention detection on synthetic data, every layout written from a
# synthetic scene and imported, malformed files, and what a failed import leaves behind.
if(TARGET handeye_sim_camera)
  find_package(OpenCV 4 REQUIRED COMPONENTS core)
  add_library(handeye_import_fixtures STATIC import_fixtures.cpp)
  target_include_directories(handeye_import_fixtures SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(handeye_import_fixtures PUBLIC handeye::cli handeye::core PRIVATE handeye_sim_camera opencv_core)
  handeye_set_warnings(handeye_import_fixtures)

  handeye_add_test(import_tests
    SOURCES import_conventions_test.cpp import_formats_test.cpp import_errors_test.cpp import_eye_to_hand_test.cpp
    LIBS handeye_import_fixtures handeye::cli nlohmann_json::nlohmann_json
    LABELS unit)
  add_dependencies(import_tests handeyectl)
endif()

# handeyectl calibrate's progress display: the bar's text, the terminal writer, and handeyectl
# itself against a scripted daemon on a pseudo-terminal (forkpty, from libutil) and on a pipe.
handeye_add_test(progress_tests
  SOURCES progress_test.cpp
  LIBS handeye::cli nlohmann_json::nlohmann_json util
  LABELS unit)
add_dependencies(progress_tests handeyectl)

# handeyectl's exit status by the kind of handeyed's failed answer (a scripted daemon).
handeye_add_test(exit_status_tests
  SOURCES exit_status_test.cpp
  LIBS handeye::cli nlohmann_json::nlohmann_json
  LABELS unit)
add_dependencies(exit_status_tests handeyectl)
