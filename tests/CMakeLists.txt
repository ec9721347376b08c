# Test tiers: unit tests beside each component's folder name here; simulated-hardware integration
# and system tests in their own folders. Plain ctest never needs real hardware.

# handeye_add_test(NAME SOURCES... LIBS... [LABELS...] [RESOURCE_LOCK name]): one GoogleTest
# executable registered with CTest, each test case its own CTest test.
function(handeye_add_test name)
  cmake_parse_arguments(ARG "" "RESOURCE_LOCK" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE HANDEYE_TESTDATA_DIR="${HANDEYE_TESTDATA_DIR}"
                                             HANDEYE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             HANDEYE_BINARY_DIR="${PROJECT_BINARY_DIR}")
  handeye_set_warnings(${name})
  set(props LABELS "${ARG_LABELS}")
  if(ARG_RESOURCE_LOCK)
    # Tests that share a fixed resource (the simulated GigE camera owns UDP 3956 on 127.0.0.1)
    # never run at the same time under ctest -j.
    list(APPEND props RESOURCE_LOCK "${ARG_RESOURCE_LOCK}")
  endif()
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ${props} DISCOVERY_TIMEOUT 60)
endfunction()

foreach(dir core io cli robot vision camera sim daemon report system)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt")
    add_subdirectory(${dir})
  endif()
endforeach()
