# The simulator's own parts (unit, no network): the frames of a still scene prepared ahead, and
# the simulated robots' motion on a clock the test drives (motion.hpp is private to sim/robot).
handeye_add_test(sim_tests
  SOURCES still_scene_frames_test.cpp motion_test.cpp
  LIBS handeye_sim_camera handeye_sim_robot
  LABELS unit)
target_include_directories(sim_tests PRIVATE ${PROJECT_SOURCE_DIR}/sim/robot/src)

# The simulated arm's own error: six-axis kinematics, repeatability per move, encoder offsets.
handeye_add_test(sim_arm_error_tests
  SOURCES arm_error_test.cpp
  LIBS handeye_sim_robot
  LABELS unit)
