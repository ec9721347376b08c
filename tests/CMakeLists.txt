# Test tiers: unit tests beside each component's folder name here; simulated-hardware integration
# and system tests in their own folders. Plain ctest never needs real hardware.

# handeye_add_test(NAME SOURCES... LIBS... [LABELS...] [RESOURCE_LOCK name]): one GoogleTest
# executable registered with CTest, each test case its own CTest test.
function(handeye_add_test name)
  cmake_parse_arguments(ARG "" "RESOURCE_LOCK" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  # The build's paths (source tree, test data, programs): tests/support/build_paths.hpp.
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} handeye_build_paths GTest::gtest GTest::gmock GTest::gtest_main)
  handeye_set_warnings(${name})
  set(props LABELS "${ARG_LABELS}")
  if(ARG_RESOURCE_LOCK STREQUAL "gige_loopback")
    # The simulated GigE camera owns UDP 3956 of its address. Each test process of these gets a
    # loopback of its own (tests/support/private_network.cpp) where this machine lets it (root):
    # then they run in parallel; otherwise they never run at the same time under ctest -j.
    target_sources(${name} PRIVATE ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/support/private_network.cpp)
    if(NOT HANDEYE_TESTS_PRIVATE_NETWORK)
      list(APPEND props RESOURCE_LOCK gige_loopback)
    endif()
  elseif(ARG_RESOURCE_LOCK)
    list(APPEND props RESOURCE_LOCK "${ARG_RESOURCE_LOCK}")
  endif()
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ${props} DISCOVERY_TIMEOUT 60)
endfunction()

# Whether test processes can have a network namespace of their own here (root): asked once.
if(NOT DEFINED HANDEYE_TESTS_PRIVATE_NETWORK)
  execute_process(COMMAND unshare -n true RESULT_VARIABLE unshare_status OUTPUT_QUIET ERROR_QUIET)
  if(unshare_status EQUAL 0)
    set(private_network ON)
  else()
    set(private_network OFF)
  endif()
  set(HANDEYE_TESTS_PRIVATE_NETWORK ${private_network} CACHE BOOL
      "GigE loopback tests run in network namespaces of their own (in parallel)")
endif()

foreach(dir core io cli robot vision camera sim daemon report system)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt")
    add_subdirectory(${dir})
  endif()
endforeach()
