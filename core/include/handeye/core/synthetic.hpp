// Synthetic calibration scenes with known ground truth, for tests and benchmarks.
//
// The mask lies on a table; the robot's camera looks down at it. Two plans:
//  - kTranslations: the paper's plan, every view at one flange orientation, translated in a box
//    around the start pose (including along the viewing direction);
//  - kTiltedViews: views on a sphere cap around the mask centre, tilted up to max_tilt_deg and
//    looking at the mask, with some spin about the optical axis.
// The solver is given `camera` (the nominal intrinsics); the scene is imaged with the true camera:
// `camera` with the principal point moved by principal_point_offset_px and lens_k1, lens_k2 added
// to its distortion. Each reported flange pose is the true one perturbed on the left by a
// Gaussian 6-vector (noise.hpp): exactly the estimator's model. Deterministic for a given seed
// (std::mt19937_64).
//
// Eye-to-hand (setup = kEyeToHand, SyntheticSceneOptions::eye_to_hand() for a cell): the camera is
// fixed in the cell, the mask rides on the flange. `flange_T_camera` then holds base_T_camera and
// `base_T_mask` flange_T_mask (the two mounts, as in the problem and the result: setup.hpp). Each
// view's camera_T_mask is drawn exactly as the eye-in-hand plan draws it (the mask translated in a
// box in front of the camera, or tilted up to max_tilt_deg against the line of sight, at about
// standoff_m), and the flange pose is the one that puts the mask there:
//   base_T_flange_k = base_T_camera * camera_T_mask_k * flange_T_mask^-1.
// The translation plan keeps one flange orientation (pure translations of the flange). The flange
// pose error is the robot's, on base_T_flange as above: with the default cell the flange is about
// 1.1 m from the base origin, the lever arm its rotation error acts through in the inverted pose.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "handeye/core/problem.hpp"
#include "handeye/core/setup.hpp"

namespace handeye::core {

struct SyntheticSceneOptions {
  enum class Plan { kTranslations, kTiltedViews };
  Plan plan = Plan::kTranslations;
  int num_views = 15;
  MaskSpec mask{MaskType::kDotGrid, 10, 10, 0.02};
  CameraModel camera = default_camera();  ///< the nominal camera, given to the solver
  Eigen::Vector2d principal_point_offset_px = Eigen::Vector2d::Zero();  ///< true - nominal
  double lens_k1 = 0.0;               ///< true distortion beyond the nominal camera's
  double lens_k2 = 0.0;
  int image_width_px = 1280;
  int image_height_px = 1024;
  double standoff_m = 0.45;           ///< camera to mask centre at the start pose
  double translation_range_m = 0.06;  ///< kTranslations: half-size of the translation box
  double max_tilt_deg = 35.0;         ///< kTiltedViews
  double camera_spin_deg = 0.0;       ///< start pose's camera spin about its axis (90: r22 ~ 0)
  double pixel_noise_px = 0.3;        ///< Gaussian, per coordinate
  double flange_translation_noise_m = 0.0;  ///< error of the reported flange position, per axis
  double flange_rotation_noise_deg = 0.0;   ///< error of the reported flange orientation
  /// Whether the problem declares the flange noise above (CalibrationProblem::flange_pose_sigma).
  bool declare_flange_noise = false;
  int outliers_per_view = 0;          ///< points moved by 5-20 px (stray blobs)
  bool mask_pose_taught = true;       ///< whether problem.base_T_mask is filled in
  double min_visible_fraction = 0.8;  ///< views seeing fewer of the mask's points are redrawn
  std::uint64_t seed = 1;
  Setup setup = Setup::kEyeInHand;
  Pose flange_T_camera = default_flange_T_camera();  ///< the camera's mount (base_T_camera in eye_to_hand)
  Pose base_T_mask = default_base_T_mask();          ///< the mask's mount (flange_T_mask in eye_to_hand)

  static CameraModel default_camera();
  static Pose default_flange_T_camera();
  static Pose default_base_T_mask();
  /// Eye-to-hand defaults: a camera 1.3 m above the base plane looking down, a mask 6 cm off the
  /// flange face.
  static Pose default_base_T_camera();
  static Pose default_flange_T_mask();
  /// The default options with setup = kEyeToHand and the two eye-to-hand mounts above.
  static SyntheticSceneOptions eye_to_hand();
};

struct SyntheticScene {
  CalibrationProblem problem;          ///< what the solver sees (noisy)
  Pose true_flange_T_camera;           ///< the camera's mount (base_T_camera in eye_to_hand)
  Pose true_base_T_mask;               ///< the mask's mount (flange_T_mask in eye_to_hand)
  CameraModel true_camera;            ///< the camera the points were imaged with
  std::vector<Pose> true_base_T_flange;
  CalibrationProblem exact;            ///< the same views without any noise
};

SyntheticScene make_synthetic_scene(const SyntheticSceneOptions& options);

/// A simulated cell for planning: the scene's truth and noise, imaging the mask from whatever
/// flange pose is commanded (options.plan and num_views unused). The robot reaches the commanded
/// pose exactly and reports it perturbed by the flange pose error; the points are imaged with the
/// true camera plus pixel noise, those outside the image left out. Deterministic per seed.
class SyntheticCell {
 public:
  explicit SyntheticCell(const SyntheticSceneOptions& options);

  /// The start pose of make_synthetic_scene: the camera standoff_m above the mask centre (eye_to_hand:
  /// the mask standoff_m in front of the camera, facing it).
  [[nodiscard]] Pose start_base_T_flange() const;
  /// What a solver is given before any view: nominal camera, mask, taught pose, declared noise.
  [[nodiscard]] CalibrationProblem empty_problem() const;
  /// One view taken at the commanded flange pose (next draws of the noise).
  View view_at(const Pose& commanded_base_T_flange);
  [[nodiscard]] const CameraModel& true_camera() const { return true_camera_; }
  [[nodiscard]] const SyntheticSceneOptions& options() const { return o_; }

 private:
  SyntheticSceneOptions o_;
  CameraModel true_camera_;
  std::mt19937_64 rng_;
};

}  // namespace handeye::core
