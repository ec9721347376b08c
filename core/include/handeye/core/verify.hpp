// Checking a stored calibration on new views: does it still predict where the mask appears?
//
// For each check view (a reported flange pose and the detected mask points) the stored result
// predicts every point: project(flange_T_camera^-1 * base_T_flange^-1 * base_T_mask * P(r, c)),
// with the stored intrinsics. The prediction error e_k (predicted - observed, px) of view k has,
// if nothing changed, the covariance
//   Sigma_k = sigma_px^2 I + B_k S B_k^T   (pixel noise; the flange pose error, per view)
//           + J_k C J_k^T                  (the stored result's own uncertainty, shared by all views)
// with B_k, J_k the derivatives with respect to the view's flange pose correction and to the
// stored unknowns (refine.hpp's ReprojectionModel), S the estimated flange pose sigmas and C the
// stored covariance of the global unknowns.
//
// The test statistic is the view-pose statistic: each view's error is reduced to the flange pose
// correction that explains it best, d_k = -(B_k^T B_k)^-1 B_k^T e_k (six numbers: what a moved
// camera mount changes), and T = d^T Cov(d)^-1 d over the stacked d of all views, Cov(d) from the
// Sigma above (the shared part correlating the views). With the variances known, T follows
// chi-square with 6N degrees of freedom (to first order, Gaussian errors). They are estimated (from
// the calibration's views, with r degrees of freedom each): T / 6N then follows Fisher's F with 6N
// and nu degrees of freedom, nu = 1 / sum_g (w_g^2 / r_g) over the pixel, flange rotation and
// flange translation groups, w_g the group's share of E[T] (Satterthwaite). The verdict is kDrifted
// when T exceeds that distribution's quantile at 1 - false_alarm_rate (chi-square's when nu is
// infinite: every variance known). The statistic is insensitive to a pixel sigma that
// is somewhat off (its pixel part is small beside the pose part), where a test on all 2 x points
// coordinates would raise false alarms for a pixel sigma 10 % too small.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/noise.hpp"
#include "handeye/core/plan.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/problem.hpp"

namespace handeye::core {

struct CalibrationResult;

/// What a check predicts from: a stored result's estimate, its noise model and its uncertainty.
struct StoredModel {
  /// The result's set-up; in eye_to_hand the two mounts below are base_T_camera and flange_T_mask.
  Setup setup = Setup::kEyeInHand;
  Pose flange_T_camera = Pose::Identity();  ///< the camera's mount
  Pose base_T_mask = Pose::Identity();      ///< the mask's mount
  bool mask_pose_estimated = false;
  CameraModel camera;
  /// The global unknowns, named and ordered as ReprojectionModel::names() (refine.hpp): the first six
  /// are the camera mount's; the others say which intrinsics and whether the mask pose were estimated.
  std::vector<std::string> names;
  Eigen::MatrixXd covariance;  ///< of the global unknowns, in `names` order (rad, m, px)
  double pixel_sigma_px = 0.0;
  FlangePoseSigma flange;      ///< per axis, as estimated or declared
  /// Degrees of freedom of the variance estimates (the noise model's redundancies): an estimated
  /// sigma is itself uncertain, sigma_hat^2 ~ sigma^2 chi-square(r) / r. 0: known (declared, fixed).
  double pixel_dof = 0.0;
  double flange_rotation_dof = 0.0;
  double flange_translation_dof = 0.0;
};

/// The stored model of a solved calibration (its refinement's covariance and noise estimates).
StoredModel stored_model_of(const CalibrationResult& result);

enum class CheckVerdict {
  kHolds,    ///< the views are predicted as well as the stored result expects
  kDrifted,  ///< the prediction error is beyond what the stored result explains: recalibrate
};
/// "holds", "drifted".
std::string to_string(CheckVerdict verdict);

struct CheckViewFigures {
  double rms_px = 0.0;           ///< measured, RMS 2-D distance over the view's points
  double expected_rms_px = 0.0;  ///< sqrt(trace Sigma_k / points)
  double rms_mm = 0.0;           ///< measured, each point's error scaled to the mask (depth / f)
  /// The flange pose correction explaining the view's error (rotation about base axes in deg,
  /// translation in mm): with a moved mount, about the same in every view.
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
  int points = 0;
};

struct PredictionCheck {
  CheckVerdict verdict = CheckVerdict::kHolds;
  int views = 0;
  int points = 0;
  double rms_px = 0.0;           ///< measured over every point of every view
  double expected_rms_px = 0.0;  ///< what the stored result expects (pixel noise, pose error, its covariance)
  double rms_mm = 0.0;
  double expected_rms_mm = 0.0;
  double statistic = 0.0;        ///< T, the view-pose statistic
  int degrees_of_freedom = 0;    ///< 6 x views
  double variance_dof = 0.0;     ///< nu, the noise estimates' effective degrees of freedom (0: known, chi-square)
  double threshold = 0.0;        ///< quantile of 6N F(6N, nu) (or chi-square(6N)) at 1 - false_alarm_rate
  double false_alarm_rate = 0.0;
  double p_value = 1.0;          ///< P(chi-square >= T): how often an unchanged cell gives as much
  std::vector<CheckViewFigures> per_view;
  /// "holds: prediction error 0.41 px RMS where 0.38 px is expected (...)" or
  /// "drifted: recalibrate — prediction error 4.2 px RMS where 0.9 px is expected (...)".
  std::string sentence;
};

/// Checks `model` on `views` (each with at least 6 points of `mask`). Throws std::invalid_argument
/// naming what is wrong: no view, a view with too few points, a covariance that does not match
/// `names`, a false alarm rate outside (0, 0.5).
PredictionCheck check_prediction(const StoredModel& model, const MaskSpec& mask, const std::vector<View>& views,
                                 double false_alarm_rate = 1e-3);

/// Which poses a check may visit: inside the limits and passing check_view_pose, and apart from
/// every recorded view of the calibration by at least min_separation_m in flange position or
/// min_separation_deg in orientation.
struct CheckPlanOptions {
  int views = 4;
  double min_separation_m = 0.01;
  double min_separation_deg = 3.0;
  PlanOptions plan;  ///< the calibration's plan options (kind, steps, tilt, margin)
};
struct CheckPlan {
  std::vector<Pose> base_T_flange;
  std::vector<PoseCheck> rejected;  ///< candidates left out, each with its refusal
};
/// Candidates are the planner's own (plan_views) at steps and tilts of 0.5, 0.75, 0.35 and 0.9
/// times the configured ones, so that they fall between the calibration's views; the chosen ones are
/// spread out (each next the farthest from those already chosen). Fewer than options.views when
/// fewer pass.
CheckPlan plan_check_views(const PlanScene& scene, const PlanLimits& limits, const CheckPlanOptions& options,
                           const std::vector<Pose>& recorded_base_T_flange);

/// How far a new result lies from the previous one, per axis in units of the difference's stddev
/// sqrt(s_prev^2 + s_new^2) (the two estimates taken as independent: they come from different views).
struct ResultComparison {
  Eigen::Vector3d translation_m = Eigen::Vector3d::Zero();  ///< new - previous, flange axes
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();   ///< log(R_new R_prev^T), flange axes
  Eigen::Vector3d translation_sigma = Eigen::Vector3d::Zero();
  Eigen::Vector3d rotation_sigma = Eigen::Vector3d::Zero();
  double max_sigma = 0.0;
  std::string largest;  ///< e.g. "translation z" or "rotation x"
};
/// Compares two flange_T_camera estimates with their per-axis stddevs (StandardDeviations' axes).
/// Throws std::invalid_argument when a stddev is not positive and finite.
ResultComparison compare_results(const Pose& previous, const Eigen::Vector3d& previous_rotation_sd_deg,
                                 const Eigen::Vector3d& previous_translation_sd_m, const Pose& current,
                                 const Eigen::Vector3d& current_rotation_sd_deg,
                                 const Eigen::Vector3d& current_translation_sd_m);

}  // namespace handeye::core
