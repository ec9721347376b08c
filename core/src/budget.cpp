#include "handeye/core/budget.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <sstream>

#include "handeye/core/calibrate.hpp"

namespace handeye::core {

std::string to_string(ErrorSource source) {
  switch (source) {
    case ErrorSource::kDetectionNoise: return "detection_noise";
    case ErrorSource::kRobotPoseError: return "robot_pose_error";
    case ErrorSource::kModelMisfit: return "model_misfit";
    case ErrorSource::kSystematicError: return "systematic_error";
  }
  return "unknown";
}

std::string to_string(Verdict verdict) {
  switch (verdict) {
    case Verdict::kConsistent: return "consistent";
    case Verdict::kModelMisfit: return "model_misfit";
    case Verdict::kInconsistentViews: return "inconsistent_views";
  }
  return "unknown";
}

namespace {

constexpr double kDeg = M_PI / 180.0;

// Per coordinate: the variance of the inlier residuals, and the independent part from second
// differences along the grid's rows and columns within each view: e(c-1) - 2 e(c) + e(c+1) has 6
// times the variance of independent noise, while a smooth error (one the camera model or the
// mask leaves, linear over three neighbours) cancels in it.
struct ResidualSplit {
  double total = 0.0;
  double independent = 0.0;
};

ResidualSplit split_residuals(const RefineResult& r, const CalibrationProblem& used) {
  double sum_e = 0, sum_d = 0;
  long n_e = 0, n_d = 0;
  std::size_t first = 0;
  for (const View& v : used.views) {
    std::map<std::pair<int, int>, std::size_t> at;
    for (std::size_t i = 0; i < v.points.size(); ++i) {
      if (first + i < r.point_weights.size() && r.point_weights[first + i] >= 1.0) at[{v.points[i].row, v.points[i].col}] = first + i;
    }
    auto find = [&](int row, int col) {
      const auto it = at.find({row, col});
      return it == at.end() ? std::optional<std::size_t>() : std::optional<std::size_t>(it->second);
    };
    for (const auto& [rc, i] : at) {
      sum_e += r.point_residuals_px[i].squaredNorm();
      ++n_e;
      for (const auto& step : {std::pair{0, 1}, std::pair{1, 0}}) {
        const auto a = find(rc.first - step.first, rc.second - step.second), b = find(rc.first + step.first, rc.second + step.second);
        if (!a || !b) continue;
        sum_d += (r.point_residuals_px[*a] - 2.0 * r.point_residuals_px[i] + r.point_residuals_px[*b]).squaredNorm();
        ++n_d;
      }
    }
    first += v.points.size();
  }
  ResidualSplit s;
  if (n_e == 0) return s;
  // The fit absorbs part of the noise: scale by residuals / redundancy.
  const double N = 2.0 * static_cast<double>(r.point_residuals_px.size());
  const double shrink = r.variances.redundancy_pixel > 0 ? N / r.variances.redundancy_pixel : 1.0;
  s.total = shrink * sum_e / (2.0 * static_cast<double>(n_e));
  s.independent = n_d ? shrink * sum_d / (12.0 * static_cast<double>(n_d)) : s.total;
  return s;
}

double block_share(const Eigen::MatrixXd& part, const Eigen::MatrixXd& total, int start) {
  const double t = total.block(start, start, 3, 3).trace();
  return t > 0 ? std::clamp(part.block(start, start, 3, 3).trace() / t, 0.0, 1.0) : 0.0;
}

}  // namespace

ErrorBudget error_budget(const CalibrationResult& result, const CalibrationProblem& used) {
  ErrorBudget b;
  const RefineResult& r = result.refinement;
  const RefineResult& model_fit = result.weighting.noise_model_fit ? *result.weighting.noise_model_fit : r;
  const ResidualSplit s = split_residuals(model_fit, used);
  b.detection_noise_px = std::sqrt(std::min(s.independent, s.total));
  b.model_misfit_px = std::sqrt(std::max(0.0, s.total - s.independent));
  b.pixel_sigma_px = result.noise.pixel_sigma_px;
  b.robot_pose_error = result.noise.flange;
  b.robot_pose_origin = result.noise.flange_origin;
  if (r.covariance.rows() >= 6 && r.covariance_from_pose_error.rows() == r.covariance.rows()) {
    b.robot_share_rotation = block_share(r.covariance_from_pose_error, r.covariance, 0);
    b.robot_share_translation = block_share(r.covariance_from_pose_error, r.covariance, 3);
  }
  b.systematic_variance_factor = r.covariance_scale;
  if (r.covariance_scale > 1.0) {
    b.dominant = ErrorSource::kSystematicError;
  } else if (0.5 * (b.robot_share_rotation + b.robot_share_translation) > 0.5) {
    b.dominant = ErrorSource::kRobotPoseError;
  } else if (b.model_misfit_px > b.detection_noise_px) {
    b.dominant = ErrorSource::kModelMisfit;
  } else {
    b.dominant = ErrorSource::kDetectionNoise;
  }
  return b;
}

Verdict verdict_of(const ErrorBudget& b) {
  if (b.systematic_variance_factor > 1.0) return Verdict::kInconsistentViews;
  return b.model_misfit_px > b.detection_noise_px && b.model_misfit_px > 0.1 ? Verdict::kModelMisfit : Verdict::kConsistent;
}

WeakestDirection weakest_direction(const CalibrationResult& result, const CalibrationProblem& used) {
  WeakestDirection w;
  const Eigen::MatrixXd& C = result.refinement.covariance;
  if (C.rows() < 6) return w;
  double dist = 0;
  const Eigen::Vector3d centre((used.mask.cols - 1) * used.mask.pitch_m / 2, (used.mask.rows - 1) * used.mask.pitch_m / 2, 0);
  for (const View& v : used.views) {
    if (result.setup == Setup::kEyeToHand) {
      dist += (camera_T_mask_of(result.setup, v.base_T_flange, result.flange_T_camera, result.base_T_mask) * centre).norm();
    } else {
      dist += ((v.base_T_flange * result.flange_T_camera).translation() - result.base_T_mask * centre).norm();
    }
  }
  w.working_distance_m = used.views.empty() ? 0.0 : dist / static_cast<double>(used.views.size());
  // The mount's axes (flange; base in eye_to_hand) -> camera axes.
  const Eigen::Matrix3d Rt = result.flange_T_camera.linear().transpose();
  std::vector<double> effects;
  for (const auto kind : {WeakestDirection::Kind::kRotation, WeakestDirection::Kind::kTranslation}) {
    const int at = kind == WeakestDirection::Kind::kRotation ? 0 : 3;
    const Eigen::Matrix3d block = Rt * C.block<3, 3>(at, at) * Rt.transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(block);
    const double scale = kind == WeakestDirection::Kind::kRotation ? w.working_distance_m : 1.0;
    for (int i = 0; i < 3; ++i) effects.push_back(std::sqrt(std::max(0.0, es.eigenvalues()[i])) * scale);
    const double effect = effects.back();  // eigenvalues ascend: the largest is last
    if (effect > w.effect_m) {
      w.kind = kind;
      w.effect_m = effect;
      w.axis_camera = es.eigenvectors().col(2);
      w.stddev = std::sqrt(std::max(0.0, es.eigenvalues()[2])) / (kind == WeakestDirection::Kind::kRotation ? kDeg : 1.0);
    }
  }
  if (w.axis_camera.cwiseAbs().maxCoeff() == std::abs(w.axis_camera.z())) w.nearest_camera_axis = Axis::kZ;
  if (w.axis_camera.cwiseAbs().maxCoeff() == std::abs(w.axis_camera.y())) w.nearest_camera_axis = Axis::kY;
  if (w.axis_camera.cwiseAbs().maxCoeff() == std::abs(w.axis_camera.x())) w.nearest_camera_axis = Axis::kX;
  std::sort(effects.begin(), effects.end());
  const double med = 0.5 * (effects[2] + effects[3]);
  w.ratio_to_median = med > 0 ? w.effect_m / med : 1.0;
  return w;
}

namespace {

std::string fmt(double v, int precision) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

const char* axis_name(Axis a) { return a == Axis::kX ? "x" : a == Axis::kY ? "y" : "z"; }

std::string dominant_note(const ErrorBudget& b) {
  const std::string robot = fmt(b.robot_pose_error.translation_m * 1e3, 3) + " mm and " +
                            fmt(b.robot_pose_error.rotation_deg, 4) + " deg per view";
  switch (b.dominant) {
    case ErrorSource::kRobotPoseError:
      return "robot pose error dominates (" + robot + ", " + to_string(b.robot_pose_origin) +
             "): more views help, a better tool centre point or robot calibration helps more";
    case ErrorSource::kModelMisfit:
      return "model misfit dominates: " + fmt(b.model_misfit_px, 2) + " px of spatially smooth residual against " +
             fmt(b.detection_noise_px, 2) +
             " px of detection noise; the camera model does not explain the images (lens distortion, the principal "
             "point, a mask that is not flat or not of the declared pitch)";
    case ErrorSource::kSystematicError:
      return "a systematic error dominates: the views scatter " + fmt(std::sqrt(b.systematic_variance_factor), 1) +
             " x more (in stddev) than the fit's noise model explains, and the standard deviations are scaled to that "
             "scatter; a robot (kinematic) calibration or a better tool centre point "
             "helps more than more views";
    case ErrorSource::kDetectionNoise:
      break;
  }
  return "detection noise dominates (" + fmt(b.detection_noise_px, 2) + " px; robot pose error " + robot +
         "): more views, or more points per view, help";
}

std::string weakest_note(const WeakestDirection& w) {
  const char* ax = axis_name(w.nearest_camera_axis);
  std::string what, fix;
  if (w.kind == WeakestDirection::Kind::kRotation) {
    what = std::string("rotation about the camera's ") + ax + " axis (" + fmt(w.stddev, 4) + " deg, " +
           fmt(w.effect_m * 1e3, 3) + " mm at " + fmt(w.working_distance_m, 2) + " m)";
    fix = w.nearest_camera_axis == Axis::kZ ? "add views turned about the optical axis"
                                            : std::string("add views tilted about the camera's ") + ax + " axis";
  } else {
    what = std::string("position along the camera's ") + ax + " axis (" + fmt(w.stddev * 1e3, 3) + " mm)";
    fix = w.nearest_camera_axis == Axis::kZ
              ? "add views at other distances from the mask and views tilted about the camera's x and y axes"
              : std::string("add views rotated about the camera's ") + (w.nearest_camera_axis == Axis::kX ? "y" : "x") +
                    " and z axes";
  }
  const bool poor = w.ratio_to_median > 3.0;
  return std::string(poor ? "poorly determined: " : "weakest direction: ") + what +
         (poor ? ", " + fmt(w.ratio_to_median, 1) + " x the median direction; " + fix : "; to improve it, " + fix);
}

std::string intrinsic_note(const IntrinsicChoice& c, const CalibrationResult& r, const CameraModel& nominal) {
  const std::string name = to_string(c.parameter);
  if (c.estimated) {
    if (c.parameter == Intrinsic::kPrincipalPoint) {
      const Eigen::Vector2d d = r.camera.principal_point_px - nominal.principal_point_px;
      return "principal point estimated: (" + fmt(r.camera.principal_point_px.x(), 1) + ", " +
             fmt(r.camera.principal_point_px.y(), 1) + ") px, " + fmt(d.norm(), 1) + " px from the nominal";
    }
    if (c.parameter == Intrinsic::kK1) return "radial distortion k1 estimated: " + fmt(r.camera.k1, 5);
    if (c.parameter == Intrinsic::kK2) return "radial distortion k2 estimated: " + fmt(r.camera.k2, 5);
    if (c.parameter == Intrinsic::kAspect) return "scale factor S_x estimated: " + fmt(r.camera.scale_factor_x, 5);
    return {};
  }
  if (c.reason == ChoiceReason::kNotDetermined) {
    return name + " held at its nominal value: not determined by these views (stddev " + fmt(c.stddev, 4) +
           " against a plausible range of " + fmt(c.plausible_range, 3) + ")";
  }
  if (c.reason == ChoiceReason::kConfounded) {
    return name + " held at its nominal value: these views cannot tell it from " + c.confounded_with +
           "; if it is off its nominal value, " + camera_mount_name(r.setup) + " is biased: add views tilted in other directions";
  }
  if (c.reason == ChoiceReason::kTooFewViews) return name + " held at its nominal value: too few views to estimate it";
  return {};
}

std::string weighting_note(const WeightingChoice& w) {
  if (w.chosen != PoseWeighting::kPixelOnly) return {};
  return "the reported flange poses predict the views better taken as exact: leave-one-view-out " +
         fmt(w.loo_rms_pixel_only_px, 2) + " px against " + fmt(w.loo_rms_noise_model_px, 2) +
         " px with independent per-view pose errors; the robot's errors are correlated between views (systematic), "
         "so the pixel-only fit is kept";
}

std::string variance_note(const VarianceComponents& v) {
  const std::string value = fmt(v.flange.translation_m * 1e3, 3) + " mm, " + fmt(v.flange.rotation_deg, 4) + " deg";
  switch (v.flange_origin) {
    case VarianceOrigin::kDeclared:
      return "robot pose error not estimated (too few views): the declared " + value + " per axis is used";
    case VarianceOrigin::kDefault:
      return "robot pose error not estimated (too few views) and not declared: the default " + value + " per axis is used";
    default:
      break;
  }
  if (v.flange_translation_unresolved && v.flange_rotation_unresolved) {
    return "robot pose error below what these views resolve (reported as 0)";
  }
  if (v.flange_translation_at_bound || v.flange_rotation_at_bound) {
    return "the views ask for more robot pose error than the bound of " + value +
           " per axis: what they show is not independent per-view robot error alone";
  }
  return {};
}

}  // namespace

std::vector<std::string> operator_notes(const CalibrationResult& r) {
  std::vector<std::string> out;
  auto add = [&](std::string s) {
    if (!s.empty()) out.push_back(std::move(s));
  };
  add(dominant_note(r.budget));
  const bool misfit = r.budget.model_misfit_px > r.budget.detection_noise_px && r.budget.model_misfit_px > 0.1;
  if (misfit && r.budget.dominant != ErrorSource::kModelMisfit) {
    add("the residuals are not noise alone: " + fmt(r.budget.model_misfit_px, 2) +
        " px of spatially smooth misfit; the standard deviations may be too small");
  }
  add(weighting_note(r.weighting));
  add(variance_note(r.noise));
  for (const IntrinsicChoice& c : r.model.parameters) add(intrinsic_note(c, r, r.nominal_camera));
  add(weakest_note(r.weakest));
  return out;
}

}  // namespace handeye::core
