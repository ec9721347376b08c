handeye_add_test(core_tests
  SOURCES rotation_test.cpp rls_test.cpp linear_test.cpp calibrate_test.cpp trust_test.cpp model_choice_test.cpp plan_test.cpp verify_test.cpp next_view_test.cpp restricted_rotation_test.cpp eye_to_hand_test.cpp eye_to_hand_next_view_test.cpp
  LIBS handeye::core
  LABELS unit)
