// Accuracy of the calibration on synthetic scenes, against the Cramer-Rao bound and OpenCV's
// hand-eye methods. Prints Markdown tables (docs/benchmarks.md quotes them).
//
//   accuracy_report [trials=200] [pose_error_trials=100] [realistic_opencv_trials=40; 0 when trials is 0]
//
// The last table is issue 11's: flange pose error per view, declared or not, principal point off
// nominal and lens distortion in every scene, the camera model chosen by calibrate(), errors
// against the Cramer-Rao bound of the model with pose error, and the stddevs' coverage; then OpenCV
// on those scenes (unknown mask) beside the same bound: `accuracy_report 0 0 40` runs that one alone.
//
// OpenCV appears only here, as the reference the project is measured against.
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <random>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "opencv_handeye.hpp"  // Acc, pnp_poses, opencv_methods

using namespace handeye::core;
using namespace handeye::bench;
using Plan = SyntheticSceneOptions::Plan;

namespace {

struct SceneSpec {
  std::string name;
  Plan plan;
  double spin_deg;
};

// ---- Issue 11: flange pose error, the camera model chosen from the data ---------------------------

struct PoseLevel {
  double t_m, r_deg;
};

// Errors against the bound of the model with pose error and against the reported stddevs.
struct TrustRow {
  double e2r = 0, e2t = 0, br = 0, bt = 0, pix_br = 0, pix_bt = 0;
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int n = 0, within3 = 0, noise_model = 0, refused = 0;
  std::map<std::string, int> models;
  double old_e2t = 0, old_z2 = 0;  // the estimator before issue 11 (pixel-only, covariance unscaled)
};

SyntheticSceneOptions trust_scene(Plan plan, const PoseLevel& lv, bool declared, int seed) {
  SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == Plan::kTranslations;
  o.pixel_noise_px = 0.3;
  o.seed = static_cast<std::uint64_t>(seed);
  o.flange_translation_noise_m = lv.t_m;
  o.flange_rotation_noise_deg = lv.r_deg;
  o.declare_flange_noise = declared;
  o.principal_point_offset_px = {16.0, -12.0};
  o.lens_k1 = -0.08;
  o.lens_k2 = 0.04;
  return o;
}

void trust_trial(TrustRow& row, Plan plan, const PoseLevel& lv, bool declared, int seed) {
  const SyntheticScene s = make_synthetic_scene(trust_scene(plan, lv, declared, seed));
  CalibrationResult r;
  try {
    r = calibrate(s.problem);
  } catch (const CalibrationError&) {
    ++row.refused;
    return;
  }
  const Eigen::Vector3d w = matrix_to_rotation_vector(r.flange_T_camera.linear() * s.true_flange_T_camera.linear().transpose());
  const Eigen::Vector3d dt = r.flange_T_camera.translation() - s.true_flange_T_camera.translation();
  row.e2r += w.squaredNorm();
  row.e2t += dt.squaredNorm();
  for (int i = 0; i < 3; ++i) {
    const double a = w[i] / (r.stddev.rotation_deg[i] * M_PI / 180), b = dt[i] / r.stddev.translation_m[i];
    row.z2[i] += a * a;
    row.z2[i + 3] += b * b;
    row.within3 += (std::abs(a) <= 3) + (std::abs(b) <= 3);
  }
  RefineOptions ro;  // the model that generated the data
  ro.estimate_mask_pose = plan == Plan::kTiltedViews;
  ro.intrinsics.principal_point = ro.intrinsics.k1 = ro.intrinsics.k2 = true;
  const ModelParameters truth{s.true_flange_T_camera, s.true_base_T_mask, s.true_camera};
  const Eigen::MatrixXd C = cramer_rao_bound(s.exact, truth, ro, 0.3, {lv.t_m, lv.r_deg});
  const Eigen::MatrixXd P = cramer_rao_bound(s.exact, truth, ro, 0.3);
  row.br += C.topLeftCorner<3, 3>().trace();
  row.bt += C.block<3, 3>(3, 3).trace();
  row.pix_br += P.topLeftCorner<3, 3>().trace();
  row.pix_bt += P.block<3, 3>(3, 3).trace();
  row.noise_model += r.weighting.chosen == PoseWeighting::kNoiseModel;
  row.models[r.model.chosen.describe()]++;
  ++row.n;
  if (lv.t_m > 0) {  // before issue 11: the pose error in the covariance only, through the declared value
    CalibrationOptions old;
    old.reuse_model = r.model.chosen;
    old.noise.pose_corrections = false;
    old.noise.scale_to_view_scatter = false;
    const CalibrationResult o = calibrate(s.problem, old);
    const Eigen::Vector3d odt = o.flange_T_camera.translation() - s.true_flange_T_camera.translation();
    row.old_e2t += odt.squaredNorm();
    for (int i = 0; i < 3; ++i) row.old_z2 += std::pow(odt[i] / o.stddev.translation_m[i], 2) / 3.0;
  }
}

void trust_table(int trials) {
  std::printf("\nFlange pose error (issue 11): 0.3 px pixel noise, per-view flange pose error as given (per axis), "
              "declared to the solver or not; the true principal point 20 px off the nominal one given to the solver "
              "and radial distortion k1 = -0.08, k2 = 0.04 in every scene; the camera model chosen by calibrate(); "
              "%d trials per row (seeds 1..%d). \"x bound\": RMS error over the RMS Cramer-Rao bound of the model "
              "with pose error (f, principal point, k1, k2, the mask pose when unknown, the pose error); at zero pose "
              "error that is the pixel-only bound. \"z RMS\": error / reported stddev, RMS per axis (rx ry rz tx "
              "ty tz). \"before\": the estimator before issue 11 on the same scenes and model (reported poses "
              "taken as exact), its translation error over the bound and its z RMS.\n\n", trials, trials);
  std::printf("| scene | pose error per view | declared | rotation (deg) | x bound | translation (mm) | x bound | z RMS rx ry rz tx ty tz | within 3 sigma | weighting: noise model | models chosen | before: x bound, z RMS |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  const PoseLevel levels[] = {{0, 0}, {5e-5, 0.005}, {1e-4, 0.01}, {3e-4, 0.03}};
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (const PoseLevel& lv : levels) {
      for (bool declared : {false, true}) {
        if (lv.t_m == 0 && declared) continue;
        TrustRow row;
        for (int t = 1; t <= trials; ++t) trust_trial(row, plan, lv, declared, t);
        const int n = std::max(row.n, 1);
        std::string models;
        for (const auto& [m, c] : row.models) models += (models.empty() ? "" : "; ") + m + ": " + std::to_string(c);
        std::printf("| %s | %.2f mm, %.3f deg | %s | %.5f | %.2f | %.4f | %.2f |", plan == Plan::kTranslations ? "taught mask, translations" : "unknown mask, tilted",
                    lv.t_m * 1e3, lv.r_deg, lv.t_m == 0 ? "-" : declared ? "yes" : "no", std::sqrt(row.e2r / n) * 180 / M_PI,
                    std::sqrt(row.e2r / row.br), std::sqrt(row.e2t / n) * 1e3, std::sqrt(row.e2t / row.bt));
        for (int i = 0; i < 6; ++i) std::printf(" %.2f", std::sqrt(row.z2[i] / n));
        std::printf(" | %.1f %% | %d of %d | %s |", 100.0 * row.within3 / (6.0 * n), row.noise_model, row.n, models.c_str());
        if (lv.t_m > 0) std::printf(" %.2f, %.2f |", std::sqrt(row.old_e2t / row.bt), std::sqrt(row.old_z2 / n));
        else std::printf(" |");
        if (row.refused) std::printf(" (%d refused)", row.refused);
        std::printf("\n");
        std::fflush(stdout);
      }
    }
  }
}

double rms_bound(const std::vector<double>& traces) {
  double s = 0;
  for (double t : traces) s += t;
  return std::sqrt(s / static_cast<double>(traces.size()));
}

/// One row of the OpenCV comparison (unknown mask, tilted views).
struct OpenCvRow {
  double noise;
  std::map<std::string, Acc> acc;
  Acc ours;
  int global = 0;
};

/// One scene at one noise level: errors of the linear stage and the refinement, the Cramer-Rao
/// bound's traces, and (tilted views) OpenCV's methods and whether the global optimum was reached.
struct SceneRow {
  Acc lin, ref;
  std::vector<double> crb_rot, crb_tr, crb_f;
  OpenCvRow ocv;
  int refused = 0;
};

void add_trial(const SceneSpec& sc, double noise, int t, SceneRow& row) {
  SyntheticSceneOptions o;
  o.plan = sc.plan;
  o.mask_pose_taught = sc.plan == Plan::kTranslations;
  o.camera_spin_deg = sc.spin_deg;
  o.pixel_noise_px = noise;
  o.seed = static_cast<std::uint64_t>(t);
  const SyntheticScene s = make_synthetic_scene(o);
  CalibrationResult r;
  try {
    r = calibrate(s.problem);
  } catch (const CalibrationError&) {
    ++row.refused;
    return;
  }
  auto err = [&](const Pose& p, double f) {
    return std::array<double, 3>{rotation_error_deg(p, s.true_flange_T_camera),
                                 1e3 * translation_error_m(p, s.true_flange_T_camera),
                                 f - s.true_camera.focal_length_px};
  };
  const auto el = err(r.linear.flange_T_camera, r.linear.focal_length_px);
  const auto er = err(r.flange_T_camera, r.camera.focal_length_px);
  row.lin.add(el[0], el[1], el[2]);
  row.ref.add(er[0], er[1], er[2]);
  RefineOptions ro;
  ro.estimate_mask_pose = !o.mask_pose_taught;
  const Eigen::MatrixXd C = cramer_rao_bound(s.problem, {s.true_flange_T_camera, s.true_base_T_mask, s.true_camera}, ro, noise);
  row.crb_rot.push_back(C.topLeftCorner<3, 3>().trace() * std::pow(180.0 / M_PI, 2));
  row.crb_tr.push_back(C.block<3, 3>(3, 3).trace() * 1e6);
  row.crb_f.push_back(C(6, 6));
  if (sc.plan != Plan::kTiltedViews) return;
  // Global optimum: refining from the truth must land on the same answer.
  CalibrationProblem p = s.problem;
  const RefineResult from_truth = refine(p, {s.true_flange_T_camera, s.true_base_T_mask, s.true_camera}, ro);
  if (rotation_error_deg(from_truth.parameters.flange_T_camera, r.flange_T_camera) < 1e-4 &&
      translation_error_m(from_truth.parameters.flange_T_camera, r.flange_T_camera) < 1e-6) {
    ++row.ocv.global;
  }
  for (const auto& [name, pose] : opencv_methods(s)) {
    row.ocv.acc[name].add(rotation_error_deg(pose, s.true_flange_T_camera),
                          1e3 * translation_error_m(pose, s.true_flange_T_camera), 0);
  }
  row.ocv.ours.add(er[0], er[1], er[2]);
}

void print_scene_row(const SceneSpec& sc, double noise, const SceneRow& row) {
  const double br = rms_bound(row.crb_rot), bt = rms_bound(row.crb_tr), bf = rms_bound(row.crb_f);
  for (auto [stage, acc] : {std::pair{"linear (paper)", &row.lin}, std::pair{"refined", &row.ref}}) {
    std::printf("| %s | %.1f | %s | %.5f | %.2f | %.4f | %.2f | %.3f | %.2f |\n", sc.name.c_str(), noise, stage,
                acc->rot(), acc->rot() / br, acc->tr(), acc->tr() / bt, acc->f(), acc->f() / bf);
  }
  std::printf("| %s | %.1f | Cramer-Rao bound | %.5f | 1 | %.4f | 1 | %.3f | 1 |\n", sc.name.c_str(), noise, br, bt, bf);
  if (row.refused) std::printf("| %s | %.1f | refused | %d trials | | | | | |\n", sc.name.c_str(), noise, row.refused);
}

/// The table against the Cramer-Rao bound; returns the rows of the OpenCV comparison.
std::vector<OpenCvRow> bound_table(int trials) {
  const std::vector<SceneSpec> scenes = {{"taught mask, translation plan", Plan::kTranslations, 0.0},
                                         {"taught mask, translation plan, camera spun 90 deg (r22 ~ 0)", Plan::kTranslations, 90.0},
                                         {"unknown mask, tilted views", Plan::kTiltedViews, 0.0}};
  std::printf("Synthetic scenes: 10 x 10 dot mask (20 mm pitch), 15 views, 1280 x 1024 camera, f = 1200 px, "
              "standoff 0.45 m; %d trials per row, seeds 1..%d.\n\n", trials, trials);
  std::printf("RMS errors of flange_T_camera over the trials (rotation: angle of the error rotation; "
              "translation: length of the error vector; focal length: px) and their ratio to the RMS "
              "Cramer-Rao bound of the same scenes (sqrt of the mean trace of the bound's block).\n\n");
  std::printf("| scene | noise (px) | stage | rotation (deg) | x CRB | translation (mm) | x CRB | focal (px) | x CRB |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  std::vector<OpenCvRow> opencv_rows;
  for (const SceneSpec& sc : scenes) {
    for (double noise : {0.1, 0.3, 1.0}) {
      SceneRow row;
      row.ocv.noise = noise;
      for (int t = 1; t <= trials; ++t) add_trial(sc, noise, t, row);
      print_scene_row(sc, noise, row);
      if (sc.plan == Plan::kTiltedViews) opencv_rows.push_back(row.ocv);
    }
  }
  return opencv_rows;
}

void opencv_table(const std::vector<OpenCvRow>& opencv_rows) {
  std::printf("\nUnknown mask, tilted views: against OpenCV 4.6 (per-view solvePnP with the true intrinsics, then "
              "the hand-eye method). RMS rotation (deg) / translation (mm) errors of flange_T_camera.\n\n");
  std::printf("| noise (px) | ours (refined) | Tsai | Park | Horaud | Andreff | Daniilidis | Shah | Li | ours / best OpenCV (rot, tr) | global optimum reached |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& row : opencv_rows) {
    std::printf("| %.1f | %.5f / %.4f |", row.noise, row.ours.rot(), row.ours.tr());
    const BestOpenCv best = print_opencv_cells(row.acc);
    std::printf(" %.2f, %.2f | %d of %d |\n", row.ours.rot() / best.rot, row.ours.tr() / best.tr, row.global, row.ours.n);
  }
}

/// The OpenCV comparison at realistic noise (the trust table's tilted scenes, pose error not
/// declared): ours, ours given the true intrinsics (as OpenCV's solvePnP is), OpenCV's methods, and
/// the Cramer-Rao bound of the model with pose error (the trust table's) and with the intrinsics
/// known, over the same scenes.
struct RealisticOpenCvRow {
  Acc ours, given;
  std::map<std::string, Acc> acc;
  double br = 0, bt = 0, gbr = 0, gbt = 0;  // summed traces (rad^2, m^2)
  int refused = 0;
};

void realistic_opencv_trial(RealisticOpenCvRow& row, const PoseLevel& lv, int seed) {
  const SyntheticScene s = make_synthetic_scene(trust_scene(Plan::kTiltedViews, lv, false, seed));
  const Pose& X = s.true_flange_T_camera;
  CalibrationProblem same = s.problem;
  same.camera = s.true_camera;
  CalibrationOptions held;
  held.intrinsics = {IntrinsicSetting::kHold, IntrinsicSetting::kHold, IntrinsicSetting::kHold, IntrinsicSetting::kHold,
                     IntrinsicSetting::kHold};
  CalibrationResult r, h;
  try {
    r = calibrate(s.problem);
    h = calibrate(same, held);
  } catch (const CalibrationError&) {
    ++row.refused;
    return;
  }
  row.ours.add(rotation_error_deg(r.flange_T_camera, X), 1e3 * translation_error_m(r.flange_T_camera, X), 0);
  row.given.add(rotation_error_deg(h.flange_T_camera, X), 1e3 * translation_error_m(h.flange_T_camera, X), 0);
  for (const auto& [name, pose] : opencv_methods(s)) {
    row.acc[name].add(rotation_error_deg(pose, X), 1e3 * translation_error_m(pose, X), 0);
  }
  RefineOptions ro;  // the model that generated the data, as trust_trial's bound
  ro.estimate_mask_pose = true;
  ro.intrinsics.principal_point = ro.intrinsics.k1 = ro.intrinsics.k2 = true;
  const ModelParameters truth{X, s.true_base_T_mask, s.true_camera};
  const Eigen::MatrixXd C = cramer_rao_bound(s.exact, truth, ro, 0.3, {lv.t_m, lv.r_deg});
  ro.intrinsics = CameraModelSpec{false, false, false, false, false};
  const Eigen::MatrixXd G = cramer_rao_bound(s.exact, truth, ro, 0.3, {lv.t_m, lv.r_deg});
  row.br += C.topLeftCorner<3, 3>().trace();
  row.bt += C.block<3, 3>(3, 3).trace();
  row.gbr += G.topLeftCorner<3, 3>().trace();
  row.gbt += G.block<3, 3>(3, 3).trace();
}

void realistic_opencv_table(int trials) {
  std::printf("\nUnknown mask, tilted views, realistic noise: the flange pose error tables' scenes (0.3 px, the pose error "
              "per view and axis as given, not declared, principal point (16, -12) px off, k1 = -0.08, k2 = 0.04), %d "
              "trials per row (seeds 1..%d). \"ours\": the camera model chosen by calibrate() from the nominal camera; "
              "\"ours, given\": the true intrinsics held, as OpenCV's solvePnP is given them. \"bound\": RMS Cramer-Rao "
              "bound of the model with pose error (f, principal point, k1, k2, the mask pose); \"bound, given\": the "
              "same with the intrinsics known. \"/ best OpenCV\": over the best OpenCV method per column; for a bound, "
              "the smallest ratio an unbiased estimator could reach. RMS rotation (deg) / translation (mm).\n\n", trials, trials);
  std::printf("| pose error per view | ours | ours, given | Tsai | Park | Horaud | Andreff | Daniilidis | Shah | Li | bound | bound, given | ours / best OpenCV (rot, tr) | ours, given / best OpenCV | bound / best OpenCV | bound, given / best OpenCV |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const PoseLevel& lv : {PoseLevel{5e-5, 0.005}, PoseLevel{1e-4, 0.01}, PoseLevel{1e-4, 0.02}, PoseLevel{3e-4, 0.03}}) {
    RealisticOpenCvRow row;
    for (int t = 1; t <= trials; ++t) realistic_opencv_trial(row, lv, t);
    const int n = std::max(row.ours.n, 1);
    const double br = std::sqrt(row.br / n) * 180 / M_PI, bt = 1e3 * std::sqrt(row.bt / n);
    const double gbr = std::sqrt(row.gbr / n) * 180 / M_PI, gbt = 1e3 * std::sqrt(row.gbt / n);
    std::printf("| %.2f mm, %.3f deg | %.5f / %.4f | %.5f / %.4f |", lv.t_m * 1e3, lv.r_deg, row.ours.rot(), row.ours.tr(), row.given.rot(),
                row.given.tr());
    const BestOpenCv best = print_opencv_cells(row.acc);
    std::printf(" %.5f / %.4f | %.5f / %.4f | %.2f, %.2f | %.2f, %.2f | %.2f, %.2f | %.2f, %.2f |", br, bt, gbr, gbt, row.ours.rot() / best.rot,
                row.ours.tr() / best.tr, row.given.rot() / best.rot, row.given.tr() / best.tr, br / best.rot, bt / best.tr, gbr / best.rot,
                gbt / best.tr);
    if (row.refused) std::printf(" (%d refused)", row.refused);
    std::printf("\n");
    std::fflush(stdout);
  }
}

/// The paper's curve: error against the number of points per view.
void points_curve(int trials) {
  const int curve_trials = std::max(20, trials / 4);
  std::printf("\nThe paper's curve: taught mask, translation plan, 0.3 px noise, N points per view (a random "
              "subset of the 100), %d trials each.\n\n", curve_trials);
  std::printf("| points per view | linear rotation (deg) | linear translation (mm) | refined rotation (deg) | refined translation (mm) |\n");
  std::printf("|---|---|---|---|---|\n");
  for (int n : {5, 6, 7, 8, 10, 15, 20, 30, 50, 100}) {
    Acc lin, ref;
    for (int t = 1; t <= curve_trials; ++t) {
      SyntheticSceneOptions o;
      o.pixel_noise_px = 0.3;
      o.seed = static_cast<std::uint64_t>(1000 + t);
      SyntheticScene s = make_synthetic_scene(o);
      std::mt19937_64 rng(static_cast<std::uint64_t>(t));
      for (auto& v : s.problem.views) {
        std::shuffle(v.points.begin(), v.points.end(), rng);
        v.points.resize(std::min<std::size_t>(v.points.size(), static_cast<std::size_t>(n)));
      }
      CalibrationOptions opt;
      opt.min_points_per_view = 5;
      try {
        const CalibrationResult r = calibrate(s.problem, opt);
        lin.add(rotation_error_deg(r.linear.flange_T_camera, s.true_flange_T_camera),
                1e3 * translation_error_m(r.linear.flange_T_camera, s.true_flange_T_camera), 0);
        ref.add(rotation_error_deg(r.flange_T_camera, s.true_flange_T_camera),
                1e3 * translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 0);
      } catch (const CalibrationError&) {
      }
    }
    std::printf("| %d | %.5f | %.4f | %.5f | %.4f |%s\n", n, lin.rot(), lin.tr(), ref.rot(), ref.tr(),
                lin.n < curve_trials ? " (some trials refused)" : "");
  }
}

}  // namespace

int main(int argc, char** argv) {
  const int trials = argc > 1 ? std::atoi(argv[1]) : 200;
  const int pose_error_trials = argc > 2 ? std::atoi(argv[2]) : 100;
  const int realistic_opencv_trials = argc > 3 ? std::atoi(argv[3]) : trials > 0 ? 40 : 0;  // "0 N": the trust table alone, as before
  if (trials <= 0) {  // the pose error tables only (0 0 N: the realistic OpenCV comparison only)
    if (pose_error_trials > 0) trust_table(pose_error_trials);
    if (realistic_opencv_trials > 0) realistic_opencv_table(realistic_opencv_trials);
    return 0;
  }
  const auto t_start = std::chrono::steady_clock::now();
  opencv_table(bound_table(trials));
  points_curve(trials);
  trust_table(pose_error_trials);
  if (realistic_opencv_trials > 0) realistic_opencv_table(realistic_opencv_trials);
  std::printf("\nReport generated in %.0f s.\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count());
  return 0;
}
