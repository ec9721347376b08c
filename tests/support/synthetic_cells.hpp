#pragma once
// The synthetic cells that tests and benchmark reports share (core::SyntheticSceneOptions presets),
// one definition each, so that a report's figures and a test's bounds are about the same cell:
//
//   verify_cell     the check of a stored result (tests/core/verify_test.cpp, bench/core/verify_report.cpp)
//   adaptive_cell   next-best-view planning (tests/core/next_view_test.cpp,
//                   tests/daemon/adaptive_procedure_test.cpp, bench/core/adaptive_report.cpp)
//   plan_scene      what a planner is told of a synthetic scene or core::SyntheticCell: its start,
//                   the true mounting and mask pose, camera, image and mask (also tests/core/plan_test.cpp)
//
// Every preset carries realistic noise: pixel noise, flange pose error, the principal point off its
// nominal value and lens distortion the nominal camera does not have. Header-only (core types only).
#include <cstdint>

#include "handeye/core/plan.hpp"
#include "handeye/core/synthetic.hpp"

namespace handeye::test {

// The verify cell: 0.3 px, 0.2 mm / 0.02 deg flange pose error (undeclared), the principal point
// (8, -6) px (10 px) off nominal, k1 = -0.04; the mask taught on the translation plan, unknown on
// tilted views.
inline core::SyntheticSceneOptions verify_cell(core::SyntheticSceneOptions::Plan plan, std::uint64_t seed, int views) {
  core::SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == core::SyntheticSceneOptions::Plan::kTranslations;
  o.num_views = views;
  o.pixel_noise_px = 0.3;
  o.flange_translation_noise_m = 2e-4;
  o.flange_rotation_noise_deg = 0.02;
  o.principal_point_offset_px = {8.0, -6.0};
  o.lens_k1 = -0.04;
  o.seed = seed;
  return o;
}

// The noise of the adaptive cell; its defaults are the tests' (bench/core/adaptive_report.cpp
// takes each from its command line).
struct CellNoise {
  double pixel_px = 0.3;
  double flange_translation_m = 5e-5;
  double flange_rotation_deg = 0.005;
  double principal_point_offset_x_px = 6.0, principal_point_offset_y_px = -4.0;
  double k1 = -0.03, k2 = 0.0;
};

// The adaptive cell: the mask taught or unknown, the flange pose error declared or not; eye_to_hand:
// SyntheticSceneOptions::eye_to_hand()'s camera fixed above the mask the flange carries.
inline core::SyntheticSceneOptions adaptive_cell(bool taught, std::uint64_t seed, bool declared, const CellNoise& n = {},
                                                 core::Setup setup = core::Setup::kEyeInHand) {
  core::SyntheticSceneOptions o = setup == core::Setup::kEyeToHand ? core::SyntheticSceneOptions::eye_to_hand()
                                                                   : core::SyntheticSceneOptions{};
  o.mask_pose_taught = taught;
  o.pixel_noise_px = n.pixel_px;
  o.flange_translation_noise_m = n.flange_translation_m;
  o.flange_rotation_noise_deg = n.flange_rotation_deg;
  o.declare_flange_noise = declared;
  o.principal_point_offset_px = {n.principal_point_offset_x_px, n.principal_point_offset_y_px};
  o.lens_k1 = n.k1;
  o.lens_k2 = n.k2;
  o.seed = seed;
  return o;
}

// The planner's scene of the scene `o` from `start_base_T_flange`, with its true flange_T_camera
// and base_T_mask (the mounting drawing and the taught mask; a caller replaces them by estimates
// where that matters).
inline core::PlanScene plan_scene(const core::SyntheticSceneOptions& o, const core::Pose& start_base_T_flange) {
  core::PlanScene s;
  s.setup = o.setup;
  s.start_base_T_flange = start_base_T_flange;
  s.flange_T_camera = o.flange_T_camera;
  s.base_T_mask = o.base_T_mask;
  s.camera = o.camera;
  s.image_width_px = o.image_width_px;
  s.image_height_px = o.image_height_px;
  s.mask = o.mask;
  return s;
}

// The same of `cell`, from its start.
inline core::PlanScene plan_scene(const core::SyntheticCell& cell) {
  return plan_scene(cell.options(), cell.start_base_T_flange());
}

}  // namespace handeye::test
