#include "handeye/report/report_data.hpp"

#include <cmath>

namespace handeye::report {

core::CalibrationOptions options_of(const io::StoredResult& r, const io::Session& /*session*/) {
  using core::IntrinsicSetting;
  const auto setting = [](bool estimated) { return estimated ? IntrinsicSetting::kEstimate : IntrinsicSetting::kHold; };
  core::CalibrationOptions o;
  o.intrinsics.focal_length = setting(r.stddev.focal_length_px > 0);
  o.intrinsics.principal_point = setting(r.stddev.principal_point_px.has_value());
  o.intrinsics.k1 = setting(r.stddev.k1.has_value());
  o.intrinsics.k2 = setting(r.stddev.k2.has_value());
  o.intrinsics.aspect = setting(r.stddev.scale_factor_x.has_value());
  o.refine = r.refined || !r.linear;  // a result without stages was refined (older files)
  return o;  // the declared flange pose sigma comes with the problem (io::session_problem)
}

core::CameraModel camera_of(const io::StoredResult& r, const io::Session& session) {
  core::CameraModel c = r.camera;
  if (!c.pixel_size_m) c.pixel_size_m = session.camera.pixel_size_m;
  return c;
}

std::vector<ConvergenceStep> convergence(const core::CalibrationProblem& problem, const core::CalibrationOptions& options) {
  std::vector<ConvergenceStep> steps;
  core::CalibrationProblem first = problem;
  for (int k = kConvergenceMinViews; k <= static_cast<int>(problem.views.size()); ++k) {
    first.views.assign(problem.views.begin(), problem.views.begin() + k);
    ConvergenceStep s;
    s.views = k;
    try {
      const core::CalibrationResult r = core::calibrate(first, options);
      s.solved = true;
      s.flange_T_camera = r.flange_T_camera;
      s.stddev = r.stddev;
    } catch (const core::CalibrationError& e) {
      s.refused = e.what();
    }
    steps.push_back(std::move(s));
  }
  return steps;
}

ViewResiduals view_residuals(const core::View& view, const core::MaskSpec& mask, const core::Pose& flange_T_camera,
                             const core::Pose& base_T_mask, const core::CameraModel& camera, core::Setup setup) {
  const core::Pose camera_T_mask = core::camera_T_mask_of(setup, view.base_T_flange, flange_T_camera, base_T_mask);
  ViewResiduals out;
  double sum = 0.0;
  for (const core::PointObservation& p : view.points) {
    const Eigen::Vector3d pc = camera_T_mask * mask.point_m(p.row, p.col);
    if (!(pc.z() > 0)) {
      ++out.behind_camera;
      continue;
    }
    PointResidual r{p.row, p.col, p.px, camera.project(pc)};
    sum += (r.observed_px - r.predicted_px).squaredNorm();
    out.points.push_back(r);
  }
  if (!out.points.empty()) out.rms_px = std::sqrt(sum / static_cast<double>(out.points.size()));
  return out;
}

}  // namespace handeye::report
