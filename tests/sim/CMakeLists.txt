# The simulator's own parts: the frames of a still scene prepared ahead (unit, no network).
handeye_add_test(sim_tests
  SOURCES still_scene_frames_test.cpp
  LIBS handeye_sim_camera
  LABELS unit)
