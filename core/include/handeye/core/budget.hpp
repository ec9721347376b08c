// The error budget of a calibration, its weakest direction and the verdict, as types; and the
// words an operator reads, generated from them.
//
// - Detection noise: the independent part of the within-view pixel residuals (poses corrected),
//   from second differences of neighbouring points' residuals along the mask grid's rows and
//   columns: an error that is smooth over three neighbours cancels in e(c-1) - 2 e(c) + e(c+1),
//   independent noise gives it 6 times its variance.
// - Model misfit: the spatially smooth rest (what the camera model or the mask's geometry leaves).
// - Robot pose error: the estimated flange sigmas (noise.hpp), and the share of flange_T_camera's
//   variance they cause (the covariance splits exactly into a pixel part and a pose part).
// - Systematic error: the views' own scatter (the jackknife over leave-one-view-out folds) beyond
//   the noise model's covariance, when the stddevs were scaled to it (refine.hpp).
// The within-view terms and the robot's come from the noise model's fit even when the pixel-only
// weighting was kept (calibrate.hpp).
// - Weakest direction: the principal axis of flange_T_camera's rotation or translation covariance
//   with the largest stddev, in camera axes, rotations compared with translations by their effect
//   at the working distance (angle x mean camera-to-mask distance).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "handeye/core/noise.hpp"
#include "handeye/core/rotation.hpp"

namespace handeye::core {

enum class ErrorSource {
  kDetectionNoise,
  kRobotPoseError,    ///< independent per-view flange pose error
  kModelMisfit,
  kSystematicError,   ///< the views scatter more than independent errors explain (the stddevs were scaled)
};
/// "detection_noise", "robot_pose_error", "model_misfit", "systematic_error".
std::string to_string(ErrorSource source);

struct ErrorBudget {
  double detection_noise_px = 0.0;  ///< per coordinate, independent between points
  double model_misfit_px = 0.0;     ///< per coordinate, spatially smooth within a view
  double pixel_sigma_px = 0.0;      ///< the estimator's pixel sigma (covers both)
  FlangePoseSigma robot_pose_error;  ///< per view and axis, as estimated (or declared/default)
  VarianceOrigin robot_pose_origin = VarianceOrigin::kEstimated;
  /// Share (0-1) of the variance of flange_T_camera's translation / rotation caused by the robot
  /// pose error; the rest is the pixel noise's.
  double robot_share_translation = 0.0;
  double robot_share_rotation = 0.0;
  /// The factor the covariance was scaled by to the views' scatter (1: not scaled).
  double systematic_variance_factor = 1.0;
  ErrorSource dominant = ErrorSource::kDetectionNoise;
};

struct WeakestDirection {
  enum class Kind { kRotation, kTranslation };
  Kind kind = Kind::kTranslation;
  Eigen::Vector3d axis_camera = Eigen::Vector3d::UnitZ();  ///< unit vector in camera axes
  Axis nearest_camera_axis = Axis::kZ;
  double stddev = 0.0;            ///< deg (rotation about the axis) or m (translation along it)
  double effect_m = 0.0;          ///< at the working distance (rotation) or itself (translation)
  double working_distance_m = 0.0;
  /// Its stddev against the median of the six principal stddevs (in effect units): > 3 means this
  /// direction is much less determined than the rest.
  double ratio_to_median = 1.0;
};

enum class Verdict {
  kConsistent,        ///< the residuals are what detection noise and robot pose error explain
  kModelMisfit,       ///< a smooth residual above the detection noise: the model does not fit the images
  kInconsistentViews, ///< the views scatter more than the noise model says: the stddevs were scaled to it
};
/// "consistent", "model_misfit", "inconsistent_views".
std::string to_string(Verdict verdict);

struct CalibrationResult;
struct CalibrationProblem;

/// The budget from a solved calibration and the views it used (neighbours in the mask grid).
ErrorBudget error_budget(const CalibrationResult& result, const CalibrationProblem& used_views);
/// The weakest direction of flange_T_camera (mean camera-to-mask distance of the used views).
WeakestDirection weakest_direction(const CalibrationResult& result, const CalibrationProblem& used_views);
/// kInconsistentViews when the stddevs were scaled to the views' scatter; else kModelMisfit when the
/// smooth residual exceeds the detection noise and 0.1 px; else kConsistent.
Verdict verdict_of(const ErrorBudget& budget);

/// Sentences for the operator, most important first, each from the typed fields: what dominates
/// and what helps, the camera model's choices that moved something, the weakest direction and
/// what views would fix it, variances that fell back to declared or default values.
std::vector<std::string> operator_notes(const CalibrationResult& result);

}  // namespace handeye::core
