// Joint refinement on reprojection error, with the flange pose error in the estimator (METHOD
// item 6, issue 11).
//
// Global unknowns: flange_T_camera (always), base_T_mask (when it is not taught) and the
// intrinsics a CameraModelSpec names (focal length, principal point, S_x, k1, k2); the rest of the
// camera is held at the given values. Per view k a pose correction delta_k (noise.hpp): the true
// flange pose is perturb_left(reported_k, delta_k), with the prior delta_k ~ N(0, S). A point
// (r, c) of view k is predicted at
//   project(camera_T_mask_k * P(r, c)),  camera_T_mask_k = flange_T_camera^-1 *
//   perturb_left(base_T_flange_k, delta_k)^-1 * base_T_mask.
// The estimate minimises sum w_i |pixel residual_i|^2 / sigma_px^2 + sum_k delta_k^T S^-1 delta_k:
// generalised least squares with each view's pixel covariance sigma^2 I + B_k S B_k^T. It is solved
// by Levenberg-Marquardt on the global unknowns with the corrections eliminated view by view
// (Schur complement), so the cost grows linearly with the number of views.
//
// Poses are updated on the left: R <- exp(w) R, t <- t + dt, so the rotation deviations (and their
// standard deviations) are about the axes of the pose's reference frame: the flange frame for
// flange_T_camera, the base frame for base_T_mask.
//
// Eye-to-hand (CalibrationProblem::setup, setup.hpp): the two mounts are base_T_camera (in the
// flange_T_camera slot of ModelParameters, rotation deviations about the base axes) and
// flange_T_mask (the base_T_mask slot, about the flange axes), and a point is predicted at
//   camera_T_mask_k = base_T_camera^-1 * perturb_left(base_T_flange_k, delta_k) * flange_T_mask.
// The correction stays on the robot's reported base_T_flange with the same prior S: a rotation
// error of the flange turns the mask about the flange origin, which is not what the same error of
// the inverted pose would do (that would couple the rotation into the translation through the
// flange's ~1 m lever arm from the base origin). Names: "base_T_camera.rx", "flange_T_mask.tz".
//
// Robust loss: Huber on each point's pixel distance, by iteratively reweighted least squares.
// Variances: sigma_px^2, s_r^2, s_t^2 by restricted maximum likelihood on the linearised model
// between reweightings (noise.hpp says when they are declared or defaulted instead).
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "handeye/core/noise.hpp"
#include "handeye/core/problem.hpp"

namespace handeye::core {

/// Which intrinsics a solve estimates; the others are held at the problem's camera.
struct CameraModelSpec {
  bool focal_length = true;
  bool principal_point = false;  ///< c_x, c_y
  bool aspect = false;           ///< the horizontal scale factor S_x (fx != fy)
  bool k1 = false;               ///< radial distortion, r^2 term
  bool k2 = false;               ///< radial distortion, r^4 term

  /// Number of scalar intrinsics estimated.
  [[nodiscard]] int count() const;
  /// "f, cx cy, k1" style; "none" when nothing is estimated.
  [[nodiscard]] std::string describe() const;
  bool operator==(const CameraModelSpec&) const = default;
};

struct RefineOptions {
  bool estimate_mask_pose = true;        ///< false: base_T_mask held at its given value
  CameraModelSpec intrinsics;
  /// Huber threshold (px). 0: automatic, 3 x the robust (median-based) residual scale.
  double huber_threshold_px = 0.0;
  int max_reweightings = 8;
  NoiseModelOptions noise;
  int max_iterations = 100;              ///< Levenberg-Marquardt iterations per reweighting
  /// The flange-mounted transform's translation components (flange x, y, z) held at the start's
  /// values: flange_T_camera's (eye_in_hand), flange_T_mask's (eye_to_hand, with the mask pose
  /// estimated); what the views cannot determine, given instead (calibrate.hpp). A held component keeps its name in
  /// RefineResult::names; its rows and columns of every covariance are zero, and the solve runs on
  /// the other unknowns only.
  std::array<bool, 3> hold_flange_translation{false, false, false};
};

struct ModelParameters {
  Pose flange_T_camera = Pose::Identity();
  Pose base_T_mask = Pose::Identity();
  CameraModel camera;
};

using PoseCorrection = Eigen::Matrix<double, 6, 1>;  ///< rotation vector (rad, base axes), translation (m)

struct RefineResult {
  ModelParameters parameters;
  /// Per view: the correction of its reported flange pose (true = perturb_left(reported, delta)).
  std::vector<PoseCorrection> pose_corrections;
  bool converged = false;
  int iterations = 0;
  /// Parameter names in the order of `covariance`: rx ry rz tx ty tz of flange_T_camera (rad, m),
  /// then (when estimated) focal_length_px, mask rx ry rz tx ty tz, principal_point_px.x .y, k1,
  /// k2, scale_factor_x.
  std::vector<std::string> names;
  /// Covariance of the global unknowns reported: covariance_noise_model x covariance_scale.
  Eigen::MatrixXd covariance;
  /// The noise model's covariance: pixel noise and flange pose error (the inverse of the reduced
  /// information at the solution, with the estimated variances).
  Eigen::MatrixXd covariance_noise_model;
  /// The part of covariance_noise_model due to the flange pose error (the rest is the pixels').
  Eigen::MatrixXd covariance_from_pose_error;
  /// The linearised jackknife over leave-one-view-out folds: (n-1)/n sum (d_k - mean)(d_k - mean)^T
  /// of the folds' moves d_k (zero when a view cannot be left out).
  Eigen::MatrixXd jackknife_covariance;
  /// Mean over flange_T_camera's six axes of jackknife variance / noise model variance: about 1
  /// when the views scatter as the noise model says, much more when their errors are systematic
  /// (NoiseModelOptions::scale_to_view_scatter).
  double view_scatter_ratio = 0.0;
  double covariance_scale = 1.0;  ///< max(1, view_scatter_ratio) when scaling, else 1
  VarianceComponents variances;
  double sigma_px = 0.0;             ///< = variances.pixel_sigma_px
  double rms_px = 0.0;               ///< RMS 2-D pixel distance over all points, poses corrected
  double rms_reported_px = 0.0;      ///< the same at the reported poses (corrections 0)
  std::vector<double> view_rms_px;           ///< per view, poses corrected
  std::vector<double> view_rms_reported_px;  ///< per view, at the reported pose
  /// Leave-one-view-out prediction, linearised at the solution: each view predicted from the
  /// others with its pose correction at 0 (RMS 2-D distance per view; +infinity when the others
  /// alone cannot determine the unknowns), and over all points.
  std::vector<double> view_loo_rms_px;
  double loo_rms_px = 0.0;
  /// The same folds scored by the noise model: -2 log of each left-out view's predictive density
  /// under pixel noise and its pose error (constants dropped; +infinity as above). The camera
  /// model choice compares these: a view's own robot pose error, common to every camera model,
  /// is weighed by its variance instead of counted as misfit.
  std::vector<double> view_loo_deviance;
  /// Per point (in view order): the pixel residual with the pose corrected, and its Huber weight.
  std::vector<Eigen::Vector2d> point_residuals_px;
  std::vector<double> point_weights;
  int points_used = 0;
  double huber_threshold_px = 0.0;
};

/// Residual model shared by the refinement, the Cramer-Rao bound and the tests.
class ReprojectionModel {
 public:
  ReprojectionModel(const CalibrationProblem& problem, const RefineOptions& options);

  [[nodiscard]] int num_parameters() const { return static_cast<int>(names_.size()); }
  [[nodiscard]] const std::vector<std::string>& names() const { return names_; }
  [[nodiscard]] int num_views() const { return static_cast<int>(problem_.views.size()); }
  /// The indices of the unknowns solved for (all but the held ones), ascending.
  [[nodiscard]] const std::vector<int>& free_parameters() const { return free_; }
  [[nodiscard]] bool holds_any() const { return static_cast<int>(free_.size()) < num_parameters(); }

  /// The parameters after increment dx (poses on the left, intrinsics added).
  [[nodiscard]] ModelParameters plus(const ModelParameters& p, const Eigen::VectorXd& dx) const;
  /// View k's residuals (predicted - observed, px; u then v per point) at parameters p and pose
  /// correction delta, with their derivatives when J / B are given: J with respect to dx of plus()
  /// at 0, B with respect to delta.
  void view(int k, const ModelParameters& p, const PoseCorrection& delta, Eigen::VectorXd& r,
            Eigen::MatrixXd* J = nullptr, Eigen::MatrixXd* B = nullptr) const;
  /// Fills `out` (2n x (num_parameters + 7)) with sqrt(w) [J B e] of view k, e the residual at
  /// delta; w: the points' weights (one per point), or null for 1.
  void linearise(int k, const ModelParameters& p, const PoseCorrection& delta, const double* w,
                 Eigen::MatrixXd& out) const;

 private:
  /// linearise's intrinsic columns (focal length, principal point, k1, k2, scale x) of the point
  /// at rows row, row + 1: normalised position (xn, yn), r2 = xn^2 + yn^2, distortion factor d,
  /// weighted by sw.
  void intrinsic_columns(int row, double sw, double xn, double yn, double r2, double d, const CameraModel& cam,
                         Eigen::MatrixXd& out) const;
  const CalibrationProblem& problem_;
  RefineOptions options_;
  std::vector<std::string> names_;
  std::vector<int> free_;
  int i_f_ = -1, i_mask_ = -1, i_pp_ = -1, i_k1_ = -1, i_k2_ = -1, i_sx_ = -1;
};

/// Refines all unknowns from `start`, estimating the variances. Throws CalibrationError
/// (kNotConverged) if the optimiser fails outright.
RefineResult refine(const CalibrationProblem& problem, const ModelParameters& start, const RefineOptions& options);

/// Residuals, variances and covariance at fixed global unknowns (the pose corrections and the
/// variances are still estimated): the uncertainty of a linear-stage estimate.
RefineResult evaluate(const CalibrationProblem& problem, const ModelParameters& parameters,
                      const RefineOptions& options);

/// Cramer-Rao bound of the global unknowns (order of RefineResult::names) for the scene at the true
/// parameters and true flange poses (problem.views[k].base_T_flange), with independent Gaussian
/// pixel noise sigma_px per coordinate and flange pose error `flange` per axis (zero: pixel noise
/// only): the same Schur reduction as the estimator, at the truth.
Eigen::MatrixXd cramer_rao_bound(const CalibrationProblem& problem, const ModelParameters& truth,
                                 const RefineOptions& options, double sigma_px, const FlangePoseSigma& flange = {});

/// Each view's reduced information about the global unknowns (order of RefineResult::names) at
/// `parameters` and the reported flange poses: its pixel information (points weighted 1, noise
/// sigma_px per coordinate) with its pose correction (prior `flange` per axis) eliminated by the
/// Schur complement, exactly the block the solver adds per view. Their sum is the reduced
/// information matrix, its inverse the covariance (cramer_rao_bound at the truth).
std::vector<Eigen::MatrixXd> view_information(const CalibrationProblem& problem, const ModelParameters& parameters,
                                              const RefineOptions& options, double sigma_px,
                                              const FlangePoseSigma& flange);

}  // namespace handeye::core
