# Cameras: the file camera, V4L2 format choice and errors, GigE address checks (unit); the GigE
# driver against the simulated GigE Vision camera on loopback (integration).
handeye_add_test(camera_tests
  SOURCES camera_test.cpp
  LIBS handeye::camera
  LABELS unit)

# The camera watch (state, reopening with backoff) on a scripted camera.
handeye_add_test(camera_watch_tests
  SOURCES watched_camera_test.cpp
  LIBS handeye::camera
  LABELS unit)

handeye_add_test(camera_gige_integration_tests
  SOURCES gige_integration_test.cpp
  LIBS handeye::camera handeye_sim_camera handeye::vision
  LABELS integration
  RESOURCE_LOCK gige_loopback)
target_link_libraries(camera_gige_integration_tests PRIVATE nlohmann_json::nlohmann_json)
# The standalone program is exercised too.
add_dependencies(camera_gige_integration_tests handeye-sim-camera)
