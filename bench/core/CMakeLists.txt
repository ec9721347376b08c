add_executable(bench_core speed_bench.cpp)
target_link_libraries(bench_core PRIVATE handeye::core benchmark::benchmark)
handeye_set_warnings(bench_core)

# The check of a stored result: detection power against the knock size, false alarms (issue 13).
add_executable(verify_report verify_report.cpp)
target_link_libraries(verify_report PRIVATE handeye::core handeye_build_paths)  # tests/support/synthetic_cells.hpp
handeye_set_warnings(verify_report)

# The accuracy report compares with OpenCV's hand-eye methods: OpenCV is used here only.
find_package(OpenCV QUIET COMPONENTS core calib3d)
if(OpenCV_FOUND)
  add_executable(accuracy_report accuracy_report.cpp)
  target_link_libraries(accuracy_report PRIVATE handeye::core ${OpenCV_LIBS})
  target_include_directories(accuracy_report SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  handeye_set_warnings(accuracy_report)
  # Eye-to-hand: against the Cramer-Rao bound and the same OpenCV methods (opencv_handeye.hpp).
  add_executable(eye_to_hand_report eye_to_hand_report.cpp)
  target_link_libraries(eye_to_hand_report PRIVATE handeye::core ${OpenCV_LIBS})
  target_include_directories(eye_to_hand_report SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  handeye_set_warnings(eye_to_hand_report)
else()
  message(STATUS "OpenCV not found: bench/core/accuracy_report is not built")
endif()

# Real-data report: needs mask detection (vision) through handeyectl's detector.
if(TARGET handeye_cli AND TARGET handeye_vision)
  add_executable(rct_report rct_report.cpp)
  target_link_libraries(rct_report PRIVATE handeye::cli handeye::core handeye::io)
  target_link_libraries(rct_report PRIVATE handeye_build_paths)  # tests/support/build_paths.hpp
  handeye_set_warnings(rct_report)
endif()

# Views to target: fixed plans against the adaptive plan (docs/benchmarks.md).
add_executable(adaptive_report adaptive_report.cpp adaptive_report_bound.cpp)
target_link_libraries(adaptive_report PRIVATE handeye::core handeye_build_paths)  # tests/support/synthetic_cells.hpp
handeye_set_warnings(adaptive_report)

# Arms with restricted rotation: accuracy and coverage for limits.rotation none / about_z (issue 13).
add_executable(restricted_report restricted_report.cpp)
target_link_libraries(restricted_report PRIVATE handeye::core handeye_build_paths)  # tests/support/synthetic_cells.hpp
handeye_set_warnings(restricted_report)
# The camera model choice's significance level against its cost (docs/method.md, the model choice).
add_executable(model_choice_report model_choice_report.cpp)
target_link_libraries(model_choice_report PRIVATE handeye::core)
handeye_set_warnings(model_choice_report)
