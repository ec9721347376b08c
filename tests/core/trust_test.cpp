// Issue 11: the flange pose error in the estimator, variances from the data, the camera model
// chosen from the data, honest uncertainty, the error budget. Accuracy is measured against ground
// truth over seeded trials, with bounds on both sides derived from the number of trials.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye::core;
using Plan = SyntheticSceneOptions::Plan;

namespace {

constexpr double kDeg = M_PI / 180.0;

// A scene in the style of the accuracy report: 15 views, 0.3 px, the principal point 20 px off
// its nominal value and the radial distortion of a real lens, which the solver is not told.
SyntheticSceneOptions realistic(Plan plan, double pose_t_m, double pose_r_deg, bool declared, std::uint64_t seed) {
  SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == Plan::kTranslations;
  o.pixel_noise_px = 0.3;
  o.seed = seed;
  o.flange_translation_noise_m = pose_t_m;
  o.flange_rotation_noise_deg = pose_r_deg;
  o.declare_flange_noise = declared;
  o.principal_point_offset_px = {16.0, -12.0};
  o.lens_k1 = -0.08;
  o.lens_k2 = 0.04;
  return o;
}

struct PoseError {
  Eigen::Vector3d rotation_rad;  // left: about the flange axes, as the stddevs
  Eigen::Vector3d translation_m;
};

PoseError error_of(const Pose& estimate, const Pose& truth) {
  return {matrix_to_rotation_vector(estimate.linear() * truth.linear().transpose()),
          estimate.translation() - truth.translation()};
}

ModelParameters truth_of(const SyntheticScene& s) { return {s.true_flange_T_camera, s.true_base_T_mask, s.true_camera}; }

// The camera model that generated a realistic() scene: f, principal point, k1, k2.
CameraModelSpec true_model() {
  CameraModelSpec m;
  m.principal_point = m.k1 = m.k2 = true;
  return m;
}

// Accumulates errors against the Cramer-Rao bound and against the reported stddevs.
struct Tally {
  double err2_rot = 0, err2_tr = 0, crb_rot = 0, crb_tr = 0;
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int n = 0, within1 = 0, within3 = 0;

  void add(const CalibrationResult& r, const SyntheticScene& s, const Eigen::MatrixXd& crb) {
    const PoseError e = error_of(r.flange_T_camera, s.true_flange_T_camera);
    err2_rot += e.rotation_rad.squaredNorm();
    err2_tr += e.translation_m.squaredNorm();
    crb_rot += crb.topLeftCorner<3, 3>().trace();
    crb_tr += crb.block<3, 3>(3, 3).trace();
    for (int i = 0; i < 3; ++i) {
      const double zr = e.rotation_rad[i] / (r.stddev.rotation_deg[i] * kDeg);
      const double zt = e.translation_m[i] / r.stddev.translation_m[i];
      z2[i] += zr * zr;
      z2[i + 3] += zt * zt;
      within1 += (std::abs(zr) <= 1) + (std::abs(zt) <= 1);
      within3 += (std::abs(zr) <= 3) + (std::abs(zt) <= 3);
    }
    ++n;
  }
  [[nodiscard]] double rotation_over_bound() const { return std::sqrt(err2_rot / crb_rot); }
  [[nodiscard]] double translation_over_bound() const { return std::sqrt(err2_tr / crb_tr); }
  [[nodiscard]] double z_rms(int axis) const { return std::sqrt(z2[axis] / n); }
  [[nodiscard]] double fraction_within(int k) const { return (k == 1 ? within1 : within3) / (6.0 * n); }
};

}  // namespace

// ---- The estimator --------------------------------------------------------------------------

TEST(MixedSystem, ReducedCovarianceEqualsDenseGeneralisedLeastSquares) {
  // The Schur reduction against the dense GLS information sum_k J_k^T (s^2 I + B_k S B_k^T)^-1 J_k.
  auto o = realistic(Plan::kTiltedViews, 1e-4, 0.01, false, 3);
  o.num_views = 5;
  const SyntheticScene s = make_synthetic_scene(o);
  RefineOptions ro;
  ro.intrinsics = true_model();
  const double sigma = 0.3;
  const FlangePoseSigma flange{1e-4, 0.01};
  const Eigen::MatrixXd schur = cramer_rao_bound(s.exact, truth_of(s), ro, sigma, flange);
  const ReprojectionModel model(s.exact, ro);
  Eigen::Matrix<double, 6, 1> S;
  S << Eigen::Vector3d::Constant(std::pow(0.01 * kDeg, 2)), Eigen::Vector3d::Constant(1e-8);
  Eigen::MatrixXd info = Eigen::MatrixXd::Zero(model.num_parameters(), model.num_parameters());
  for (int k = 0; k < model.num_views(); ++k) {
    Eigen::VectorXd r;
    Eigen::MatrixXd J, B;
    model.view(k, truth_of(s), PoseCorrection::Zero(), r, &J, &B);
    const Eigen::MatrixXd V = sigma * sigma * Eigen::MatrixXd::Identity(r.size(), r.size()) + B * S.asDiagonal() * B.transpose();
    info += J.transpose() * V.ldlt().solve(J);
  }
  const Eigen::MatrixXd dense = info.inverse();
  EXPECT_LT((schur - dense).norm(), 1e-7 * dense.norm());
  // And the pose error matters here: the pixel-only bound is much smaller.
  const Eigen::MatrixXd pixel_only = cramer_rao_bound(s.exact, truth_of(s), ro, sigma);
  EXPECT_GT(schur(3, 3), 2.0 * pixel_only(3, 3));
}

TEST(Refine, PoseCorrectionsRecoverWhatTheImagesShowOfThePoseErrors) {
  // Little pixel noise, large pose error. Each view predicted with its corrected flange pose lies
  // close to its true image, and much closer than predicted with the reported pose; the part of a
  // correction an image cannot show (a turn about the mask's centre) is left to the prior.
  auto o = realistic(Plan::kTiltedViews, 3e-4, 0.03, false, 5);
  o.pixel_noise_px = 0.05;
  const SyntheticScene s = make_synthetic_scene(o);
  CalibrationOptions opt;
  opt.reuse_model = true_model();
  const CalibrationResult r = calibrate(s.problem, opt);
  ASSERT_EQ(r.weighting.chosen, PoseWeighting::kNoiseModel);
  double reported = 0, corrected = 0;
  for (std::size_t k = 0; k < s.problem.views.size(); ++k) {
    const Pose truth = (s.true_base_T_flange[k] * s.true_flange_T_camera).inverse() * s.true_base_T_mask;
    const Pose rep = (s.problem.views[k].base_T_flange * r.flange_T_camera).inverse() * r.base_T_mask;
    const Pose cor =
        (perturb_left(s.problem.views[k].base_T_flange, r.refinement.pose_corrections[k]) * r.flange_T_camera).inverse() * r.base_T_mask;
    for (const auto& p : s.problem.views[k].points) {
      const Eigen::Vector3d P = s.problem.mask.point_m(p.row, p.col);
      const Eigen::Vector2d t = s.true_camera.project(truth * P);
      reported += (r.camera.project(rep * P) - t).squaredNorm();
      corrected += (r.camera.project(cor * P) - t).squaredNorm();
    }
  }
  EXPECT_LT(corrected, 0.01 * reported) << "corrected " << std::sqrt(corrected) << " reported " << std::sqrt(reported);
  EXPECT_GT(corrected, 0.0);
}

TEST(VarianceComponents, EstimatedFromTheDataWhetherDeclaredOrNot) {
  // Mean over 12 seeds of the estimates: each has a relative stddev of about 10-20 %, the mean of
  // 12 about 5 %; bounds at +-15 %.
  for (bool declared : {false, true}) {
    double sigma = 0, st = 0, sr = 0;
    const int trials = 12;
    for (int seed = 1; seed <= trials; ++seed) {
      const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, declared, static_cast<std::uint64_t>(seed)));
      CalibrationOptions opt;
      opt.reuse_model = true_model();
      const CalibrationResult r = calibrate(s.problem, opt);
      EXPECT_EQ(r.noise.flange_origin, declared ? VarianceOrigin::kEstimatedWithPrior : VarianceOrigin::kEstimated);
      sigma += r.noise.pixel_sigma_px / trials;
      st += r.noise.flange.translation_m / trials;
      sr += r.noise.flange.rotation_deg / trials;
    }
    const char* what = declared ? "declared" : "undeclared";
    EXPECT_NEAR(sigma, 0.3, 0.015) << what;
    EXPECT_NEAR(st, 1e-4, 1.5e-5) << what;
    EXPECT_NEAR(sr, 0.01, 0.0015) << what;
  }
}

TEST(VarianceComponents, ADeclaredValueIsAPriorNotTheTruth) {
  // Declared three times too large, as a prior of 6 pseudo-observations per group: the estimate is
  // (r s^2 + 6 s0^2) / (r + 6) with r the data's redundancy (about 25-40 of the 45 pose
  // components), so it follows the data, not the declaration.
  const int trials = 6;
  for (int seed = 1; seed <= trials; ++seed) {
    SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, false, static_cast<std::uint64_t>(seed)));
    CalibrationOptions opt;
    opt.reuse_model = true_model();
    const CalibrationResult undeclared = calibrate(s.problem, opt);
    s.problem.flange_pose_sigma = FlangePoseSigma{3e-4, 0.03};
    const CalibrationResult declared = calibrate(s.problem, opt);
    const double r = declared.noise.redundancy_flange_translation, nu = NoiseModelOptions{}.prior_pseudo_observations;
    const double expected = std::sqrt((r * std::pow(undeclared.noise.flange.translation_m, 2) + nu * 9e-8) / (r + nu));
    EXPECT_NEAR(declared.noise.flange.translation_m, expected, 0.25 * expected) << "seed " << seed;
    EXPECT_LT(declared.noise.flange.translation_m, 2e-4) << "seed " << seed;
    // No pose error at all: the estimate falls to what the views cannot resolve.
    const SyntheticScene z = make_synthetic_scene(realistic(Plan::kTiltedViews, 0, 0, false, static_cast<std::uint64_t>(seed)));
    EXPECT_LT(calibrate(z.problem, opt).noise.flange.translation_m, 2e-5) << "seed " << seed;
  }
}

TEST(VarianceComponents, BelowTheMinimumOfViewsTheDeclaredOrDefaultValueIsUsed) {
  auto o = realistic(Plan::kTiltedViews, 1e-4, 0.01, true, 2);
  o.num_views = 5;
  SyntheticScene s = make_synthetic_scene(o);
  CalibrationOptions opt;
  opt.reuse_model = CameraModelSpec{};
  const CalibrationResult declared = calibrate(s.problem, opt);
  EXPECT_EQ(declared.noise.flange_origin, VarianceOrigin::kDeclared);
  EXPECT_NEAR(declared.noise.flange.translation_m, 1e-4, 1e-15);
  s.problem.flange_pose_sigma.reset();
  const CalibrationResult undeclared = calibrate(s.problem, opt);
  EXPECT_EQ(undeclared.noise.flange_origin, VarianceOrigin::kDefault);
  EXPECT_NEAR(undeclared.noise.flange.translation_m, NoiseModelOptions{}.default_flange.translation_m, 1e-15);
  bool said = false;
  for (const auto& n : undeclared.notes) said |= n.find("not declared: the default") != std::string::npos;
  EXPECT_TRUE(said);
}

// ---- Accuracy against the bound of the model with pose error, and coverage ----------------------

TEST(Accuracy, WithinTheBoundOfThePoseErrorModelAndHonestStddevs) {
  // Pose error declared or not, mask taught (translation plan) or unknown (tilted views), principal
  // point off nominal and distortion in every scene; the camera model is chosen by calibrate().
  // 4 x 20 trials (fewer under HANDEYE_TRIAL_FRACTION, tests/support/trials.hpp); the RMS over 80
  // trials x 3 axes has a relative sampling stddev of about 5 %, a per-axis error/stddev RMS over
  // 80 trials about 8 %: the bounds are the targets widened by 3 of those, and the
  // sampling margins grow as sqrt(80 / trials) when fewer run.
  const int per_cell = handeye::test::trials(20, 5);
  Tally all;
  int noise_model = 0;
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (int level = 0; level < 2; ++level) {
      const double t = level == 0 ? 1e-4 : 3e-4, rdeg = level == 0 ? 0.01 : 0.03;
      for (int seed = 1; seed <= per_cell; ++seed) {
        const SyntheticScene s = make_synthetic_scene(realistic(plan, t, rdeg, level == 1, static_cast<std::uint64_t>(100 + seed)));
        const CalibrationResult r = calibrate(s.problem);
        RefineOptions ro;
        ro.estimate_mask_pose = plan == Plan::kTiltedViews;
        ro.intrinsics = true_model();
        all.add(r, s, cramer_rao_bound(s.exact, truth_of(s), ro, 0.3, {t, rdeg}));
        noise_model += r.weighting.chosen == PoseWeighting::kNoiseModel;
      }
    }
  }
  std::printf("error / bound: rotation %.3f, translation %.3f; error / stddev RMS %.2f %.2f %.2f %.2f %.2f %.2f; within 1 sigma "
              "%.3f, 3 sigma %.3f; noise model weighting in %d of %d\n",
              all.rotation_over_bound(), all.translation_over_bound(), all.z_rms(0), all.z_rms(1), all.z_rms(2), all.z_rms(3),
              all.z_rms(4), all.z_rms(5), all.fraction_within(1), all.fraction_within(3), noise_model, all.n);
  const double wide = handeye::test::widening(80, all.n);
  const double over = 0.15 * wide;  // 3 relative sampling stddevs of the RMS over all.n x 3 axes
  EXPECT_LT(all.rotation_over_bound(), (1 + over) * (1 + over));
  EXPECT_LT(all.translation_over_bound(), (1 + over) * (1 + over));
  EXPECT_GT(all.rotation_over_bound(), 1 - over);
  EXPECT_GT(all.translation_over_bound(), 1 - over);
  const double z = 0.24 * wide;  // 3 relative sampling stddevs of one axis's RMS over all.n
  for (int i = 0; i < 6; ++i) {
    EXPECT_GT(all.z_rms(i), 0.8 * (1 - z)) << "axis " << i;
    EXPECT_LT(all.z_rms(i), 1.25 * (1 + z)) << "axis " << i;
  }
  // A normal law puts 99.73 % within 3 sigma and 68.27 % within 1: the margins of the full test
  // (0.0273 below, 0.0827 below and 0.1173 above) widened by the same factor.
  EXPECT_GE(all.fraction_within(3), 0.9973 - 0.0273 * wide);
  EXPECT_GT(all.fraction_within(1), 0.6827 - 0.0827 * wide);
  EXPECT_LT(all.fraction_within(1), 0.6827 + 0.1173 * wide);
  EXPECT_GE(noise_model, all.n - 2);
}

TEST(Accuracy, WithoutPoseErrorAsGoodAsThePixelOnlyEstimate) {
  // At zero pose error the estimate is the pixel-only one (which sits at the pixel-only bound):
  // paired over the same scenes, the RMS errors agree within 5 %.
  double with = 0, pixel_only = 0;
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (int seed = 1; seed <= 10; ++seed) {
      const SyntheticScene s = make_synthetic_scene(realistic(plan, 0, 0, false, static_cast<std::uint64_t>(seed)));
      CalibrationOptions opt;
      opt.reuse_model = true_model();
      with += error_of(calibrate(s.problem, opt).flange_T_camera, s.true_flange_T_camera).translation_m.squaredNorm();
      opt.noise.pose_corrections = false;
      pixel_only += error_of(calibrate(s.problem, opt).flange_T_camera, s.true_flange_T_camera).translation_m.squaredNorm();
    }
  }
  EXPECT_LT(std::sqrt(with / pixel_only), 1.05);
  EXPECT_GT(std::sqrt(with / pixel_only), 0.95);
}

TEST(Jackknife, AgreesWithTheReportedStddevs) {
  // Over leave-one-view-out folds: the jackknife standard error and the reported stddev per axis,
  // pooled over 4 scenes (60 folds), within a factor 1.5.
  Eigen::Matrix<double, 6, 1> jack2 = Eigen::Matrix<double, 6, 1>::Zero(), sd2 = jack2;
  for (int seed = 1; seed <= 4; ++seed) {
    const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, false, static_cast<std::uint64_t>(seed)));
    const CalibrationResult r = calibrate(s.problem);
    const LeaveOneOut loo = leave_one_out(s.problem, r);
    ASSERT_EQ(loo.folds_solved, r.views_used);
    jack2.head<3>() += loo.jackknife_rotation_deg.cwiseAbs2();
    jack2.tail<3>() += loo.jackknife_translation_m.cwiseAbs2();
    sd2.head<3>() += r.stddev.rotation_deg.cwiseAbs2();
    sd2.tail<3>() += r.stddev.translation_m.cwiseAbs2();
  }
  for (int i = 0; i < 6; ++i) {
    const double ratio = std::sqrt(jack2[i] / sd2[i]);
    EXPECT_GT(ratio, 1 / 1.5) << "axis " << i;
    EXPECT_LT(ratio, 1.5) << "axis " << i;
  }
}

TEST(LinearisedLeaveOneOut, MatchesRefits) {
  // The result's linearised leave-one-view-out prediction against solving without each view.
  const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, false, 7));
  CalibrationOptions opt;
  opt.reuse_model = true_model();
  opt.noise.choose_weighting = false;
  opt.outlier_view_factor = 0;
  const CalibrationResult r = calibrate(s.problem, opt);
  for (std::size_t k = 0; k < s.problem.views.size(); ++k) {
    CalibrationProblem q = s.problem;
    q.views.erase(q.views.begin() + static_cast<std::ptrdiff_t>(k));
    const CalibrationResult rk = calibrate(q, opt);
    const Pose camera_T_mask = (s.problem.views[k].base_T_flange * rk.flange_T_camera).inverse() * rk.base_T_mask;
    double sum = 0;
    for (const auto& p : s.problem.views[k].points) {
      sum += (rk.camera.project(camera_T_mask * s.problem.mask.point_m(p.row, p.col)) - p.px).squaredNorm();
    }
    const double exact = std::sqrt(sum / static_cast<double>(s.problem.views[k].points.size()));
    EXPECT_NEAR(r.refinement.view_loo_rms_px[k], exact, 0.05 * exact + 0.01) << "view " << k;
  }
}

// ---- The camera model chosen from the data ----------------------------------------------------

TEST(ModelChoice, EstimatesThePrincipalPointAndDistortionTheViewsShow) {
  for (int seed = 1; seed <= 3; ++seed) {
    const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, false, static_cast<std::uint64_t>(seed)));
    const CalibrationResult r = calibrate(s.problem);
    EXPECT_TRUE(r.model.chosen.principal_point) << "seed " << seed;
    EXPECT_TRUE(r.model.chosen.k1) << "seed " << seed;
    const IntrinsicChoice& pp = r.model.parameters[static_cast<int>(Intrinsic::kPrincipalPoint)];
    EXPECT_EQ(pp.reason, ChoiceReason::kPredictsBetter);
    EXPECT_GT(pp.loo_rms_other_px, pp.loo_rms_px);
    EXPECT_LT((r.camera.principal_point_px - s.true_camera.principal_point_px).norm(), 5 * r.stddev.principal_point_px->norm());
    bool said = false;
    for (const auto& n : r.notes) said |= n.find("principal point estimated") != std::string::npos;
    EXPECT_TRUE(said);
  }
}

TEST(ModelChoice, StrongBarrelDistortionIsEstimated) {
  // A wide lens with 40 px of barrel distortion at the corners of the mask's image.
  auto o = realistic(Plan::kTiltedViews, 1e-4, 0.01, false, 4);
  o.mask = {MaskType::kDotGrid, 14, 20, 0.02};
  o.lens_k1 = -0.25;
  o.lens_k2 = 0.06;
  o.num_views = 20;
  o.min_visible_fraction = 0.6;
  const SyntheticScene s = make_synthetic_scene(o);
  const CalibrationResult r = calibrate(s.problem);
  EXPECT_TRUE(r.model.chosen.k1);
  EXPECT_NEAR(r.camera.k1, -0.25, 0.02);
}

TEST(ModelChoice, ANominalCameraKeepsTheSimpleModel) {
  // Nothing off nominal: the simplest model in most scenes (the significance rule, model_choice.hpp).
  int simple = 0;
  const int trials = 8;
  for (int seed = 1; seed <= trials; ++seed) {
    SyntheticSceneOptions o;
    o.plan = Plan::kTiltedViews;
    o.mask_pose_taught = false;
    o.seed = static_cast<std::uint64_t>(seed);
    const CalibrationResult r = calibrate(make_synthetic_scene(o).problem);
    simple += r.model.chosen == CameraModelSpec{};
  }
  EXPECT_GE(simple, trials - 2);
}

TEST(ModelChoice, AParameterTheViewsCannotTellApartIsHeldWithTheReason) {
  // Six views translated in a 3 mm box: over so small a part of the image k2 trades against k1.
  SyntheticSceneOptions o;
  o.plan = Plan::kTranslations;
  o.num_views = 6;
  o.translation_range_m = 0.003;
  o.seed = 1;
  const CalibrationResult r = calibrate(make_synthetic_scene(o).problem);
  const IntrinsicChoice& k2 = r.model.parameters[static_cast<int>(Intrinsic::kK2)];
  EXPECT_FALSE(k2.estimated);
  EXPECT_EQ(k2.reason, ChoiceReason::kConfounded) << to_string(k2.reason);
  EXPECT_EQ(k2.confounded_with, "k1");
  EXPECT_GT(k2.stddev, k2.plausible_range / 5);
  bool said = false;
  for (const auto& n : r.notes) said |= n.find("k2 held at its nominal value: these views cannot tell it from k1") != std::string::npos;
  EXPECT_TRUE(said);
}

TEST(ModelChoice, FlagsOverrideTheChoice) {
  const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 1e-4, 0.01, false, 2));
  CalibrationOptions opt;
  opt.intrinsics.principal_point = IntrinsicSetting::kHold;
  opt.intrinsics.aspect = IntrinsicSetting::kEstimate;
  const CalibrationResult r = calibrate(s.problem, opt);
  EXPECT_FALSE(r.model.chosen.principal_point);
  EXPECT_TRUE(r.model.chosen.aspect);
  EXPECT_EQ(r.model.parameters[static_cast<int>(Intrinsic::kPrincipalPoint)].reason, ChoiceReason::kForcedHold);
  EXPECT_EQ(r.model.parameters[static_cast<int>(Intrinsic::kAspect)].reason, ChoiceReason::kForcedEstimate);
  for (const CandidateScore& c : r.model.candidates) {
    EXPECT_FALSE(c.spec.principal_point);
    EXPECT_TRUE(c.spec.aspect);
  }
}

// ---- Refusals ---------------------------------------------------------------------------------

TEST(CalibrateRefuses, WhatItsViewsCannotDetermine) {
  auto o = realistic(Plan::kTiltedViews, 0, 0, false, 1);
  SyntheticScene s = make_synthetic_scene(o);
  CalibrationProblem one = s.problem;
  one.views.resize(1);
  one.base_T_mask = s.true_base_T_mask;  // taught, one view
  try {
    calibrate(one);
    FAIL() << "one view was not refused";
  } catch (const CalibrationError& e) {
    EXPECT_EQ(e.kind(), CalibrationErrorKind::kTooFewViews);
    EXPECT_NE(std::string(e.what()).find("at least 2 usable views"), std::string::npos) << e.what();
  }
  CalibrationProblem two = s.problem;
  two.views.resize(2);
  try {
    calibrate(two);
    FAIL() << "two views of an unknown mask were not refused";
  } catch (const CalibrationError& e) {
    EXPECT_EQ(e.kind(), CalibrationErrorKind::kTooFewViews);
  }
}

TEST(Calibrate, NoEstimatedUnknownHasAZeroStddev) {
  const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTiltedViews, 0, 0, false, 1));
  const CalibrationResult r = calibrate(s.exact);  // exact data: every residual 0
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(r.stddev.rotation_deg[i], 0.0);
    EXPECT_GT(r.stddev.translation_m[i], 0.0);
  }
  EXPECT_GT(r.stddev.focal_length_px, 0.0);
  if (r.stddev.principal_point_px) {
    EXPECT_GT(r.stddev.principal_point_px->minCoeff(), 0.0);
  }
}

// ---- Error budget, weakest direction, verdict --------------------------------------------------

TEST(ErrorBudget, NamesWhatDominates) {
  // Robot pose error large against the pixels: it dominates, and the words say so.
  auto o = realistic(Plan::kTiltedViews, 3e-4, 0.03, false, 3);
  o.pixel_noise_px = 0.1;
  const CalibrationResult robot = calibrate(make_synthetic_scene(o).problem);
  EXPECT_EQ(robot.budget.dominant, ErrorSource::kRobotPoseError);
  EXPECT_GT(robot.budget.robot_share_translation, 0.5);
  ASSERT_FALSE(robot.notes.empty());
  EXPECT_NE(robot.notes.front().find("robot pose error dominates"), std::string::npos) << robot.notes.front();
  // No pose error: detection noise dominates, estimated from neighbouring points near the injected
  // 0.3 px; the smooth misfit is small.
  const SyntheticScene clean = make_synthetic_scene(realistic(Plan::kTiltedViews, 0, 0, false, 3));
  const CalibrationResult pixels = calibrate(clean.problem);
  EXPECT_EQ(pixels.budget.dominant, ErrorSource::kDetectionNoise);
  EXPECT_NEAR(pixels.budget.detection_noise_px, 0.3, 0.03);
  EXPECT_LT(pixels.budget.model_misfit_px, 0.1);
  EXPECT_EQ(pixels.verdict, Verdict::kConsistent);
}

TEST(ErrorBudget, AModelThatDoesNotFitIsMisfit) {
  // Strong distortion held out of the model by the caller: a smooth residual above the detection
  // noise, which second differences still measure near the injected 0.3 px.
  auto o = realistic(Plan::kTiltedViews, 0, 0, false, 6);
  o.lens_k1 = -0.2;
  const SyntheticScene s = make_synthetic_scene(o);
  CalibrationOptions opt;
  opt.intrinsics.k1 = opt.intrinsics.k2 = IntrinsicSetting::kHold;
  const CalibrationResult r = calibrate(s.problem, opt);
  std::printf("misfit %.3f px, detection noise %.3f px, pixel sigma %.3f px\n", r.budget.model_misfit_px,
              r.budget.detection_noise_px, r.budget.pixel_sigma_px);
  EXPECT_GT(r.budget.model_misfit_px, 1.2 * r.budget.detection_noise_px);
  EXPECT_GT(r.budget.model_misfit_px, 0.3);
  // The misfit also makes the views disagree beyond the noise model: then the stddevs are scaled
  // and that verdict comes first; the notes name the misfit either way.
  EXPECT_TRUE(r.verdict == Verdict::kModelMisfit || r.verdict == Verdict::kInconsistentViews) << to_string(r.verdict);
  bool said = false;
  for (const auto& n : r.notes) said |= n.find("spatially smooth") != std::string::npos;
  EXPECT_TRUE(said);
  EXPECT_NEAR(r.budget.detection_noise_px, 0.3, 0.04);
}

TEST(WeakestDirection, IsTheLargestPrincipalAxisOfTheCovariance) {
  const SyntheticScene s = make_synthetic_scene(realistic(Plan::kTranslations, 1e-4, 0.01, false, 2));
  const CalibrationResult r = calibrate(s.problem);
  const WeakestDirection& w = r.weakest;
  EXPECT_NEAR(w.axis_camera.norm(), 1.0, 1e-9);
  EXPECT_GT(w.working_distance_m, 0.35);
  EXPECT_LT(w.working_distance_m, 0.55);
  // No axis of the covariance (rotations at the working distance) has a larger stddev.
  const Eigen::Matrix3d Rt = r.flange_T_camera.linear().transpose();
  const Eigen::MatrixXd& C = r.refinement.covariance;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d a = Eigen::Vector3d::Unit(i);
    EXPECT_LE(std::sqrt(a.dot(Rt * C.block<3, 3>(0, 0) * Rt.transpose() * a)) * w.working_distance_m, w.effect_m * (1 + 1e-9));
    EXPECT_LE(std::sqrt(a.dot(Rt * C.block<3, 3>(3, 3) * Rt.transpose() * a)), w.effect_m * (1 + 1e-9));
  }
  bool said = false;
  for (const auto& n : r.notes) said |= n.find("camera's") != std::string::npos;
  EXPECT_TRUE(said);
}
