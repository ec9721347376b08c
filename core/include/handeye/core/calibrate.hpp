// Camera-to-flange calibration: the paper's linear stage, then the joint refinement.
//
//   base_T_flange_k * flange_T_camera = base_T_mask * mask_T_camera_k     for every view k
//
// Linear stage (the paper, with METHOD items 1-5):
//  - mask pose taught, views that share one flange orientation (the paper's translation-only
//    plan): a virtual 3-D target. Each view's dots, moved by the view's translation, are points of
//    one non-planar target seen from the reference view; lines within a view (rows, columns,
//    diagonals of the mask) and lines through the same dot in two views (direction = the
//    translation between them) give the full line system of eq. 9, points give eq. 14; camera-to-
//    flange by eq. 17-18.
//  - otherwise, each view alone through the reduced line system (planar mask) and eq. 14 gives
//    mask_T_camera_k; with the mask pose taught they are averaged through eq. 18, with it unknown a
//    robot-world/hand-eye solution A X = Z B (Kronecker-product form) gives both transforms.
// Refinement: all unknowns on reprojection error with a Huber loss, the flange pose error in the
// estimator and the noise variances estimated (refine.hpp, noise.hpp); the camera model chosen
// from the data (model_choice.hpp); an error budget, the weakest direction and a verdict
// (budget.hpp).
//
// Restricted rotation (an arm that only translates, or turns about one vertical axis; plan.hpp
// RotationFreedom). With the mask pose taught everything is observable (the virtual target, or the
// per-view average). With it unknown, what the views cannot determine is found from the data, the
// views' actual relative rotations (not from the configured freedom):
//  - no rotation (largest below 2 deg): the camera's rotation is observable (the camera sees the
//    known base translations in its own frame), its translation trades one for one with the
//    mask's: flange_T_camera.tx, ty, tz are not observable;
//  - every rotation about one axis u (base frame): a move of the camera by s along the flange
//    direction R_k^T u (the same in every view) is matched by the mask moving by s along u:
//    the translation component along the flange axis nearest that direction is not observable
//    (for a SCARA with its flange z vertical, flange_T_camera.tz).
// Such a component is refused by name (CalibrationError::parameters(), kinds kNoRotation and
// kSingleRotationAxis) unless CalibrationOptions::given_flange_translation_m gives it: then the
// linear start (the translation relation of A X = Z B with the given components) and the
// refinement hold it at that value, CalibrationResult::held states it, and its stddev is 0 (not
// estimated), never a figure pretending to be one.
//
// Eye-to-hand (CalibrationProblem::setup = kEyeToHand; setup.hpp): the camera fixed in the cell,
// the mask on the flange,
//   base_T_camera * camera_T_mask_k = base_T_flange_k * flange_T_mask.
// With P_k = inv(base_T_flange_k) this is the equation above with X = base_T_camera in place of
// flange_T_camera and Z = flange_T_mask in place of base_T_mask, and pure flange translations stay
// pure translations of P: the linear stage (virtual target, per view, A X = Z B) runs unchanged on
// P. The refinement keeps each view's pose correction on the real base_T_flange (refine.hpp), so
// the robot's pose error keeps its model. The result's flange_T_camera / base_T_mask hold
// base_T_camera / flange_T_mask, its covariance names are "base_T_camera.rx" ... "flange_T_mask.tz",
// and the messages name them. Restricted rotation: the unobservable translation is the flange-
// mounted transform's, flange_T_mask's (the mask's offset on the flange: for a SCARA its height
// along the flange axis, flange_T_mask.tz; it trades with the camera's height in the cell), and
// given_flange_translation_m gives flange_T_mask's translation (flange x, y, z).
//
// Degenerate data is refused with CalibrationError naming what is missing; bad views are skipped
// with their reason. A result never carries a zero or non-finite stddev for an estimated unknown:
// such a solve is refused (kNotDetermined).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "handeye/core/budget.hpp"
#include "handeye/core/model_choice.hpp"
#include "handeye/core/rotation_freedom.hpp"
#include "handeye/core/problem.hpp"
#include "handeye/core/refine.hpp"

namespace handeye::core {

struct CalibrationOptions {
  bool refine = true;
  /// Which intrinsics are estimated: chosen from the data by default (model_choice.hpp), or forced.
  IntrinsicSettings intrinsics;
  /// Skip the choice and estimate what this names (among the kChoose parameters), e.g. the model an
  /// earlier solve chose: the daemon's live estimates after every view.
  std::optional<CameraModelSpec> reuse_model;
  double huber_threshold_px = 0.0;          ///< 0: automatic (refine.hpp)
  /// The flange pose error model; the declared value is CalibrationProblem::flange_pose_sigma.
  NoiseModelOptions noise;
  int min_points_per_view = 6;
  /// Views whose flange orientations differ by less than this count as pure translations.
  double same_orientation_tolerance_deg = 0.05;
  /// Outlier views (a frame that does not belong to its pose, a mislabelled view): after the
  /// refinement, a view whose reprojection RMS at its reported pose exceeds
  /// max(outlier_view_factor x the median view's, outlier_view_min_px) is dropped, listed in
  /// views_rejected, and the solve repeated without it. 0 disables.
  double outlier_view_factor = 5.0;
  double outlier_view_min_px = 1.0;
  /// Forces the per-view linear method even where the virtual target applies (for comparison).
  bool force_per_view_linear = false;
  /// What the arm can do (limits.rotation): the result notes views that rotate beyond it. What is
  /// observable is decided from the views themselves.
  RotationFreedom rotation = RotationFreedom::kFree;
  /// The translation (flange x, y, z; m) of what the flange carries, flange_T_camera's (eye_in_hand)
  /// or flange_T_mask's (eye_to_hand), where the views cannot determine it (mask pose unknown, no
  /// rotation or rotation about one axis only): held at these values and stated in the result. A
  /// value the views do determine is not used (the result notes it).
  std::array<std::optional<double>, 3> given_flange_translation_m;
};

/// An unknown the views could not determine, held at a given value instead of estimated.
struct HeldParameter {
  std::string name;    ///< covariance name: "flange_T_camera.tz" ("flange_T_mask.tz" in eye_to_hand)
  double value = 0.0;  ///< m
  std::string origin;  ///< "given"
  std::string why;     ///< why the views cannot determine it
};

/// How the flange pose error entered the estimate's weighting (NoiseModelOptions).
enum class PoseWeighting {
  kNoiseModel,  ///< per-view pose corrections with the estimated prior (generalised least squares)
  kPixelOnly,   ///< the reported poses taken as exact: it predicted the views left out better
};
/// "noise_model", "pixel_only".
std::string to_string(PoseWeighting weighting);

struct WeightingChoice {
  PoseWeighting chosen = PoseWeighting::kNoiseModel;
  bool compared = false;  ///< false: not compared (options, too few views, linear stage only)
  /// Leave-one-view-out prediction RMS (px, at the reported poses) of both.
  double loo_rms_noise_model_px = 0.0;
  double loo_rms_pixel_only_px = 0.0;
  /// With kPixelOnly: the noise model's fit that was not kept (its within-view residuals and its
  /// flange pose error estimates still describe the data: the budget uses them).
  std::optional<RefineResult> noise_model_fit;
};

struct ViewRejection {
  int view = 0;
  std::string reason;
};

struct LinearEstimate {
  Pose flange_T_camera = Pose::Identity();
  Pose base_T_mask = Pose::Identity();
  double focal_length_px = 0.0;
  std::string method;  ///< "virtual_target", "per_view", "per_view_axzb"
};

/// Of the camera's and the mask's mounts; rotations about the mount's reference axes: flange (camera)
/// and base (mask) in eye_in_hand, base (camera) and flange (mask) in eye_to_hand.
struct StandardDeviations {
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();   ///< about flange x, y, z
  Eigen::Vector3d translation_m = Eigen::Vector3d::Zero();  ///< 0 for a held component (CalibrationResult::held)
  double focal_length_px = 0.0;                             ///< 0 when held fixed
  std::optional<Eigen::Vector3d> mask_rotation_deg;         ///< about base x, y, z
  std::optional<Eigen::Vector3d> mask_translation_m;
  std::optional<Eigen::Vector2d> principal_point_px;
  std::optional<double> k1;
  std::optional<double> k2;
  std::optional<double> scale_factor_x;
};

struct CalibrationResult {
  /// The problem's set-up. In eye_to_hand the two mounts below are base_T_camera and
  /// flange_T_mask (setup.hpp names them).
  Setup setup = Setup::kEyeInHand;
  Pose flange_T_camera = Pose::Identity();  ///< the camera's mount
  Pose base_T_mask = Pose::Identity();      ///< the mask's mount
  bool mask_pose_estimated = false;
  CameraModel camera;
  CameraModel nominal_camera;  ///< the problem's camera (the nominal values the model choice starts from)
  StandardDeviations stddev;
  double reprojection_rms_px = 0.0;
  std::vector<double> view_rms_px;  ///< per used view, in the order of views_used_index
  int views_used = 0;
  int points_used = 0;
  std::vector<int> views_used_index;
  std::vector<ViewRejection> views_rejected;
  LinearEstimate linear;
  bool refined = false;
  RefineResult refinement;
  /// Which intrinsics were estimated and why.
  CameraModelChoice model;
  /// Whether the pose error entered the weighting, and the predictions that decided it.
  WeightingChoice weighting;
  /// The noise model's variances as estimated (pixel sigma, flange pose sigmas) and their origin;
  /// with the pixel-only weighting, the noise model fit's (what the data say of the robot).
  VarianceComponents noise;
  /// Leave-one-view-out prediction RMS (px) of the solution, linearised (refine.hpp).
  double loo_prediction_rms_px = 0.0;
  ErrorBudget budget;
  WeakestDirection weakest;
  Verdict verdict = Verdict::kConsistent;
  /// Components held at given values because the views cannot determine them (empty: none).
  std::vector<HeldParameter> held;
  /// The budget, the model choice, the weakest direction and what was held, in words (budget.hpp).
  std::vector<std::string> notes;
};

CalibrationResult calibrate(const CalibrationProblem& problem, const CalibrationOptions& options = {});

/// Leave-one-out stability: the calibration solved again without each used view in turn.
struct LeaveOneOutView {
  int view = 0;               ///< index into problem.views
  double rotation_deg = 0.0;  ///< how far flange_T_camera moved without it
  double translation_m = 0.0;
  /// The largest change over the six axes in units of the full result's standard deviation;
  /// +infinity when the calibration is refused without this view (`refused` says why).
  double normalised = 0.0;
  std::string refused;
};
struct LeaveOneOut {
  std::vector<LeaveOneOutView> views;  ///< one per used view
  double max_rotation_deg = 0.0;
  double max_translation_m = 0.0;
  double max_normalised = 0.0;
  int worst_view = -1;                 ///< the view with the largest normalised change
  /// Jackknife standard errors of flange_T_camera over the folds, per axis (rotation about the
  /// flange axes, as the stddevs): sqrt((n - 1) / n sum_k (x_k - mean)^2), and their ratio to the
  /// result's stddevs (1: they agree). Zero when fewer than 3 folds were solved.
  Eigen::Vector3d jackknife_rotation_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d jackknife_translation_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d jackknife_ratio_rotation = Eigen::Vector3d::Zero();
  Eigen::Vector3d jackknife_ratio_translation = Eigen::Vector3d::Zero();
  int folds_solved = 0;
};
/// Solves once per used view of `full` (with options and the full result's camera model, outlier
/// rejection off). Removing one of n comparable views moves the answer by about sigma / sqrt(n - 1)
/// per axis, so a change of several sigma means the result rests on that view; the spread of the
/// folds gives the jackknife standard errors.
LeaveOneOut leave_one_out(const CalibrationProblem& problem, const CalibrationResult& full,
                          const CalibrationOptions& options = {});

/// One view alone, through the reduced line system and eq. 14: mask_T_camera. camera.focal_length_px
/// is used when the view cannot observe the focal length (near fronto-parallel), or always with
/// fix_focal. Throws CalibrationError when the view cannot give a pose: kTooFewPoints (too few mask
/// lines), kNotDetermined (its line system is rank deficient), kMaskBehindCamera (no linear
/// solution has the mask in front of the camera); what() says which, with the counts.
struct SingleViewPose {
  Pose mask_T_camera = Pose::Identity();
  double focal_length_px = 0.0;
  bool focal_observable = false;
};
SingleViewPose single_view_pose(const View& view, const MaskSpec& mask, const CameraModel& camera, bool fix_focal = false);

/// Variance of the line equation r^T M L (eq. 9) for the total-least-squares line through `pts`
/// (centred pixels) under unit, independent pixel noise, to first order: the weighting the linear
/// stage gives each line.
double line_equation_variance(const Eigen::Matrix3d& M, const Eigen::Vector3d& world_dir,
                              const std::vector<Eigen::Vector2d>& pts);

/// Robot-world/hand-eye calibration A_k X = Z B_k (closed form, Kronecker product; Li et al.
/// 2010): returns X, Z. Needs >= 3 poses with rotations about >= 2 axes.
std::pair<Pose, Pose> solve_ax_zb(const std::vector<Pose>& A, const std::vector<Pose>& B);

}  // namespace handeye::core
