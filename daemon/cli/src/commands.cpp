#include "handeye/cli/commands.hpp"

#include <cmath>
#include <filesystem>
#include <iomanip>
#include <ostream>
#include <sstream>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/solve.hpp"

namespace handeye::cli {

namespace {

void print_comparison(const core::CalibrationResult& r, const io::Truth& t, std::ostream& err) {
  const double rot_deg = core::rotation_error_deg(r.flange_T_camera, t.flange_T_camera);
  const Eigen::Vector3d dt = r.flange_T_camera.translation() - t.flange_T_camera.translation();
  const Eigen::Vector3d w = core::matrix_to_rotation_vector(r.flange_T_camera.linear() *
                                                            t.flange_T_camera.linear().transpose()) * 180.0 / M_PI;
  std::ostringstream s;
  s << std::fixed;
  if (r.setup != t.setup) {
    s << "the result is " << core::to_string(r.setup) << ", the truth " << core::to_string(t.setup) << ": not compared\n";
    err << s.str();
    return;
  }
  std::string title = core::camera_mount_name(r.setup);
  title.resize(27, ' ');
  s << title << "estimated                     truth                         error        3-sigma\n";
  const Eigen::Vector3d te = r.flange_T_camera.translation(), tt = t.flange_T_camera.translation();
  const char* axis[3] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i) {
    s << "  translation " << axis[i] << " (mm)     " << std::setw(12) << std::setprecision(4) << te[i] * 1e3
      << "                  " << std::setw(12) << tt[i] * 1e3 << "                  " << std::setw(9)
      << std::setprecision(4) << dt[i] * 1e3 << "    " << std::setw(9) << 3e3 * r.stddev.translation_m[i]
      << (std::abs(dt[i]) <= 3 * r.stddev.translation_m[i] ? "  ok" : "  OUTSIDE") << "\n";
  }
  for (int i = 0; i < 3; ++i) {
    s << "  rotation about " << axis[i] << " (deg)  " << std::setw(46) << " " << std::setw(9) << std::setprecision(5)
      << w[i] << "    " << std::setw(9) << 3 * r.stddev.rotation_deg[i]
      << (std::abs(w[i]) <= 3 * r.stddev.rotation_deg[i] ? "  ok" : "  OUTSIDE") << "\n";
  }
  s << "  focal length (px)      " << std::setw(12) << std::setprecision(3) << r.camera.focal_length_px
    << "                  " << std::setw(12) << t.camera.focal_length_px << "                  " << std::setw(9)
    << r.camera.focal_length_px - t.camera.focal_length_px << "    " << std::setw(9) << 3 * r.stddev.focal_length_px << "\n";
  s << "  total: rotation error " << std::setprecision(5) << rot_deg << " deg, translation error "
    << std::setprecision(4) << dt.norm() * 1e3 << " mm, reprojection RMS " << std::setprecision(3)
    << r.reprojection_rms_px << " px (" << r.views_used << " views, " << r.points_used << " points)\n";
  s << "  linear stage alone (" << r.linear.method << "): rotation error " << std::setprecision(5)
    << core::rotation_error_deg(r.linear.flange_T_camera, t.flange_T_camera) << " deg, translation error "
    << std::setprecision(4) << core::translation_error_m(r.linear.flange_T_camera, t.flange_T_camera) * 1e3 << " mm\n";
  err << s.str();
}

// The operator's words (core::operator_notes) and the jackknife beside the stddevs, on stderr.
void print_notes(const core::CalibrationResult& r, const io::ResultContext& ctx, std::ostream& err) {
  std::ostringstream s;
  s << "handeyectl solve: camera model: " << r.model.chosen.describe() << "; verdict: " << core::to_string(r.verdict) << "\n";
  for (const std::string& n : r.notes) s << "  " << n << "\n";
  if (ctx.leave_one_out && ctx.leave_one_out->folds_solved >= 3) {
    const core::LeaveOneOut& l = *ctx.leave_one_out;
    s << std::fixed << std::setprecision(3) << "  translation stddev (mm) " << r.stddev.translation_m.x() * 1e3 << ", "
      << r.stddev.translation_m.y() * 1e3 << ", " << r.stddev.translation_m.z() * 1e3 << "; jackknife over "
      << l.folds_solved << " leave-one-view-out folds " << l.jackknife_translation_m.x() * 1e3 << ", "
      << l.jackknife_translation_m.y() * 1e3 << ", " << l.jackknife_translation_m.z() * 1e3 << "\n";
  }
  err << s.str();
}

}  // namespace

int exit_status_of(wire::ErrorKind kind) {
  using K = wire::ErrorKind;
  switch (kind) {
    case K::kBadRequest: return kExitUsage;
    case K::kUnauthenticated:
    case K::kNotPermitted: return kExitNoPermission;
    case K::kBusy:
    case K::kStopping:
    case K::kTimedOut: return kExitTempFail;
    case K::kNotFound: return kExitNoInput;
    case K::kDegenerate:
    case K::kValidationFailed: return kExitDataError;  // as `handeyectl solve` for the same data
    case K::kStorageFailed: return kExitIoError;
    case K::kInternal: return kExitSoftware;
    case K::kRefusedByLimits:
    case K::kRobotFailed:
    case K::kCameraFailed:
    case K::kMaskNotFound:
    case K::kTooFewViews:
    case K::kDrifted:
    case K::kAborted: return kExitFailed;
  }
  return kExitFailed;
}

int run_solve(const SolveArgs& args, std::ostream& out, std::ostream& err) {
  io::Session session;
  try {
    session = io::load_session(args.session);
  } catch (const io::InputError& e) {
    err << "handeyectl solve: " << e.what() << "\n";
    return e.kind() == io::InputError::Kind::kUnreadable ? kExitNoInput : kExitDataError;
  }
  const io::ViewDetector detector =
      args.detector ? io::ViewDetector([&](const io::SessionView& v, const io::Session& s, std::string& reason) {
        return args.detector(*v.image, s, reason);
      })
                    : io::ViewDetector();
  // Flags force an intrinsic; without them the camera model is chosen from the data.
  using core::IntrinsicSetting;
  io::SolveOptions so;
  core::CalibrationOptions& opt = so.calibration;
  opt.intrinsics.focal_length = args.estimate_focal_length ? IntrinsicSetting::kEstimate : IntrinsicSetting::kHold;
  if (args.estimate_principal_point) opt.intrinsics.principal_point = IntrinsicSetting::kEstimate;
  if (args.estimate_distortion) opt.intrinsics.k1 = opt.intrinsics.k2 = IntrinsicSetting::kEstimate;
  if (args.estimate_aspect) opt.intrinsics.aspect = IntrinsicSetting::kEstimate;
  opt.refine = args.refine;
  opt.huber_threshold_px = args.huber_threshold_px;
  // Leave-one-view-out (4 views or more, refined): stability and the jackknife beside the stddevs;
  // nothing is refused offline (no validation limits), the figures are reported.
  const io::SolveOutcome solved = io::solve_and_validate(session, detector, so);
  for (const auto& rej : solved.context.views_rejected_before_solve) {
    err << "handeyectl solve: " << session.file.string() << ": views[" << rej.view << "]: skipped: " << rej.reason << "\n";
  }
  switch (solved.status) {
    case io::SolveStatus::kSolved: break;
    case io::SolveStatus::kNoViews:
    case io::SolveStatus::kDegenerate:
    case io::SolveStatus::kValidationFailed:
      err << "handeyectl solve: " << session.file.string() << ": " << solved.message << "\n";
      return kExitDataError;
  }
  const core::CalibrationResult& result = *solved.result;
  const io::ResultContext& ctx = solved.context;
  print_notes(result, ctx, err);
  const std::string text = io::result_to_json(result, ctx);
  if (args.output) {
    try {
      io::write_file_atomic(*args.output, text);
    } catch (const std::exception& e) {
      err << "handeyectl solve: " << e.what() << "\n";
      return kExitCantCreate;
    }
  }
  out << text;
  if (args.truth) {
    try {
      print_comparison(result, io::parse_truth(io::read_file(*args.truth), *args.truth), err);
    } catch (const std::exception& e) {
      err << "handeyectl solve: " << e.what() << "\n";
      return kExitNoInput;
    }
  }
  return kExitOk;
}

int run_simulate(const SimulateArgs& args, std::ostream& out, std::ostream& err) {
  const auto setup = core::setup_from_string(args.setup);
  if (!setup) {
    err << "handeyectl simulate: --setup: unknown setup \"" << args.setup << "\" (eye_in_hand or eye_to_hand)\n";
    return kExitUsage;
  }
  // eye_to_hand: a camera fixed above the table, the mask on the flange (core/synthetic.hpp).
  core::SyntheticSceneOptions o = *setup == core::Setup::kEyeToHand ? core::SyntheticSceneOptions::eye_to_hand() : core::SyntheticSceneOptions{};
  if (args.plan == "translations") {
    o.plan = core::SyntheticSceneOptions::Plan::kTranslations;
    o.mask_pose_taught = true;
  } else if (args.plan == "tilted") {
    o.plan = core::SyntheticSceneOptions::Plan::kTiltedViews;
    o.mask_pose_taught = false;
  } else {
    err << "handeyectl simulate: --plan: unknown plan \"" << args.plan << "\" (translations or tilted)\n";
    return kExitUsage;
  }
  if (!(args.pixel_noise_px >= 0) || args.views < 1) {
    err << "handeyectl simulate: --noise must be >= 0 and --views >= 1\n";
    return kExitUsage;
  }
  o.pixel_noise_px = args.pixel_noise_px;
  o.num_views = args.views;
  o.camera_spin_deg = args.camera_spin_deg;
  o.seed = args.seed;
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  io::Session s;
  s.setup = o.setup;
  s.file = args.directory / "session.json";
  s.image_width_px = o.image_width_px;
  s.image_height_px = o.image_height_px;
  s.camera = scene.problem.camera;
  s.mask = o.mask;
  s.mask.type = core::MaskType::kDotGrid;
  s.base_T_mask = scene.problem.base_T_mask;
  s.views = io::recorded_views(scene.problem.views);
  io::Truth t{scene.true_flange_T_camera, scene.true_base_T_mask, scene.true_camera, o.pixel_noise_px, o.setup};
  try {
    std::filesystem::create_directories(args.directory);
    io::write_file_atomic(s.file, io::session_to_json(s));
    io::write_file_atomic(args.directory / "truth.json", io::truth_to_json(t));
  } catch (const std::exception& e) {
    err << "handeyectl simulate: " << e.what() << "\n";
    return kExitCantCreate;
  }
  out << "wrote " << s.file.string() << " (" << s.views.size() << " views, plan " << args.plan << ", noise "
      << args.pixel_noise_px << " px, " << core::to_string(o.setup) << ") and " << (args.directory / "truth.json").string() << "\n";
  return kExitOk;
}

}  // namespace handeye::cli
