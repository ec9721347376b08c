# The calibration report: its figures and page (unit), and the page in a real browser (headless
# Chromium from Debian) with the daemon writing it after a calibration of the simulated cell.
if(TARGET handeye_report AND TARGET handeye_cli)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs)
  handeye_add_test(report_tests
    SOURCES report_test.cpp
    LIBS handeye::report handeye::cli handeye::io nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs
    LABELS unit)
  target_include_directories(report_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
if(TARGET handeye_report AND TARGET handeyed AND TARGET handeye-sim)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs)
  handeye_add_test(report_browser_tests
    SOURCES report_browser_test.cpp
    LIBS handeye::io nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs
    LABELS system
    RESOURCE_LOCK gige_loopback)
  target_include_directories(report_browser_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  add_dependencies(report_browser_tests handeyed handeyectl handeye-sim)
endif()
