#pragma once
// Where this build's pieces are, for the tests and benchmarks: the source tree, the test data, the
// build tree, and the programs the tests start. The paths are absolute and differ from one clone to
// the next, so they are defined in one small source file CMake generates per build
// (cmake/build_paths.cmake, library handeye_build_paths) instead of on every compile command: a
// fresh clone's compiles then hit the compiler cache, and only that file is compiled again.
//
// Each macro is a `const char*` (use it as `std::string(HANDEYE_SOURCE_DIR) + "/config"`, never
// glued to a string literal). A program macro is defined only in a build that has the program.

namespace handeye::build_paths {
extern const char* const source_dir;     // the repository
extern const char* const testdata_dir;   // tests/data
extern const char* const binary_dir;     // the build tree's top
extern const char* const handeyed;       // the programs' files in the build tree ("" if not built)
extern const char* const handeyectl;
extern const char* const handeye_sim;
extern const char* const handeye_sim_robot;
extern const char* const kill_shim;      // tests/system/kill_shim.cpp, the library
}  // namespace handeye::build_paths

#define HANDEYE_SOURCE_DIR (::handeye::build_paths::source_dir)
#define HANDEYE_TESTDATA_DIR (::handeye::build_paths::testdata_dir)
#define HANDEYE_BINARY_DIR (::handeye::build_paths::binary_dir)
#define HANDEYED_PATH (::handeye::build_paths::handeyed)
#define HANDEYECTL_PATH (::handeye::build_paths::handeyectl)
#define HANDEYE_SIM_PATH (::handeye::build_paths::handeye_sim)
#define HANDEYE_SIM_ROBOT_EXE (::handeye::build_paths::handeye_sim_robot)
#define HANDEYE_KILL_SHIM_PATH (::handeye::build_paths::kill_shim)
