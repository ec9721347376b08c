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
// Refinement: all unknowns on reprojection error with a Huber loss (refine.hpp).
//
// Degenerate data is refused with CalibrationError naming what is missing; bad views are skipped
// with their reason.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "handeye/core/problem.hpp"
#include "handeye/core/refine.hpp"

namespace handeye::core {

struct CalibrationOptions {
  bool refine = true;
  bool estimate_focal_length = true;
  bool estimate_principal_point = false;
  bool estimate_distortion = false;
  bool estimate_aspect = false;             ///< the horizontal scale factor S_x (fx != fy)
  double huber_threshold_px = 0.0;          ///< 0: automatic (refine.hpp)
  /// Noise of the reported flange poses, per axis, propagated into the standard deviations (0:
  /// pixel noise only). Set it from the robot's repeatability and its protocol's resolution.
  double flange_translation_sigma_m = 0.0;
  double flange_rotation_sigma_deg = 0.0;
  int min_points_per_view = 6;
  /// Views whose flange orientations differ by less than this count as pure translations.
  double same_orientation_tolerance_deg = 0.05;
  /// Outlier views (a frame that does not belong to its pose, a mislabelled view): after the
  /// refinement, a view whose reprojection RMS exceeds max(outlier_view_factor x the median view
  /// RMS, outlier_view_min_px) is dropped, listed in views_rejected, and the solve repeated without
  /// it. 0 disables.
  double outlier_view_factor = 5.0;
  double outlier_view_min_px = 1.0;
  /// Forces the per-view linear method even where the virtual target applies (for comparison).
  bool force_per_view_linear = false;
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

struct StandardDeviations {
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();   ///< about flange x, y, z
  Eigen::Vector3d translation_m = Eigen::Vector3d::Zero();
  double focal_length_px = 0.0;                             ///< 0 when held fixed
  std::optional<Eigen::Vector3d> mask_rotation_deg;         ///< about base x, y, z
  std::optional<Eigen::Vector3d> mask_translation_m;
  std::optional<Eigen::Vector2d> principal_point_px;
  std::optional<Eigen::Vector2d> distortion;                ///< k1, k2
  std::optional<double> scale_factor_x;
};

struct CalibrationResult {
  Pose flange_T_camera = Pose::Identity();
  Pose base_T_mask = Pose::Identity();
  bool mask_pose_estimated = false;
  CameraModel camera;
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
};
/// Solves once per used view of `full` (with options, outlier rejection off). Removing one of n
/// comparable views moves the answer by about sigma / sqrt(n - 1) per axis, so a change of several
/// sigma means the result rests on that view.
LeaveOneOut leave_one_out(const CalibrationProblem& problem, const CalibrationResult& full,
                          const CalibrationOptions& options = {});

/// One view alone, through the reduced line system and eq. 14: mask_T_camera. camera.focal_length_px
/// is used when the view cannot observe the focal length (near fronto-parallel), or always with
/// fix_focal. Returns nullopt with `reason` set when the view cannot give a pose.
struct SingleViewPose {
  Pose mask_T_camera = Pose::Identity();
  double focal_length_px = 0.0;
  bool focal_observable = false;
};
std::optional<SingleViewPose> single_view_pose(const View& view, const MaskGeometry& mask,
                                               const CameraModel& camera, std::string& reason,
                                               bool fix_focal = false);

/// Variance of the line equation r^T M L (eq. 9) for the total-least-squares line through `pts`
/// (centred pixels) under unit, independent pixel noise, to first order: the weighting the linear
/// stage gives each line.
double line_equation_variance(const Eigen::Matrix3d& M, const Eigen::Vector3d& world_dir,
                              const std::vector<Eigen::Vector2d>& pts);

/// Robot-world/hand-eye calibration A_k X = Z B_k (closed form, Kronecker product; Li et al.
/// 2010): returns X, Z. Needs >= 3 poses with rotations about >= 2 axes.
std::pair<Pose, Pose> solve_ax_zb(const std::vector<Pose>& A, const std::vector<Pose>& B);

}  // namespace handeye::core
