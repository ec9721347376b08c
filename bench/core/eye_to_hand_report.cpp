// Eye-to-hand accuracy (issue 13 item 1): the camera fixed in the cell, the mask on the flange
// (SyntheticSceneOptions::eye_to_hand(), the flange about 1.1 m from the base origin). Prints
// Markdown tables (docs/benchmarks.md quotes them):
//  - pixel noise only: RMS errors of base_T_camera against the Cramer-Rao bound of the same scenes;
//  - the same observations through OpenCV's methods (opencv_handeye.hpp);
//  - realistic noise: the robot's pose error (declared or not), the principal point off its
//    nominal, lens distortion, the camera model chosen by calibrate(): errors against the bound of
//    the model with pose error, the stddevs' coverage, and OpenCV on the same observations.
//
//   eye_to_hand_report [trials=100] [realistic_trials=50]
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "opencv_handeye.hpp"  // Acc, opencv_methods

using namespace handeye::core;
using namespace handeye::bench;
using Plan = SyntheticSceneOptions::Plan;

namespace {

constexpr double kDeg = M_PI / 180.0;

struct Noise {
  double pixel_px = 0.3;
  double flange_t_m = 0.0, flange_r_deg = 0.0;
  bool declared = false;
  bool camera_off = false;  // principal point (6, -4) px off its nominal, k1 = -0.03, k2 = 0.01
};

SyntheticSceneOptions scene(Plan plan, const Noise& n, int seed) {
  SyntheticSceneOptions o = SyntheticSceneOptions::eye_to_hand();
  o.plan = plan;
  o.mask_pose_taught = plan == Plan::kTranslations;
  o.pixel_noise_px = n.pixel_px;
  o.flange_translation_noise_m = n.flange_t_m;
  o.flange_rotation_noise_deg = n.flange_r_deg;
  o.declare_flange_noise = n.declared;
  if (n.camera_off) {
    o.principal_point_offset_px = {6.0, -4.0};
    o.lens_k1 = -0.03;
    o.lens_k2 = 0.01;
  }
  o.seed = static_cast<std::uint64_t>(seed);
  return o;
}

struct Row {
  Acc linear, refined, mask;
  Acc given_intrinsics;  // ours with the true intrinsics held, as OpenCV's solvePnP gets them
  std::map<std::string, Acc> opencv;
  double bound_r = 0, bound_t = 0;  // summed traces (rad^2, m^2)
  double given_bound_r = 0, given_bound_t = 0;  // the same with the intrinsics known (OpenCV's terms); tilted views
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int within3 = 0, refused = 0;
  std::map<std::string, int> models;
};

void trial(Row& row, Plan plan, const Noise& n, int seed) {
  const SyntheticScene s = make_synthetic_scene(scene(plan, n, seed));
  CalibrationOptions opt;
  if (!n.camera_off) opt.reuse_model = CameraModelSpec{};  // the nominal camera is exact: f only
  CalibrationResult r;
  try {
    r = calibrate(s.problem, opt);
  } catch (const CalibrationError&) {
    ++row.refused;
    return;
  }
  const Pose& X = s.true_flange_T_camera;  // base_T_camera
  row.linear.add(rotation_error_deg(r.linear.flange_T_camera, X), 1e3 * translation_error_m(r.linear.flange_T_camera, X), 0);
  row.refined.add(rotation_error_deg(r.flange_T_camera, X), 1e3 * translation_error_m(r.flange_T_camera, X),
                  r.camera.focal_length_px - s.true_camera.focal_length_px);
  if (r.mask_pose_estimated) {
    row.mask.add(rotation_error_deg(r.base_T_mask, s.true_base_T_mask), 1e3 * translation_error_m(r.base_T_mask, s.true_base_T_mask), 0);
  }
  const Eigen::Vector3d w = matrix_to_rotation_vector(r.flange_T_camera.linear() * X.linear().transpose());
  const Eigen::Vector3d dt = r.flange_T_camera.translation() - X.translation();
  for (int i = 0; i < 3; ++i) {
    const double a = w[i] / (r.stddev.rotation_deg[i] * kDeg), b = dt[i] / r.stddev.translation_m[i];
    row.z2[i] += a * a;
    row.z2[i + 3] += b * b;
    row.within3 += (std::abs(a) <= 3) + (std::abs(b) <= 3);
  }
  row.models[r.model.chosen.describe()]++;
  RefineOptions ro;  // the model that generated the data
  ro.estimate_mask_pose = !s.problem.base_T_mask.has_value();
  if (n.camera_off) ro.intrinsics.principal_point = ro.intrinsics.k1 = ro.intrinsics.k2 = true;
  const Eigen::MatrixXd C = cramer_rao_bound(s.exact, {X, s.true_base_T_mask, s.true_camera}, ro, n.pixel_px,
                                             {n.flange_t_m, n.flange_r_deg});
  row.bound_r += C.topLeftCorner<3, 3>().trace();
  row.bound_t += C.block<3, 3>(3, 3).trace();
  if (plan != Plan::kTiltedViews) return;  // OpenCV's methods need rotations
  RefineOptions known = ro;  // the intrinsics known, as OpenCV's solvePnP is given them
  known.intrinsics = CameraModelSpec{false, false, false, false, false};
  const Eigen::MatrixXd G = cramer_rao_bound(s.exact, {X, s.true_base_T_mask, s.true_camera}, known, n.pixel_px,
                                             {n.flange_t_m, n.flange_r_deg});
  row.given_bound_r += G.topLeftCorner<3, 3>().trace();
  row.given_bound_t += G.block<3, 3>(3, 3).trace();
  CalibrationProblem same = s.problem;
  same.camera = s.true_camera;
  CalibrationOptions held;
  held.intrinsics = {IntrinsicSetting::kHold, IntrinsicSetting::kHold, IntrinsicSetting::kHold, IntrinsicSetting::kHold,
                     IntrinsicSetting::kHold};
  const CalibrationResult h = calibrate(same, held);
  row.given_intrinsics.add(rotation_error_deg(h.flange_T_camera, X), 1e3 * translation_error_m(h.flange_T_camera, X), 0);
  for (const auto& [name, pose] : opencv_methods(s)) {
    row.opencv[name].add(rotation_error_deg(pose, X), 1e3 * translation_error_m(pose, X), 0);
  }
}

double bound_deg(const Row& r) { return std::sqrt(r.bound_r / std::max(1, r.refined.n)) / kDeg; }
double bound_mm(const Row& r) { return 1e3 * std::sqrt(r.bound_t / std::max(1, r.refined.n)); }

void pixel_table(int trials, std::vector<std::pair<std::string, Row>>& opencv_rows) {
  std::printf("Eye-to-hand, pixel noise only: 10 x 10 dot mask (20 mm pitch) on the flange, 15 views, 1280 x 1024 "
              "camera fixed 1.3 m above the base plane, f = 1200 px, mask at about 0.45 m from it; %d trials per row "
              "(seeds 1..%d). RMS errors of base_T_camera (rotation: angle of the error rotation; translation: length of "
              "the error vector), and their ratio to the RMS Cramer-Rao bound of the same scenes (base_T_camera, f, "
              "flange_T_mask when unknown).\n\n", trials, trials);
  std::printf("| scene | noise (px) | linear rotation (deg) | linear translation (mm) | refined rotation (deg) | x CRB | refined translation (mm) | x CRB | flange_T_mask (deg / mm) |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (const Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (const double px : {0.1, 0.3, 1.0}) {
      Row row;
      Noise n;
      n.pixel_px = px;
      for (int t = 1; t <= trials; ++t) trial(row, plan, n, t);
      const char* name = plan == Plan::kTranslations ? "taught mask, translation plan" : "unknown mask, tilted views";
      std::printf("| %s | %.1f | %.5f | %.4f | %.5f | %.2f | %.4f | %.2f |", name, px, row.linear.rot(), row.linear.tr(),
                  row.refined.rot(), row.refined.rot() / bound_deg(row), row.refined.tr(), row.refined.tr() / bound_mm(row));
      if (row.mask.n) std::printf(" %.5f / %.4f |", row.mask.rot(), row.mask.tr());
      else std::printf(" taught |");
      if (row.refused) std::printf(" (%d refused)", row.refused);
      std::printf("\n");
      std::fflush(stdout);
      if (plan == Plan::kTiltedViews) opencv_rows.emplace_back(std::to_string(px).substr(0, 3) + " px", row);
    }
  }
}

void realistic_table(int trials, std::vector<std::pair<std::string, Row>>& opencv_rows) {
  std::printf("\nEye-to-hand at realistic noise: 0.3 px pixel noise, the robot's pose error per view and axis as given "
              "(on base_T_flange: at the flange's 1.1 m from the base origin a 0.01 deg rotation error is 0.19 mm in the "
              "inverted pose), declared to the solver or not; the true principal point (6, -4) px off the nominal one given "
              "to the solver, k1 = -0.03, k2 = 0.01; the camera model chosen by calibrate(); %d trials per row. \"x bound\": "
              "RMS error over the RMS Cramer-Rao bound of the model with pose error (f, principal point, k1, k2, "
              "flange_T_mask when unknown). \"z RMS\": error / reported stddev, RMS per axis (rx ry rz tx ty tz).\n\n", trials);
  std::printf("| scene | pose error per view | declared | rotation (deg) | x bound | translation (mm) | x bound | z RMS rx ry rz tx ty tz | within 3 sigma | models chosen |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (const std::array<double, 2> level : {std::array<double, 2>{5e-5, 0.01}, std::array<double, 2>{1e-4, 0.02}}) {
      for (const bool declared : {false, true}) {
        Noise n;
        n.flange_t_m = level[0];
        n.flange_r_deg = level[1];
        n.declared = declared;
        n.camera_off = true;
        Row row;
        for (int t = 1; t <= trials; ++t) trial(row, plan, n, 1000 + t);
        const int k = std::max(1, row.refined.n);
        std::string models;
        for (const auto& [m, c] : row.models) models += (models.empty() ? "" : "; ") + m + ": " + std::to_string(c);
        std::printf("| %s | %.2f mm, %.3f deg | %s | %.5f | %.2f | %.4f | %.2f |",
                    plan == Plan::kTranslations ? "taught mask, translations" : "unknown mask, tilted", level[0] * 1e3, level[1],
                    declared ? "yes" : "no", row.refined.rot(), row.refined.rot() / bound_deg(row), row.refined.tr(),
                    row.refined.tr() / bound_mm(row));
        for (int i = 0; i < 6; ++i) std::printf(" %.2f", std::sqrt(row.z2[i] / k));
        std::printf(" | %.1f %% | %s |", 100.0 * row.within3 / (6.0 * k), models.c_str());
        if (row.refused) std::printf(" (%d refused)", row.refused);
        std::printf("\n");
        std::fflush(stdout);
        if (plan == Plan::kTiltedViews && !declared) {
          char label[96];
          std::snprintf(label, sizeof label, "realistic: 0.3 px, %.2f mm / %.3f deg, pp off, k1 k2", level[0] * 1e3, level[1]);
          opencv_rows.emplace_back(label, row);
        }
      }
    }
  }
}

void opencv_table(const std::vector<std::pair<std::string, Row>>& rows) {
  std::printf("\nEye-to-hand, unknown mask, tilted views: the same observations through OpenCV 4.6 (per-view solvePnP with "
              "the true intrinsics, then calibrateHandEye on the inverted flange poses, or calibrateRobotWorldHandEye with "
              "the robot base as its gripper). RMS rotation (deg) / translation (mm) errors of base_T_camera. \"ours\": "
              "the solver estimating its intrinsics from the nominal camera (the tables above); \"ours, given\": the solver "
              "given the true intrinsics and holding them, as OpenCV's solvePnP is. \"bound\": the RMS Cramer-Rao bound of "
              "the same scenes under the same noise (the flange pose error in the model), of the model ours estimates "
              "(f; principal point, k1, k2 at realistic noise; flange_T_mask); \"bound, given\": with the intrinsics known. "
              "\"/ best OpenCV\": over the best OpenCV method per column, the smallest ratio an unbiased estimator "
              "could reach.\n\n");
  std::printf("| noise | ours | ours, given | Tsai | Park | Horaud | Andreff | Daniilidis | Shah | Li | ours / best OpenCV (rot, tr) | ours, given / best OpenCV (rot, tr) | bound | bound, given | bound / best OpenCV (rot, tr) | bound, given / best OpenCV (rot, tr) |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& [label, row] : rows) {
    std::printf("| %s | %.5f / %.4f | %.5f / %.4f |", label.c_str(), row.refined.rot(), row.refined.tr(), row.given_intrinsics.rot(),
                row.given_intrinsics.tr());
    const BestOpenCv best = print_opencv_cells(row.opencv);
    const int k = std::max(1, row.refined.n);
    const double gr = std::sqrt(row.given_bound_r / k) / kDeg, gt = 1e3 * std::sqrt(row.given_bound_t / k);
    std::printf(" %.2f, %.2f | %.2f, %.2f | %.5f / %.4f | %.5f / %.4f | %.2f, %.2f | %.2f, %.2f |\n", row.refined.rot() / best.rot,
                row.refined.tr() / best.tr, row.given_intrinsics.rot() / best.rot, row.given_intrinsics.tr() / best.tr, bound_deg(row),
                bound_mm(row), gr, gt, bound_deg(row) / best.rot, bound_mm(row) / best.tr, gr / best.rot, gt / best.tr);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const int trials = argc > 1 ? std::atoi(argv[1]) : 100;
  const int realistic_trials = argc > 2 ? std::atoi(argv[2]) : 50;
  const auto t_start = std::chrono::steady_clock::now();
  std::vector<std::pair<std::string, Row>> opencv_rows;
  if (trials > 0) pixel_table(trials, opencv_rows);
  if (realistic_trials > 0) realistic_table(realistic_trials, opencv_rows);
  opencv_table(opencv_rows);
  std::printf("\nReport generated in %.0f s.\n", std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count());
  return 0;
}
