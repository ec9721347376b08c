// Real data (tests/data/rct_10x10): detection, one joint solution, the spread of the mask pose
// implied by each view, and leave-one-view-out prediction. Prints Markdown (docs/benchmarks.md).
#include <cstdio>
#include <string>

#include "handeye/cli/commands.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/io/session.hpp"
#include "handeye/io/solve.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;

namespace {

// The recording with every view's points, detected exactly as `handeyectl solve` detects them
// (the offline detector, perspective bias correction included); views not detected are dropped.
io::Recording detect_all(const io::Recording& s) {
  const cli::ImageDetector detect = cli::default_image_detector();
  const io::ViewDetector view_detector =
      detect ? io::ViewDetector([&](const io::RecordedView& v, const io::Recording& rec, std::string& reason) {
        return detect(*v.image, rec, reason);
      })
             : io::ViewDetector();
  const io::SessionProblem sp = io::session_problem(s, view_detector);
  for (const auto& rej : sp.context.views_rejected_before_solve) std::printf("view %d not detected: %s\n", rej.view, rej.reason.c_str());
  io::Recording detected = s;
  detected.views = io::recorded_views(sp.problem.views);
  return detected;
}

// camera_T_mask of one view with the intrinsics fixed: the refinement with A = I and Z = I.
core::Pose view_pose(const core::View& v, const core::CalibrationProblem& p, const core::CameraModel& cam) {
  core::CalibrationProblem one;
  one.camera = cam;
  one.mask = p.mask;
  one.base_T_mask = core::Pose::Identity();
  one.views.push_back({core::Pose::Identity(), v.points});
  std::optional<core::SingleViewPose> lin;
  try {
    lin = core::single_view_pose(one.views[0], p.mask, cam, true);
  } catch (const core::CalibrationError&) {  // the refinement starts from the identity instead
  }
  core::RefineOptions ro;
  ro.estimate_mask_pose = false;
  ro.intrinsics.focal_length = false;
  ro.noise.pose_corrections = false;
  ro.huber_threshold_px = 1e9;
  const core::ModelParameters start{lin ? lin->mask_T_camera : core::Pose::Identity(), core::Pose::Identity(), cam};
  return core::refine(one, start, ro).parameters.flange_T_camera;  // X = mask_T_camera here
}

struct Variant {
  const char* name;
  bool defaults, pp, aspect, dist;
};

// The calibration options of one row: the defaults, or plain least squares with the unknowns named.
core::CalibrationOptions variant_options(const Variant& v) {
  core::CalibrationOptions o;
  if (v.defaults) return o;
  core::CameraModelSpec spec;
  spec.principal_point = v.pp;
  spec.aspect = v.aspect;
  spec.k1 = spec.k2 = v.dist;
  o.reuse_model = spec;
  o.huber_threshold_px = 1e9;  // plain least squares, as the quoted reference fits
  o.noise.pose_corrections = false;
  o.noise.scale_to_view_scatter = false;
  return o;
}

// RMS distance of the mask position implied by each view alone (with the joint X and intrinsics)
// from their mean.
double mask_spread_m(const core::CalibrationProblem& p, const core::CalibrationResult& r) {
  std::vector<Eigen::Vector3d> pos;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& view : p.views) {
    const core::Pose mask_T_camera = view_pose(view, p, r.camera);
    pos.push_back((view.base_T_flange * r.flange_T_camera * mask_T_camera.inverse()).translation());
    mean += pos.back();
  }
  mean /= static_cast<double>(pos.size());
  double spread = 0;
  for (const auto& q : pos) spread += (q - mean).squaredNorm();
  return std::sqrt(spread / static_cast<double>(pos.size()));
}

struct Folds {
  double rms_px;                ///< each left-out view's dots predicted by the others' solution
  Eigen::Vector3d jackknife_m;  ///< of flange_T_camera's translation over the same folds
};

// Leave one view out: solve without it, predict its dots; the jackknife over the same folds.
Folds leave_one_out(const core::CalibrationProblem& p, const core::CalibrationOptions& o) {
  double sum = 0;
  int n = 0;
  std::vector<Eigen::Vector3d> folds;
  for (std::size_t k = 0; k < p.views.size(); ++k) {
    core::CalibrationProblem q = p;
    q.views.erase(q.views.begin() + static_cast<std::ptrdiff_t>(k));
    const core::CalibrationResult rk = core::calibrate(q, o);
    folds.push_back(rk.flange_T_camera.translation());
    const core::Pose cam_T_mask = (p.views[k].base_T_flange * rk.flange_T_camera).inverse() * rk.base_T_mask;
    for (const auto& pt : p.views[k].points) {
      sum += (rk.camera.project(cam_T_mask * p.mask.point_m(pt.row, pt.col)) - pt.px).squaredNorm();
      ++n;
    }
  }
  Eigen::Vector3d fm = Eigen::Vector3d::Zero(), jack = Eigen::Vector3d::Zero();
  for (const auto& f : folds) fm += f / static_cast<double>(folds.size());
  for (const auto& f : folds) jack += (f - fm).cwiseAbs2();
  const double nf = static_cast<double>(folds.size());
  return {std::sqrt(sum / n), (jack * (nf - 1.0) / nf).cwiseSqrt()};
}

void print_row(const Variant& v, const core::CalibrationResult& r, double spread, const Folds& f) {
  const double fx = r.camera.focal_length_px * r.camera.aspect();
  const Eigen::Vector3d sd = r.stddev.translation_m * 1e3;
  const Eigen::Vector3d& jack = f.jackknife_m;
  std::printf("| %s%s | %.3f | %.1f, %.1f | %.1f, %.1f | %.1f, %.1f, %.1f | %.1f | %.2f | %.1f, %.1f, %.1f | %.1f, %.1f, %.1f |\n", v.name,
              v.defaults ? (" [" + r.model.chosen.describe() + "; " + core::to_string(r.weighting.chosen) + "]").c_str() : "",
              r.refinement.rms_reported_px, fx, r.camera.focal_length_px, r.camera.principal_point_px.x(), r.camera.principal_point_px.y(),
              1e3 * r.flange_T_camera.translation().x(), 1e3 * r.flange_T_camera.translation().y(),
              1e3 * r.flange_T_camera.translation().z(), 1e3 * spread, f.rms_px, sd.x(), sd.y(), sd.z(), 1e3 * jack.x(),
              1e3 * jack.y(), 1e3 * jack.z());
}

}  // namespace

int main(int argc, char** argv) {
  const std::string dir = argc > 1 ? argv[1] : std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10";
  const io::Recording s = io::load_session(dir);
  const io::Recording detected = detect_all(s);
  const core::CalibrationProblem p = io::session_problem(detected, {}).problem;
  std::printf("Real data: %zu of %zu views detected and labelled.\n\n", p.views.size(), s.views.size());
  const Variant variants[] = {{"f free, principal point fixed at (320, 240) (the default before issue 11)", false, false, false, false},
                              {"f and principal point free", false, true, false, false},
                              {"f, principal point and aspect free (fx, fy, cx, cy, as OpenCV's fit)", false, true, true, false},
                              {"f, principal point, aspect and k1, k2 free", false, true, true, true},
                              {"the defaults (issue 11): model and weighting chosen, Huber loss", true, false, false, false}};
  std::printf("The first four rows: plain least squares (the reported poses taken as exact, no Huber loss), as the "
              "quoted reference fits; the last: calibrate() with every default, as `handeyectl solve` runs it "
              "(leave-one-out folds with the defaults as well). Reprojection RMS at the reported poses. Stddevs: "
              "the result's; jackknife: over the 15 refitted folds.\n\n");
  std::printf("| unknowns besides flange_T_camera and base_T_mask | reprojection RMS (px) | fx, fy (px) | cx, cy (px) | flange_T_camera t (mm) | mask spread (mm RMS) | leave-one-out RMS (px) | t stddev (mm) | t jackknife (mm) |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (const Variant& v : variants) {
    const core::CalibrationOptions o = variant_options(v);
    // Solved as `handeyectl solve` solves (solve_and_validate); the folds are this report's own.
    io::SolveOptions so;
    so.calibration = o;
    so.leave_one_out = false;
    const io::SolveOutcome solved = io::solve_and_validate(detected, {}, so);
    if (!solved.result) {
      std::printf("| %s | %s |\n", v.name, solved.message.c_str());
      continue;
    }
    print_row(v, *solved.result, mask_spread_m(p, *solved.result), leave_one_out(p, o));
  }
  return 0;
}
