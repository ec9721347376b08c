cmake_minimum_required(VERSION 3.25)
project(handeye VERSION 0.1.0 LANGUAGES CXX)

# Options -------------------------------------------------------------------------------------
option(HANDEYE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(HANDEYE_BUILD_BENCH "Build the benchmarks" ON)
option(HANDEYE_WERROR "Treat warnings as errors" OFF)
option(HANDEYE_FUZZ "Build the libFuzzer targets (clang; see scripts/fuzz.sh)" OFF)
set(HANDEYE_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")

# Compiler cache: the release, fuzzing and sanitizer builds of one machine compile the same sources
# again and again (CI clones afresh each time). With ccache installed (scripts/install-deps.sh) every
# build goes through it, paths taken relative to the clone so that another clone hits the same cache.
option(HANDEYE_CCACHE "Compile through ccache when it is installed" ON)
if(HANDEYE_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  find_program(HANDEYE_CCACHE_PROGRAM ccache)
  if(HANDEYE_CCACHE_PROGRAM)
    set(CMAKE_CXX_COMPILER_LAUNCHER "${CMAKE_COMMAND}" -E env "CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}" CCACHE_NOHASHDIR=1
                                    CCACHE_SLOPPINESS=time_macros "${HANDEYE_CCACHE_PROGRAM}")
  endif()
endif()

# Linker: LLVM's lld when installed. With the compiler cache hitting, a build of unchanged sources
# is mostly linking, and GNU ld takes 18-29 s to link the ASan system test that lld links in 3 s.
option(HANDEYE_LLD "Link with lld when it is installed" ON)
if(HANDEYE_LLD)
  include(CheckLinkerFlag)
  check_linker_flag(CXX -fuse-ld=lld HANDEYE_HAVE_LLD)
  if(HANDEYE_HAVE_LLD)
    add_link_options(-fuse-ld=lld)
  endif()
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type (Release or Debug)" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(GNUInstallDirs)
include(cmake/warnings.cmake)

# Third-party packages (Debian 12; scripts/install-deps.sh installs them) ---------------------
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)

if(HANDEYE_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# Where the real data set lives inside the repository (tests read it from here).
set(HANDEYE_TESTDATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/tests/data")

# Components, in dependency order. Each folder owns its CMakeLists.txt.
foreach(dir core io drivers vision sim daemon)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt")
    add_subdirectory(${dir})
  endif()
endforeach()

if(HANDEYE_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(HANDEYE_FUZZ)
  add_subdirectory(fuzz)
endif()
if(HANDEYE_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt")
    add_subdirectory(bench)
  else()
    message(STATUS "Google Benchmark not found: benchmarks are not built")
  endif()
endif()
if(HANDEYE_BUILD_TESTS OR HANDEYE_BUILD_BENCH)
  include(cmake/build_paths.cmake)  # after every target: it names the programs' files
endif()

# Installation and the Debian package (cpack -G DEB) -------------------------------------------
install(FILES systemd/handeyed.service systemd/handeye-verify.service systemd/handeye-verify.timer DESTINATION lib/systemd/system)
install(FILES systemd/handeye.sysusers DESTINATION lib/sysusers.d RENAME handeye.conf)
install(FILES systemd/handeye.tmpfiles DESTINATION lib/tmpfiles.d RENAME handeye.conf)
install(FILES config/handeyed.toml DESTINATION /etc/handeye)
install(DIRECTORY config/presets/ DESTINATION ${CMAKE_INSTALL_DATADIR}/handeye/presets)
install(FILES README.md docs/method.md docs/formats.md docs/daemon.md docs/robot-links.md docs/vision.md
              docs/benchmarks.md DESTINATION ${CMAKE_INSTALL_DOCDIR})

set(CPACK_PACKAGE_NAME handeye)
set(CPACK_PACKAGE_VENDOR "handeye")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Camera-to-flange calibration service for six-axis robots")
set(CPACK_PACKAGE_CONTACT "handeye maintainers")
set(CPACK_GENERATOR DEB)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS OFF)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "libmodbus5, libaravis-0.8-0, libopencv-core406, libopencv-imgproc406, libopencv-calib3d406, libopencv-imgcodecs406, libspdlog1.10, libsystemd0, libyaml-cpp0.7, libtinyxml2-9")
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_SET_DESTDIR OFF)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA "${CMAKE_CURRENT_SOURCE_DIR}/systemd/conffiles")
include(CPack)
