// The noise model of a calibration: pixel noise and the error of the reported flange poses.
//
// Every detected point carries independent pixel noise of sigma_px per coordinate. Every view's
// reported flange pose is the true one perturbed on the left by a 6-vector delta_k (rotation
// vector about the base axes through the flange origin, then translation):
//   base_T_flange_reported = perturb_left(base_T_flange_true, delta_k),
//   delta_k ~ N(0, S),  S = diag(s_r^2 I3, s_t^2 I3),
// independent between views. s_r, s_t are the flange rotation and translation sigmas per axis.
// The estimator (refine.hpp) gives each view a correction with exactly this prior, and estimates
// sigma_px^2, s_r^2, s_t^2 from the data by restricted maximum likelihood (variance_components.hpp);
// a declared value enters as a prior, never as a fixed truth.
#pragma once

#include <string>

namespace handeye::core {

/// Flange pose error per axis: a robot's repeatability, resolution and kinematic error as seen in
/// the reported poses (the datasheet value, or an estimate).
struct FlangePoseSigma {
  double translation_m = 0.0;
  double rotation_deg = 0.0;
  bool operator==(const FlangePoseSigma&) const = default;
};

/// Where a variance in the result comes from.
enum class VarianceOrigin {
  kEstimated,           ///< from the data alone (restricted maximum likelihood)
  kEstimatedWithPrior,  ///< from the data, with the declared value as a prior
  kDeclared,            ///< too few views to estimate it: the declared value
  kDefault,             ///< too few views and nothing declared: the stated default
  kFixed,               ///< held at a value the caller gave (RefineOptions::variances)
};

/// Short name of an origin ("estimated", "estimated_with_prior", "declared", "default", "fixed").
std::string to_string(VarianceOrigin origin);

/// The variances of the noise model, their origin and how much the data had to say about each.
struct VarianceComponents {
  double pixel_sigma_px = 0.0;                 ///< per coordinate
  FlangePoseSigma flange;                      ///< per axis
  VarianceOrigin pixel_origin = VarianceOrigin::kEstimated;
  VarianceOrigin flange_origin = VarianceOrigin::kEstimated;
  /// Redundancy (degrees of freedom the data give) of each group: the pixel residuals, the three
  /// rotation and the three translation components of the views' pose corrections. A pose group's
  /// redundancy near 0 means the data cannot tell that error from pixel noise.
  double redundancy_pixel = 0.0;
  double redundancy_flange_rotation = 0.0;
  double redundancy_flange_translation = 0.0;
  /// True when an estimated flange sigma sits at the lower bound: the pose error is below what
  /// these views resolve (reported as 0).
  bool flange_rotation_unresolved = false;
  bool flange_translation_unresolved = false;
  /// True when an estimate sits at its upper bound (NoiseModelOptions::max_flange).
  bool flange_rotation_at_bound = false;
  bool flange_translation_at_bound = false;
};

/// How the flange pose error enters a solve.
struct NoiseModelOptions {
  /// Per-view pose corrections with the prior above. false: the reported poses are taken as exact
  /// (pixel noise only).
  bool pose_corrections = true;
  /// With pose corrections: also solve with pixel noise only, and keep that when it predicts the
  /// views left out (at their reported poses) better by more than one standard error. It does when
  /// the robot's errors are systematic (correlated between views) rather than independent per view:
  /// weighting them as independent then costs prediction.
  bool choose_weighting = true;
  /// Estimate the variances from the data (true), or hold them at `declared` / the default.
  bool estimate = true;
  /// Below this many views the flange sigmas are not estimated: the declared value is used, or,
  /// with nothing declared, `default_flange`.
  int min_views_for_flange_estimate = 6;
  /// Weight of a declared value as an inverse-gamma prior, in pseudo-observations per group (each
  /// view gives 3 per group): 6 counts as much as two views.
  double prior_pseudo_observations = 6.0;
  /// Used below the minimum of views when nothing is declared: a good industrial arm's
  /// repeatability as seen in its reported poses.
  FlangePoseSigma default_flange{1e-4, 0.01};
  /// Upper bounds of an estimate. Independent per-view errors beyond these are not what an
  /// industrial arm's reported poses show: data that ask for more have a model misfit or a
  /// systematic error, and the estimate stops here (VarianceComponents says so; the views' scatter
  /// then shows in the stddevs through scale_to_view_scatter).
  FlangePoseSigma max_flange{2e-3, 0.2};
  /// The views' own scatter: when the linearised jackknife over leave-one-view-out folds says
  /// flange_T_camera varies more than the noise model's covariance (on average over its six axes),
  /// by more than sampling explains (1 + 2 sqrt(2 / (views - 1))), the covariance is scaled up by
  /// that ratio. Errors the model does not describe (systematic robot error, a camera model that
  /// does not fit) then still show in the stddevs.
  bool scale_to_view_scatter = true;
  /// One view's rotation and translation errors look much alike in its image (a small tilt and a
  /// small shift move the points the same way), so the data split them poorly. Without a declared
  /// value the split gets a weak prior from how a serial arm's joint errors propagate: translation
  /// sigma about ratio_lever_m x rotation sigma (rad), within a factor ratio_spread (one sigma of
  /// the log ratio). 0 disables.
  double ratio_lever_m = 0.5;
  double ratio_spread = 4.0;
};

}  // namespace handeye::core
