// The camera model chosen from the data: which intrinsics a calibration estimates.
//
// Candidates, from the simplest: f; f, k1; f, cx cy; f, cx cy, k1; f, cx cy, k1, k2; and the same
// three with S_x (fx != fy). A parameter the caller forces (IntrinsicSetting::kEstimate / kHold)
// is in / out of every candidate. Each candidate is solved with the full noise model (pose
// corrections, estimated variances) and scored by its leave-one-view-out prediction: each view
// predicted from the others with its pose correction at 0 (linearised at the candidate's
// solution), -2 log of its predictive density summed over views. A candidate is admissible when
// every intrinsic it adds is observable: its posterior stddev under a fifth of its plausible range
// (principal point: 5 % of the image diagonal; S_x: 0.02; k1, k2: 0.5) and no view indispensable.
// The choice is the simplest admissible candidate that the best does not beat significantly: by
// more than the likelihood-ratio test's threshold at the significance level (p parameters more
// that fit only noise lower the summed deviance by about chi-square(p) - 2 p: the margin is
// chi-square(p)'s 1 - significance quantile less 2 p), and by more than one standard error of the
// paired per-view difference (the views agree, not one view).
#pragma once

#include <string>
#include <vector>

#include "handeye/core/refine.hpp"

namespace handeye::core {

enum class Intrinsic { kFocalLength, kPrincipalPoint, kAspect, kK1, kK2 };
/// "focal_length", "principal_point", "scale_factor_x", "k1", "k2".
std::string to_string(Intrinsic parameter);

/// What the caller says about one intrinsic.
enum class IntrinsicSetting {
  kChoose,    ///< decided from the data
  kEstimate,  ///< always estimated (a flag such as --free-principal-point)
  kHold,      ///< held at the nominal value (--fix-focal-length)
};

struct IntrinsicSettings {
  IntrinsicSetting focal_length = IntrinsicSetting::kEstimate;
  IntrinsicSetting principal_point = IntrinsicSetting::kChoose;
  IntrinsicSetting aspect = IntrinsicSetting::kChoose;
  IntrinsicSetting k1 = IntrinsicSetting::kChoose;
  IntrinsicSetting k2 = IntrinsicSetting::kChoose;
  [[nodiscard]] IntrinsicSetting of(Intrinsic parameter) const;
};

/// Why an intrinsic is estimated or held.
enum class ChoiceReason {
  kForcedEstimate,      ///< the caller asked for it
  kForcedHold,          ///< the caller asked to hold it
  kReused,              ///< the model was given (a live estimate), not chosen here
  kPredictsBetter,      ///< estimated: the views are predicted better with it
  kNoBetterPrediction,  ///< held: estimating it does not predict the views better
  kNotDetermined,       ///< held: its stddev is not small against its plausible range
  kConfounded,          ///< held: the views cannot tell it from another unknown
  kTooFewViews,         ///< held: without any one view the rest cannot determine it
};
/// "forced_estimate", "forced_hold", "reused", "predicts_better", "no_better_prediction",
/// "not_determined", "confounded", "too_few_views".
std::string to_string(ChoiceReason reason);

struct IntrinsicChoice {
  Intrinsic parameter = Intrinsic::kFocalLength;
  bool estimated = false;
  ChoiceReason reason = ChoiceReason::kNoBetterPrediction;
  /// Its stddev in the smallest candidate that estimates it (0 when none was solved), and the
  /// plausible range the observability check compares it with (same units: px, or unitless).
  double stddev = 0.0;
  double plausible_range = 0.0;
  std::string confounded_with;  ///< for kConfounded: the unknown it trades against
  /// Leave-one-view-out RMS (px) of the chosen model and of the best admissible candidate that
  /// differs from it in this parameter (0 when there is none).
  double loo_rms_px = 0.0;
  double loo_rms_other_px = 0.0;
};

struct CandidateScore {
  CameraModelSpec spec;
  double loo_rms_px = 0.0;     ///< leave-one-view-out prediction RMS
  double rms_px = 0.0;         ///< reprojection RMS, poses corrected
  bool admissible = false;
  ChoiceReason rejected_because = ChoiceReason::kNoBetterPrediction;  ///< when not admissible
};

struct CameraModelChoice {
  CameraModelSpec chosen;
  std::vector<IntrinsicChoice> parameters;  ///< one per Intrinsic, in enum order
  std::vector<CandidateScore> candidates;   ///< what was compared (empty: not chosen here)
  double margin = 0.0;  ///< the margin on the summed predictive deviance the choice allowed
  double significance = 0.0;  ///< the significance level it was chosen at (0: not chosen here)
};

/// The candidates the settings allow, simplest first.
std::vector<CameraModelSpec> candidate_models(const IntrinsicSettings& settings);

/// A solved candidate, as the choice needs it.
struct SolvedCandidate {
  CameraModelSpec spec;
  RefineResult fit;
};

/// Plausible range of an intrinsic (the observability check's yardstick): principal point 5 % of
/// the image diagonal (px), S_x 0.02, k1 and k2 0.5, f 20 % of the nominal value.
double plausible_range(Intrinsic parameter, const CalibrationProblem& problem);

/// The significance level of the choice: on a camera that is exactly nominal, each comparison of
/// a richer candidate with a simpler one picks the richer one with about this probability.
inline constexpr double kModelChoiceSignificance = 3e-3;

/// The margin on the summed predictive deviance a candidate with `extra` parameters more must win
/// by at `significance` (the likelihood-ratio threshold less the 2 x extra the left-out views
/// charge): chi-square(extra)'s 1 - significance quantile - 2 x extra; 0 when extra <= 0.
double deviance_margin(int extra, double significance);

/// Chooses among solved candidates (each `fit` solved on the same views with its spec): the
/// admissibility check and the significance rule above.
CameraModelChoice choose_camera_model(const std::vector<SolvedCandidate>& solved, const IntrinsicSettings& settings,
                                      const CalibrationProblem& problem, double significance = kModelChoiceSignificance);

/// The record of a model that was given, not chosen (every parameter's reason: forced or reused).
CameraModelChoice given_camera_model(const CameraModelSpec& spec, const IntrinsicSettings& settings, bool reused);

}  // namespace handeye::core
