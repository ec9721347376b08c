# handeye::core: the calibration numerics. Eigen in its interface (Boost.Math's chi-square inside
# src/verify.cpp only); no I/O, no third-party types in headers.
add_library(handeye_core
  src/mask.cpp
  src/rotation.cpp
  src/pose.cpp
  src/camera.cpp
  src/rls.cpp
  src/linear.cpp
  src/mixed_system.cpp
  src/variance_components.cpp
  src/refine.cpp
  src/model_choice.cpp
  src/budget.cpp
  src/calibrate.cpp
  src/synthetic.cpp
  src/plan.cpp
  src/rotation_freedom.cpp
  src/setup.cpp
  src/verify.cpp
  src/next_view.cpp
)
add_library(handeye::core ALIAS handeye_core)
target_include_directories(handeye_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
find_package(Boost 1.74 REQUIRED)
target_link_libraries(handeye_core PUBLIC Eigen3::Eigen PRIVATE Boost::headers)
target_compile_features(handeye_core PUBLIC cxx_std_20)
handeye_set_warnings(handeye_core)
