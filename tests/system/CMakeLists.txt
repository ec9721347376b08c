# Whole-system tests: handeye-sim, handeyed and handeyectl as separate processes on loopback; the
# systemd unit; the notify protocol against a socket of the test's own.
if(TARGET handeyed AND TARGET handeye-sim AND TARGET handeye_service)
  handeye_add_test(system_tests
    SOURCES system_test.cpp
    LIBS handeye::service handeye::io nlohmann_json::nlohmann_json
    LABELS system
    RESOURCE_LOCK gige_loopback)
  # A fault injector preloaded into handeyed: SIGKILL at a chosen point of replacing a file.
  add_library(handeye_kill_shim MODULE kill_shim.cpp)
  target_link_libraries(handeye_kill_shim PRIVATE ${CMAKE_DL_LIBS})
  handeye_set_warnings(handeye_kill_shim)
  add_dependencies(system_tests handeyed handeyectl handeye-sim handeye_kill_shim)
endif()

# cpack -G DEB: the package builds and installs what the service needs.
find_program(DPKG_DEB dpkg-deb)
if(DPKG_DEB AND TARGET handeyed)
  add_test(NAME package_deb COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package_test.sh ${PROJECT_BINARY_DIR})
  set_tests_properties(package_deb PROPERTIES LABELS system TIMEOUT 600)
endif()
