// The figures a calibration report shows, computed from a stored result and its session: how the
// estimate converged as views were added, and the residual of every mask point. Pure numbers (core
// and io types); report.hpp renders them.
#pragma once

#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/io/session.hpp"

namespace handeye::report {

/// The solver options that reproduce the model a stored result was solved with: every parameter
/// with a standard deviation estimated, the others held; refined unless the result says it was
/// not; the session's declared flange pose noise.
core::CalibrationOptions options_of(const io::StoredResult& result, const io::Session& session);

/// The camera of a result for predicting pixels: the result's intrinsics, with the session's pixel
/// size when the result does not record one.
core::CameraModel camera_of(const io::StoredResult& result, const io::Session& session);

/// The fewest views the convergence starts from (the procedure's first live estimate).
inline constexpr int kConvergenceMinViews = 3;

/// The calibration from the first `views` views of a problem.
struct ConvergenceStep {
  int views = 0;
  bool solved = false;
  std::string refused;  ///< why not, when !solved
  core::Pose flange_T_camera = core::Pose::Identity();
  core::StandardDeviations stddev;
};

/// Solves with the first k views of `problem` (in its order) for k = kConvergenceMinViews .. n,
/// each k its own core::calibrate with `options`; a refused k is kept with its reason. Empty when
/// the problem has fewer views than kConvergenceMinViews.
std::vector<ConvergenceStep> convergence(const core::CalibrationProblem& problem, const core::CalibrationOptions& options);

struct PointResidual {
  int row = 0;
  int col = 0;
  Eigen::Vector2d observed_px{0.0, 0.0};   ///< as detected
  Eigen::Vector2d predicted_px{0.0, 0.0};  ///< projected with the result's parameters
};

/// A view's residuals at the result's parameters and the view's reported flange pose:
/// observed - predicted per point.
struct ViewResiduals {
  std::vector<PointResidual> points;  ///< points that project (in front of the camera)
  double rms_px = 0.0;                ///< RMS of |observed - predicted| over `points`
  int behind_camera = 0;              ///< points the result puts behind the camera (not in `points`)
};

/// flange_T_camera, base_T_mask: the two mounts of `setup` (base_T_camera, flange_T_mask in eye_to_hand).
ViewResiduals view_residuals(const core::View& view, const core::MaskSpec& mask, const core::Pose& flange_T_camera,
                             const core::Pose& base_T_mask, const core::CameraModel& camera, core::Setup setup = core::Setup::kEyeInHand);

}  // namespace handeye::report
