// Arms with restricted rotation (issue 13 item 2): accuracy against the truth and the Cramer-Rao
// bound, and the stddevs' coverage, for a gantry (limits.rotation = "none") and a SCARA
// ("about_z") on synthetic cells with realistic noise (pixel noise 0.3 px, flange pose error
// 0.05 mm / 0.005 deg declared in half the seeds, principal point 7 px off nominal, k1 -0.03),
// views planned by plan_views within the freedom (12 per calibration) and taken in the cell.
//
// Cases: none and about_z with the mask taught; about_z with the mask unknown and the camera
// height given (held at the truth; calibrate() then estimates the principal point, docs/method.md).
//
// Usage: restricted_report [seeds]   (default 50)
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/plan.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "synthetic_cells.hpp"  // plan_scene, shared with the tests

using namespace handeye::core;

namespace {

constexpr double kDeg = M_PI / 180.0;

SyntheticSceneOptions realistic(bool taught, std::uint64_t seed) {
  SyntheticSceneOptions o;
  o.mask_pose_taught = taught;
  o.pixel_noise_px = 0.3;
  o.flange_translation_noise_m = 5e-5;
  o.flange_rotation_noise_deg = 0.005;
  o.declare_flange_noise = seed % 2 == 0;
  o.principal_point_offset_px = {6.0, -4.0};
  o.lens_k1 = -0.03;
  o.seed = seed;
  return o;
}

struct Case {
  const char* name;
  RotationFreedom freedom;
  bool taught;
};

struct Tally {
  Eigen::Matrix<double, 6, 1> err2 = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 1> bound2 = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int within1 = 0, within3 = 0, axes = 0, n = 0, refused = 0;
};

void run(const Case& c, int seeds) {
  Tally t;
  for (int seed = 1; seed <= seeds; ++seed) {
    SyntheticCell cell(realistic(c.taught, static_cast<std::uint64_t>(1000 + seed)));
    const SyntheticSceneOptions& o = cell.options();
    const PlanScene scene = handeye::test::plan_scene(cell);
    PlanLimits limits;
    limits.rotation = c.freedom;
    PlanOptions po;
    po.views = 12;
    const Plan plan = plan_views(scene, limits, po);
    CalibrationProblem problem = cell.empty_problem(), exact = cell.empty_problem();
    for (const Pose& pose : plan.base_T_flange) {
      problem.views.push_back(cell.view_at(pose));
      exact.views.push_back(problem.views.back());
      exact.views.back().base_T_flange = pose;
    }
    CalibrationOptions opt;
    opt.rotation = c.freedom;
    if (!c.taught) {
      opt.given_flange_translation_m[2] = o.flange_T_camera.translation().z();
    }
    CalibrationResult r;
    try {
      r = calibrate(problem, opt);
    } catch (const CalibrationError& e) {
      ++t.refused;
      std::fprintf(stderr, "%s seed %d refused: %s\n", c.name, seed, e.what());
      continue;
    }
    RefineOptions ro;
    ro.estimate_mask_pose = !c.taught;
    ro.intrinsics.principal_point = true;
    ro.intrinsics.k1 = true;
    if (!c.taught) ro.hold_flange_translation[2] = true;
    const Eigen::MatrixXd crb = cramer_rao_bound(exact, {o.flange_T_camera, o.base_T_mask, cell.true_camera()}, ro, 0.3, {5e-5, 0.005});
    Eigen::Matrix<double, 6, 1> e, s;
    e << matrix_to_rotation_vector(r.flange_T_camera.linear() * o.flange_T_camera.linear().transpose()),
        r.flange_T_camera.translation() - o.flange_T_camera.translation();
    s << r.stddev.rotation_deg * kDeg, r.stddev.translation_m;
    for (int i = 0; i < 6; ++i) {
      t.err2[i] += e[i] * e[i];
      t.bound2[i] += crb(i, i);
      if (s[i] > 0) {
        t.z2[i] += std::pow(e[i] / s[i], 2);
        t.within1 += std::abs(e[i]) <= s[i];
        t.within3 += std::abs(e[i]) <= 3 * s[i];
        ++t.axes;
      }
    }
    ++t.n;
  }
  if (t.n == 0) return;
  const auto rms = [&](const Eigen::Matrix<double, 6, 1>& v, int i) { return std::sqrt(v[i] / t.n); };
  std::printf("| %s | %d | %.4f %.4f %.4f | %.3f %.3f %s | %.2f %.2f | %.2f %.2f %.2f %.2f %.2f %s | %.3f | %.3f | %d |\n", c.name, t.n,
              rms(t.err2, 0) / kDeg, rms(t.err2, 1) / kDeg, rms(t.err2, 2) / kDeg, rms(t.err2, 3) * 1e3, rms(t.err2, 4) * 1e3,
              c.taught ? (std::to_string(rms(t.err2, 5) * 1e3).substr(0, 5)).c_str() : "held",
              std::sqrt(t.err2.head<3>().sum() / t.bound2.head<3>().sum()),
              std::sqrt((c.taught ? t.err2.tail<3>().sum() : t.err2.segment<2>(3).sum()) /
                        (c.taught ? t.bound2.tail<3>().sum() : t.bound2.segment<2>(3).sum())),
              rms(t.z2, 0), rms(t.z2, 1), rms(t.z2, 2), rms(t.z2, 3), rms(t.z2, 4),
              c.taught ? std::to_string(rms(t.z2, 5)).substr(0, 4).c_str() : "-", static_cast<double>(t.within1) / t.axes,
              static_cast<double>(t.within3) / t.axes, t.refused);
}

}  // namespace

int main(int argc, char** argv) {
  const int seeds = argc > 1 ? std::atoi(argv[1]) : 50;
  std::printf("| case | trials | RMS error rx ry rz (deg) | RMS error tx ty tz (mm) | error / CRB rot, transl | error / stddev RMS per axis | "
              "within 1 sigma | within 3 sigma | refused |\n|---|---|---|---|---|---|---|---|---|\n");
  for (const Case& c : {Case{"none, mask taught", RotationFreedom::kNone, true}, Case{"about_z, mask taught", RotationFreedom::kAboutBaseZ, true},
                        Case{"about_z, mask unknown, tz given", RotationFreedom::kAboutBaseZ, false}}) {
    run(c, seeds);
  }
  return 0;
}
