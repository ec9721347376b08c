# handeye::io: session and result files, and the exports (JSON, YAML and XML stay inside this library).
# handeye::io_json: the pose JSON codec (pose_json.hpp), io's one header with a JSON type, for the code
# that speaks JSON already (the service's protocol, the client, the simulator's truth files).
find_package(yaml-cpp REQUIRED)
find_package(tinyxml2 REQUIRED)
add_library(handeye_io_json src/pose_json.cpp)
add_library(handeye::io_json ALIAS handeye_io_json)
target_include_directories(handeye_io_json PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_io_json PUBLIC handeye::core nlohmann_json::nlohmann_json)
handeye_set_warnings(handeye_io_json)

add_library(handeye_io src/session.cpp src/solve.cpp src/files.cpp src/export.cpp src/check_history.cpp)
add_library(handeye::io ALIAS handeye_io)
target_include_directories(handeye_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(handeye_io PUBLIC handeye::core PRIVATE handeye_io_json nlohmann_json::nlohmann_json yaml-cpp tinyxml2::tinyxml2)
handeye_set_warnings(handeye_io)
