// The camera model choice's significance level against its cost (model_choice.hpp, docs/method.md):
// on nominal scenes, how often a richer model is chosen and what that costs against the
// Cramer-Rao bound; on scenes whose camera is off nominal, whether the principal point is still
// estimated and what the errors are. Every candidate is solved once per scene (calibrate() with the
// model given) and the choice made at several levels over the same solves; significance 0.5 leaves
// no likelihood-ratio margin (quantile below 2 p), i.e. the one-standard-error rule alone, the
// design before. All candidates at once (calibrate() stages S_x; that moved no figure measured).
//
//   model_choice_report [trials=200] [cell=all: 0..5, in the table's order]
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/model_choice.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"

using namespace handeye::core;
using Plan = SyntheticSceneOptions::Plan;

namespace {

struct Cell {
  const char* name;
  Plan plan;
  Eigen::Vector2d pp_off;
  double k1, k2, pose_t_m, pose_r_deg;
  bool declared;
  double spin_deg = 0.0;
};

constexpr double kLevels[] = {0.5, 0.01, 3e-3, 1e-3};

struct Tally {
  double e2r = 0, e2t = 0;
  int richer = 0, pp = 0;
};

void run_cell(const Cell& c, int trials) {
  const bool nominal = c.pp_off.isZero() && c.k1 == 0 && c.pose_t_m == 0;
  std::vector<Tally> at(std::size(kLevels) + 1);  // the last: the true model given
  double br = 0, bt = 0;
  int n = 0;
  for (int seed = 1; seed <= trials; ++seed) {
    SyntheticSceneOptions o;
    o.plan = c.plan;
    o.mask_pose_taught = c.plan == Plan::kTranslations;
    o.pixel_noise_px = 0.3;
    o.seed = static_cast<std::uint64_t>(seed);
    o.principal_point_offset_px = c.pp_off;
    o.lens_k1 = c.k1;
    o.lens_k2 = c.k2;
    o.flange_translation_noise_m = c.pose_t_m;
    o.flange_rotation_noise_deg = c.pose_r_deg;
    o.declare_flange_noise = c.declared;
    o.camera_spin_deg = c.spin_deg;
    const SyntheticScene s = make_synthetic_scene(o);
    CameraModelSpec truth;
    truth.principal_point = !c.pp_off.isZero();
    truth.k1 = c.k1 != 0;
    truth.k2 = c.k2 != 0;
    std::vector<SolvedCandidate> solved;
    std::vector<std::array<double, 2>> err;
    for (const CameraModelSpec& spec : candidate_models(IntrinsicSettings{})) {
      CalibrationOptions opt;
      opt.reuse_model = spec;
      try {
        const CalibrationResult r = calibrate(s.problem, opt);
        solved.push_back({spec, r.refinement});
        err.push_back({rotation_error_deg(r.flange_T_camera, s.true_flange_T_camera),
                       1e3 * translation_error_m(r.flange_T_camera, s.true_flange_T_camera)});
      } catch (const CalibrationError&) {
      }
    }
    if (solved.empty()) continue;
    ++n;
    auto add = [&](Tally& t, const CameraModelSpec& chosen) {
      for (std::size_t i = 0; i < solved.size(); ++i) {
        if (!(solved[i].spec == chosen)) continue;
        t.e2r += err[i][0] * err[i][0];
        t.e2t += err[i][1] * err[i][1];
      }
      t.richer += !(chosen == CameraModelSpec{});
      t.pp += chosen.principal_point;
    };
    for (std::size_t l = 0; l < std::size(kLevels); ++l) add(at[l], choose_camera_model(solved, IntrinsicSettings{}, s.problem, kLevels[l]).chosen);
    add(at.back(), truth);
    if (nominal) {
      RefineOptions ro;
      ro.estimate_mask_pose = !o.mask_pose_taught;
      const Eigen::MatrixXd C = cramer_rao_bound(s.problem, {s.true_flange_T_camera, s.true_base_T_mask, s.true_camera}, ro, 0.3);
      br += C.topLeftCorner<3, 3>().trace() * std::pow(180.0 / M_PI, 2);
      bt += C.block<3, 3>(3, 3).trace() * 1e6;
    }
  }
  for (std::size_t l = 0; l <= std::size(kLevels); ++l) {
    const Tally& t = at[l];
    char level[48];
    if (l == std::size(kLevels)) std::snprintf(level, sizeof level, "true model given");
    else if (kLevels[l] >= 0.5) std::snprintf(level, sizeof level, "one standard error only (before)");
    else std::snprintf(level, sizeof level, "%.1f %%", 100 * kLevels[l]);
    const double rr = std::sqrt(t.e2r / n), rt = std::sqrt(t.e2t / n);
    if (nominal) {
      std::printf("| %s | %s | %d of %d | %d | %.5f | %.2f | %.4f | %.2f |\n", c.name, level, t.richer, n, t.pp, rr,
                  rr / std::sqrt(br / n), rt, rt / std::sqrt(bt / n));
    } else {
      std::printf("| %s | %s | %d of %d | %d | %.5f | | %.4f | |\n", c.name, level, t.richer, n, t.pp, rr, rt);
    }
  }
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  const int trials = argc > 1 ? std::atoi(argv[1]) : 200;
  std::printf("Camera model choice at several significance levels, the same solves; 0.3 px pixel noise, %d seeds "
              "(1..%d) per cell. \"x CRB\": RMS error over the RMS Cramer-Rao bound of the nominal (f-only) model.\n\n",
              trials, trials);
  std::printf("| cell | level | richer than f | principal point | rotation (deg) | x CRB | translation (mm) | x CRB |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  const Eigen::Vector2d none = Eigen::Vector2d::Zero(), off = {6.0, -4.0};
  const Cell cells[] = {
      {"nominal, taught mask, translations", Plan::kTranslations, none, 0, 0, 0, 0, false},
      {"nominal, taught mask, translations, camera spun 90 deg", Plan::kTranslations, none, 0, 0, 0, 0, false, 90.0},
      {"nominal, unknown mask, tilted", Plan::kTiltedViews, none, 0, 0, 0, 0, false},
      {"pp (6, -4) px, k1 -0.03, 0.05 mm / 0.005 deg declared, taught", Plan::kTranslations, off, -0.03, 0, 5e-5, 0.005, true},
      {"pp (6, -4) px, k1 -0.03, 0.05 mm / 0.005 deg declared, unknown", Plan::kTiltedViews, off, -0.03, 0, 5e-5, 0.005, true},
      {"pp (6, -4) px, k1 -0.03, k2 0.01, 0.1 mm / 0.02 deg undeclared, taught", Plan::kTranslations, off, -0.03, 0.01, 1e-4, 0.02, false},
  };
  const int only = argc > 2 ? std::atoi(argv[2]) : -1;
  for (int i = 0; i < static_cast<int>(std::size(cells)); ++i) {
    if (only < 0 || only == i) run_cell(cells[i], trials);
  }
  return 0;
}
