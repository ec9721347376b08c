// Next-best-view planning: among candidate flange poses around the start pose, the one whose view
// is predicted to shrink the uncertainty of flange_T_camera most.
//
// Prediction. The current estimate (a CalibrationResult of the views so far) gives the unknowns,
// the camera model it estimated, and its noise model: pixel sigma and, when its weighting uses
// them, the flange pose sigmas. Each used view contributes its reduced information (refine.hpp
// view_information: the pixel information with the view's 6-DOF pose correction, prior N(0, S),
// eliminated by the Schur complement), exactly the block the solver adds. A candidate's view is
// predicted as the whole mask projected with the estimate; its block is formed the same way and
// added, and the covariance of flange_T_camera is the 6 x 6 corner of the inverse of the sum: the
// noise model's covariance (refine.hpp covariance_noise_model). The estimate's view-scatter scale
// (covariance_scale) is left out of the choice: it multiplies every candidate alike, and it is
// estimated again from the views once the next one is in.
//
// Criterion: the largest of sigma_r,i / target_rotation_deg and sigma_t,i / target_translation_m
// over the six axes of flange_T_camera (docs/method.md says why: the procedure stops when every
// axis meets its target, so the largest ratio is what stands between a run and its stop; a
// log-determinant would also reward shrinking axes already far below target).
//
// Candidates: translations along the camera axes and distance changes at the start orientation,
// views orbiting the mask centre at two tilts in several azimuths (with distance changes; these
// span the distance from the start the limits allow, as only they separate the principal point
// from the translation across the viewing axis with the mask taught), each
// also spun about the viewing axis, and turns about the vertical line (base z) through the mask
// centre; AllowedMotions switches each kind of rotation on or off, and choose_next_view keeps only
// those limits.rotation allows (allowed_motions: kNone none, kAboutBaseZ the turns about base z).
// Eye-to-hand (PlanScene::setup): the camera is fixed and the flange carries the mask, so the same
// views relative to the camera are made by moving the mask: lateral and distance steps along the
// fixed camera's axes, the mask turned about its centre across the line of sight (the orbits) and
// about base z, spun about the line of sight; flange_T_camera and base_T_mask then stand for
// base_T_camera and flange_T_mask throughout (setup.hpp), and the prediction is the eye-to-hand
// solver's (the pose corrections on the real base_T_flange: refine.hpp).
// Every candidate is checked
// by check_view_pose (limits, whole-mask visibility with the current estimate); nothing unchecked
// is ever returned.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/plan.hpp"

namespace handeye::core {

/// What motions the arm may make away from the start pose. Translations are always allowed.
struct AllowedMotions {
  bool tilt = true;  ///< viewing direction changes (orbits about the mask centre)
  bool spin = true;  ///< rotations about the viewing axis
  bool yaw = true;   ///< rotations about the base's vertical axis (z), through the mask centre
};
/// The candidate motions for an arm of this rotation freedom (kFree: tilt and spin, the six-axis
/// candidates; kNone: none; kAboutBaseZ: yaw).
AllowedMotions allowed_motions(RotationFreedom freedom);

struct CandidateOptions {
  double translation_m = 0.04;  ///< lateral step along the camera x, y axes
  double distance_m = 0.04;     ///< step along the viewing axis (closer, farther)
  /// Distance changes in steps of distance_m up to this far each way (at least one step), the
  /// last at most this less limit_margin_m; choose_next_view sets 0 to
  /// limits.max_distance_from_start_m and the margin to 1 mm (the start is the pose as read: a move
  /// to the limit itself would keep it only within the reading's flange pose error).
  double distance_range_m = 0.0;
  double limit_margin_m = 0.0;
  /// Lateral steps at the start orientation in steps of translation_m up to this far along each
  /// camera axis (at least one step; 0: one step).
  double lateral_range_m = 0.0;
  double tilt_deg = 20.0;       ///< orbits at half and at the full tilt
  int azimuths = 8;
  double spin_deg = 25.0;       ///< about the viewing axis, both ways
  double yaw_deg = 25.0;        ///< about base z, both ways, at half and at the full angle
  AllowedMotions allowed;
};

/// Candidate flange poses around scene.start_base_T_flange, unchecked (check_view_pose decides).
std::vector<Pose> view_candidates(const PlanScene& scene, const CandidateOptions& options);

/// The stddevs that count as met (both > 0).
struct UncertaintyTarget {
  double rotation_deg = 0.01;
  double translation_m = 1e-4;
};

/// Standard deviations of flange_T_camera and the criterion (largest stddev / target).
struct PredictedStddev {
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation_m = Eigen::Vector3d::Zero();
  double criterion = 0.0;
};

/// Stddevs of a 6 x 6 covariance of flange_T_camera (rx ry rz in rad, tx ty tz in m).
PredictedStddev stddev_of(const Eigen::Matrix<double, 6, 6>& covariance, const UncertaintyTarget& target);

/// Predicts flange_T_camera's covariance after one more view, from a problem and its estimate.
class CovariancePredictor {
 public:
  /// `estimate` must come from calibrate(problem, ...) and be refined. Throws CalibrationError
  /// (kNotDetermined) when the used views' information is singular.
  CovariancePredictor(const CalibrationProblem& problem, const CalibrationResult& estimate);

  /// flange_T_camera's noise-model covariance now (at the reported poses, points weighted 1).
  [[nodiscard]] Eigen::Matrix<double, 6, 6> now() const;
  /// After adding a view at base_T_flange (reported), its points the whole mask projected with the
  /// estimate. The caller checks the pose (visibility, limits) first.
  [[nodiscard]] Eigen::Matrix<double, 6, 6> with_view(const Pose& base_T_flange) const;

  /// The view-scatter ratio the solver's linearised jackknife is expected to find (refine.cpp
  /// view_scatter: the mean over flange_T_camera's axes of jackknife / noise-model variance), and
  /// the covariance scale it would apply (the ratio where it passes the solver's threshold
  /// 1 + 2 sqrt(2 / (n - 1)), else 1): now, or with the candidate view added. Dropping view k of
  /// information H_k from H moves the estimate by a vector of expected covariance
  /// (H - H_k)^-1 - H^-1, so the expected jackknife covariance is (n - 1) / n times their sum over
  /// the views: H^-1 when every view carries an equal share, more when one view carries much of it.
  struct Scatter {
    double ratio = 1.0;
    double scale = 1.0;
  };
  [[nodiscard]] Scatter expected_scatter() const;
  [[nodiscard]] Scatter expected_scatter(const Pose& base_T_flange) const;

 private:
  [[nodiscard]] Eigen::Matrix<double, 6, 6> corner_of(const Eigen::MatrixXd& H) const;
  [[nodiscard]] Eigen::MatrixXd candidate_block(const Pose& base_T_flange) const;
  [[nodiscard]] Scatter scatter_of(const Eigen::MatrixXd& H, const Eigen::MatrixXd* extra) const;

  CalibrationProblem candidate_;  // one view: the candidate's predicted observations
  ModelParameters parameters_;
  RefineOptions options_;
  double sigma_px_ = 0.0;
  FlangePoseSigma flange_;
  Eigen::MatrixXd H_;  // reduced information of the used views
  std::vector<Eigen::MatrixXd> blocks_;  // ... view by view
  std::vector<int> free_;  // the unknowns not held (CalibrationResult::held): their block is inverted
};

/// Why the chooser returned what it did.
enum class NextViewStatus {
  kChosen,       ///< base_T_flange is the next view
  kTargetMet,    ///< the estimate already meets the target
  kNoCandidate,  ///< every candidate failed its checks
  kNoGain,       ///< no candidate reduces the criterion by min_relative_gain
};
/// "chosen", "target_met", "no_candidate", "no_gain".
std::string to_string(NextViewStatus status);

/// How candidates are ranked (all on flange_T_camera's covariance with each axis in units of its
/// target: rotation axes / target_rotation_deg, translation axes / target_translation_m).
enum class NextViewCriterion {
  kLargestRatio,      ///< the largest stddev / target (what the stop rule looks at)
  kSumOfSquares,      ///< the sum over the six axes of (stddev / target)^2 (A-optimal, scaled)
  kLogDeterminant,    ///< log det of the scaled covariance (D-optimal)
};

/// The ranking score of a 6 x 6 covariance of flange_T_camera under a criterion (smaller: better).
double criterion_score(const Eigen::Matrix<double, 6, 6>& covariance, const UncertaintyTarget& target,
                       NextViewCriterion criterion);

struct NextViewOptions {
  NextViewCriterion criterion = NextViewCriterion::kLargestRatio;
  CandidateOptions candidates;
  UncertaintyTarget target;
  double margin_px = 20.0;  ///< every mask point this far inside the image (check_view_pose)
  /// The best candidate must reduce the score by at least this fraction, in stddev units (the
  /// largest scaled stddev, the root of the sum of squares, the geometric mean stddev); less
  /// means more views barely help (the prior on the pose error, a degenerate direction): stop.
  double min_relative_gain = 0.01;
  /// Rank (and judge the gain) on the noise model's covariance times the covariance scale the
  /// solver's view scatter is expected to apply with the view added (CovariancePredictor::
  /// expected_scatter): a view that carries most of the information in some direction is
  /// predicted to shrink the noise-model covariance, but its leave-one-out deviation raises the
  /// view-scatter scale the reported stddevs carry. false: the noise model's covariance alone.
  bool foresee_scatter = true;
  /// ... while the foreseen ratio of the views so far is below this (above it single views carry
  /// whole directions alone, as the taught mask's seed translations do, and the noise model ranks).
  double max_foreseen_ratio = 10.0;
  /// A candidate within both of these of a pose in `avoid` (a view that failed fails again) and,
  /// unless repeats_allowed, of a view already taken (the problem's views) is refused.
  double min_separation_m = 0.02;
  double min_separation_deg = 3.0;
  /// Poses whose view failed (not detected, no frame): never chosen again.
  std::vector<Pose> avoid;
  /// Whether a view already taken may be chosen again. Allowed by default: a repeat averages the
  /// flange pose error and the pixel noise again, and foresee_scatter already counts what a repeat
  /// does to the view scatter (measured on adaptive_report: refusing repeats cost the taught mask
  /// 2 views to 0.01 deg / 0.1 mm and did not help with it unknown).
  bool repeats_allowed = true;
  /// Only candidates at the start orientation (adaptive_step sets it with the mask taught until
  /// the linear start, the virtual target over the views at one orientation, survives any one
  /// view left out, as the final validation's leave-one-out solves need).
  bool start_orientation_only = false;
};

struct NextView {
  NextViewStatus status = NextViewStatus::kNoCandidate;
  Pose base_T_flange = Pose::Identity();  ///< with kChosen: passed check_view_pose
  PredictedStddev now;                    ///< the estimate's reported stddevs (scaled; calibrate.hpp)
  /// The noise model's stddevs now and, for the best candidate (unless kTargetMet or
  /// kNoCandidate), after it: the gain is their ratio.
  PredictedStddev now_noise_model;
  PredictedStddev predicted;
  double score_now = 0.0;        ///< criterion_score of the noise model's covariance now (times scale_now)
  double score_predicted = 0.0;  ///< ... and after the best candidate (times scale_predicted)
  /// The expected covariance scales (NextViewOptions::foresee_scatter; 1 without): predicted
  /// carries scale_predicted, now_noise_model none.
  double scale_now = 1.0;
  double scale_predicted = 1.0;
  int candidates = 0;                     ///< generated
  int rejected = 0;                       ///< failed check_view_pose
  PoseCheck first_rejection;              ///< the first failed check (ok() when none failed)
};

/// Whether every dot of the mask, with its radius (MaskSpec::dot_diameter_m, the origin dot's
/// origin_dot_diameter_m for a modified circle grid), images at least margin_px inside the image
/// from base_T_flange with the scene's estimate: check_view_pose checks the dot centres only, and
/// close up a dot's edge (the origin dot's first) leaves the image before its centre does. For a
/// modified circle grid with both diameters known, also whether the origin dot images distinctly
/// larger than every other dot (close up and tilted, a near dot can image as large as the far
/// origin dot, and the detector refuses the view as ambiguous).
PoseCheck check_dot_extent(const Pose& base_T_flange, const PlanScene& scene, double margin_px);

/// Chooses the next view. scene gives the start pose, image size and mask; its flange_T_camera,
/// base_T_mask and camera are replaced by the estimate's for the visibility checks. The candidates'
/// motions are those options.candidates.allowed and limits.rotation both allow.
NextView choose_next_view(const CalibrationProblem& problem, const CalibrationResult& estimate, const PlanScene& scene,
                          const PlanLimits& limits, const NextViewOptions& options);

/// The adaptive plan: the fixed plan's first views until the estimate is determined, then each
/// next view chosen by choose_next_view from the live estimate.
///
/// Seeds: the linear start needs them. With the mask taught the virtual target needs translations
/// at one orientation spanning two directions: the start, the translation plan's first step, and
/// (seed_distance) the start and the plan's second step moved closer, 4 views. With the mask unknown (tilted plan) the
/// A X = Z B start needs 3 poses rotated about two axes; a fourth gives the first refinement some
/// redundancy: 4 views.
struct AdaptiveOptions {
  int seed_views = 4;
  int views = 18;  ///< the budget: views taken at most (the seeds included)
  /// Below this many views the plan does not end on the target or on a small gain (a calibration
  /// needs them: procedure.min_views); the best candidate is taken all the same.
  int min_views = 6;
  /// With the mask taught (problem.base_T_mask given), the seeds after the start that keep the
  /// start orientation (the translation plan's steps) moved along the viewing axis by the largest
  /// distance change that passes check_view_pose and check_dot_extent, in steps of
  /// next.candidates.distance_m up to the distance limit less 1 mm (next.candidates.distance_range_m,
  /// 0: limits.max_distance_from_start_m), closer first or farther first; a seed no distance change
  /// lets pass stays. kPlan: the fixed plan's seeds as they are (docs/method.md, the oracle bound).
  /// kStartCloser: the fixed plan's first step (lateral) kept, then the start and the plan's
  /// second step (the other lateral axis), and so on, each moved along the viewing axis that way
  /// (closer first): the linear start then survives any one seed left out (the final validation's
  /// leave-one-out solves), which the start moved closer twice did not.
  enum class SeedDistance { kPlan, kCloserFirst, kFartherFirst, kStartCloser };
  /// kPlan by default: with kStartCloser a run through the processes (System.TheAdaptivePlan...)
  /// met its target in 7 views and then failed the final validation (without the start the
  /// virtual target's translations were refused as parallel: the chosen views, all along the
  /// viewing axis, outweigh the seeds' lateral steps); docs/benchmarks.md has both.
  SeedDistance seed_distance = SeedDistance::kPlan;
  /// Whether next.target ends the plan (kTargetMet). false: no target is configured, next.target
  /// only gives the units the criterion weighs rotation against translation in.
  bool stop_at_target = true;
  NextViewOptions next;
};

struct AdaptiveStep {
  enum class Kind {
    kSeed,      ///< a fixed plan view (before the estimate is determined)
    kChosen,    ///< chosen from the estimate (choice says what it predicts)
    kFallback,  ///< no estimate after the seeds: the fixed plan's next view
    kStop,      ///< budget used, target met, no candidate or no gain (choice.status says which)
  };
  Kind kind = Kind::kStop;
  Pose base_T_flange = Pose::Identity();  ///< unless kStop: passed check_view_pose
  NextView choice;                        ///< with kChosen and kStop after the seeds
  bool budget_used = false;               ///< kStop because the budget is used
};

/// The view after `views_taken` views (the start view included), given the fixed plan (its poses
/// checked by plan_views) and the latest estimate of `problem` (null: none yet; an estimate whose
/// views do not determine the prediction counts as none). The caller checks every pose again right
/// before commanding it.
AdaptiveStep adaptive_step(const Plan& fixed, int views_taken, const CalibrationProblem& problem,
                           const CalibrationResult* estimate, const PlanScene& scene, const PlanLimits& limits,
                           const AdaptiveOptions& options);

}  // namespace handeye::core
