handeye_add_test(io_tests
  SOURCES session_test.cpp solve_command_test.cpp real_data_solve_test.cpp
  LIBS handeye::io handeye::cli nlohmann_json::nlohmann_json
  LABELS unit)
add_dependencies(io_tests handeyectl)
target_compile_definitions(io_tests PRIVATE HANDEYECTL_PATH="$<TARGET_FILE:handeyectl>")

# write_file_atomic under SIGKILL at random moments and on a full disk (a private tmpfs; skipped
# where no mount namespace can be had).
handeye_add_test(io_durability_tests
  SOURCES durability_test.cpp
  LIBS handeye::io nlohmann_json::nlohmann_json
  LABELS unit)
