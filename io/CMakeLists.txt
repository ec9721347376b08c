# handeye::io: session and result files, and the exports (JSON, YAML and XML stay inside this library).
find_package(yaml-cpp REQUIRED)
find_package(tinyxml2 REQUIRED)
add_library(handeye_io src/session.cpp src/files.cpp src/export.cpp src/check_history.cpp)
add_library(handeye::io ALIAS handeye_io)
target_include_directories(handeye_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_io PUBLIC handeye::core PRIVATE nlohmann_json::nlohmann_json yaml-cpp tinyxml2::tinyxml2)
handeye_set_warnings(handeye_io)
