# The simulator's own parts: the frames of a still scene prepared ahead (unit, no network).
handeye_add_test(sim_tests
  SOURCES still_scene_frames_test.cpp
  LIBS handeye_sim_camera
  LABELS unit)

# The simulated arm's own error: six-axis kinematics, repeatability per move, encoder offsets.
handeye_add_test(sim_arm_error_tests
  SOURCES arm_error_test.cpp
  LIBS handeye_sim_robot
  LABELS unit)
