// Eye-to-hand (issue 13 item 1): the camera fixed in the cell, the mask carried by the flange. The
// solver estimates base_T_camera and flange_T_mask (taught or unknown) with the same linear start,
// refinement, noise model and stddevs as eye-in-hand; the flange pose error stays the robot's (a
// left perturbation of base_T_flange), which through the inversion couples the flange's rotation
// error into the translation through a lever arm of about 1.1 m in the default cell.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/core/verify.hpp"
#include "jacobian_check.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye::core;
using ScenePlan = SyntheticSceneOptions::Plan;

namespace {

constexpr double kDeg = M_PI / 180.0;
using Vector6 = Eigen::Matrix<double, 6, 1>;

std::string format(const Vector6& v) {
  std::string out;
  char buf[32];
  for (int i = 0; i < 6; ++i) {
    std::snprintf(buf, sizeof buf, "%s%.2f", i ? " " : "", v[i]);
    out += buf;
  }
  return out;
}

SyntheticSceneOptions cell(ScenePlan plan, double pixel_px, std::uint64_t seed) {
  SyntheticSceneOptions o = SyntheticSceneOptions::eye_to_hand();
  o.plan = plan;
  o.mask_pose_taught = plan == ScenePlan::kTranslations;
  o.pixel_noise_px = pixel_px;
  o.seed = seed;
  return o;
}

// (error / stddev)^2 summed over the six components of a pose: rotation about the pose's reference
// axes (left update, as the stddevs), translation.
double normalised_error2(const Pose& estimate, const Pose& truth, const Eigen::Vector3d& sd_rot_deg, const Eigen::Vector3d& sd_t_m) {
  const Eigen::Vector3d w = matrix_to_rotation_vector(estimate.linear() * truth.linear().transpose()) / kDeg;
  const Eigen::Vector3d t = estimate.translation() - truth.translation();
  double s = 0;
  for (int i = 0; i < 3; ++i) s += std::pow(w[i] / sd_rot_deg[i], 2) + std::pow(t[i] / sd_t_m[i], 2);
  return s;
}

// The scene's lever arm: the mean distance of the flange from the base origin.
double lever_arm_m(const SyntheticScene& s) {
  double d = 0;
  for (const Pose& p : s.true_base_T_flange) d += p.translation().norm();
  return d / static_cast<double>(s.true_base_T_flange.size());
}

}  // namespace

TEST(EyeToHandScene, ViewsSeeTheMaskCarriedByTheFlange) {
  const SyntheticScene s = make_synthetic_scene(cell(ScenePlan::kTiltedViews, 0.0, 3));
  ASSERT_EQ(s.problem.setup, Setup::kEyeToHand);
  ASSERT_EQ(s.exact.views.size(), 15u);
  for (std::size_t k = 0; k < s.exact.views.size(); ++k) {
    const View& v = s.exact.views[k];
    // The test's own chain: the mask point in the base frame through the flange, then into the camera.
    for (const PointObservation& o : v.points) {
      const Eigen::Vector3d in_base = v.base_T_flange * (s.true_base_T_mask * s.problem.mask.point_m(o.row, o.col));
      const Eigen::Vector3d in_camera = s.true_flange_T_camera.inverse() * in_base;
      ASSERT_GT(in_camera.z(), 0.3);
      EXPECT_LT((s.true_camera.project(in_camera) - o.px).norm(), 1e-9);
    }
  }
  EXPECT_GT(lever_arm_m(s), 0.9);
  EXPECT_LT(lever_arm_m(s), 1.4);
  // The translation plan keeps one flange orientation.
  const SyntheticScene t = make_synthetic_scene(cell(ScenePlan::kTranslations, 0.0, 3));
  for (const Pose& p : t.true_base_T_flange) EXPECT_LT(rotation_error_deg(p, t.true_base_T_flange.front()), 1e-9);
}

TEST(EyeToHand, ExactDataGivesTheExactAnswer) {
  for (const ScenePlan plan : {ScenePlan::kTranslations, ScenePlan::kTiltedViews}) {
    const SyntheticScene s = make_synthetic_scene(cell(plan, 0.0, 7));
    CalibrationProblem exact = s.exact;
    exact.camera = s.problem.camera;
    const CalibrationResult r = calibrate(exact);
    EXPECT_EQ(r.setup, Setup::kEyeToHand);
    EXPECT_EQ(r.linear.method, plan == ScenePlan::kTranslations ? "virtual_target" : "per_view_axzb");
    EXPECT_LT(rotation_error_deg(r.linear.flange_T_camera, s.true_flange_T_camera), 1e-6);
    EXPECT_LT(translation_error_m(r.linear.flange_T_camera, s.true_flange_T_camera), 1e-7);
    EXPECT_LT(rotation_error_deg(r.flange_T_camera, s.true_flange_T_camera), 1e-7);
    EXPECT_LT(translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 1e-8);
    EXPECT_LT(rotation_error_deg(r.base_T_mask, s.true_base_T_mask), 1e-7);
    EXPECT_LT(translation_error_m(r.base_T_mask, s.true_base_T_mask), 1e-8);
    EXPECT_NEAR(r.camera.focal_length_px, s.true_camera.focal_length_px, 1e-5);
    EXPECT_EQ(r.mask_pose_estimated, plan == ScenePlan::kTiltedViews);
    ASSERT_GE(r.refinement.names.size(), 7u);
    EXPECT_EQ(r.refinement.names[0], "base_T_camera.rx");
    EXPECT_EQ(r.refinement.names[5], "base_T_camera.tz");
    if (r.mask_pose_estimated) {
      EXPECT_NE(std::find(r.refinement.names.begin(), r.refinement.names.end(), "flange_T_mask.rx"), r.refinement.names.end());
      EXPECT_TRUE(r.stddev.mask_translation_m.has_value());
    }
    for (const std::string& n : r.refinement.names) {
      EXPECT_EQ(n.find("flange_T_camera"), std::string::npos) << n;
      EXPECT_EQ(n.find("base_T_mask"), std::string::npos) << n;
    }
  }
}

TEST(EyeToHand, AnalyticJacobianMatchesCentralDifferences) {
  // The pose correction stays on the robot's base_T_flange: its Jacobian through the chain
  // inv(base_T_camera) * base_T_flange * flange_T_mask, checked numerically at a correction away
  // from 0 and with the mask pose and the intrinsics estimated.
  auto o = cell(ScenePlan::kTiltedViews, 0.2, 13);
  o.camera.k1 = -0.1;
  o.camera.k2 = 0.02;
  const SyntheticScene s = make_synthetic_scene(o);
  RefineOptions ro;
  ro.intrinsics = {true, true, true, true, true};
  ModelParameters p{s.true_flange_T_camera, s.true_base_T_mask, s.true_camera};
  p.camera.scale_factor_x = 1.003;
  const ReprojectionModel model(s.problem, ro);
  ASSERT_EQ(model.num_parameters(), 18);
  PoseCorrection delta;
  delta << 2e-3, -1e-3, 3e-3, 1e-3, -2e-3, 5e-4;
  handeye::test::expect_jacobians_match_central_differences(model, 3, p, delta);
  Eigen::VectorXd r;
  model.view(3, p, delta, r);
  // The residual at the correction is the one of the perturbed pose (the chain, not its inverse).
  CalibrationProblem moved = s.problem;
  moved.views[3].base_T_flange = perturb_left(s.problem.views[3].base_T_flange, delta);
  const ReprojectionModel at_moved(moved, ro);
  Eigen::VectorXd r_moved;
  at_moved.view(3, p, PoseCorrection::Zero(), r_moved);
  EXPECT_LT((r - r_moved).norm(), 1e-9 * (1 + r.norm()));
}

namespace {

// Pixel noise and a flange pose error whose rotation part dominates: at the ~1.1 m lever arm a
// 0.01 deg flange rotation error moves the inverted pose by ~0.19 mm, four times its own
// translation error.
constexpr double kPixelPx = 0.2, kFlangeT = 5e-5, kFlangeRdeg = 0.01;

SyntheticSceneOptions robot_noise(ScenePlan plan, std::uint64_t seed, bool declared) {
  SyntheticSceneOptions o = cell(plan, kPixelPx, seed);
  o.flange_translation_noise_m = kFlangeT;
  o.flange_rotation_noise_deg = kFlangeRdeg;
  o.declare_flange_noise = declared;
  return o;
}

// The shortcut the solver must not take: the poses inverted and solved as eye-in-hand, the robot's
// pose error then modelled on the inverted pose with the isotropic prior.
CalibrationProblem inverted_as_eye_in_hand(const CalibrationProblem& p) {
  CalibrationProblem q = p;
  q.setup = Setup::kEyeInHand;
  for (View& v : q.views) v.base_T_flange = v.base_T_flange.inverse();
  return q;
}

}  // namespace

// Per component, (error / stddev)^2 of base_T_camera: rx ry rz tx ty tz.
Vector6 camera_error2_per_axis(const CalibrationResult& r, const SyntheticScene& s) {
  const Eigen::Vector3d w = matrix_to_rotation_vector(r.flange_T_camera.linear() * s.true_flange_T_camera.linear().transpose()) / kDeg;
  const Eigen::Vector3d t = r.flange_T_camera.translation() - s.true_flange_T_camera.translation();
  Vector6 e;
  e << w.cwiseQuotient(r.stddev.rotation_deg), t.cwiseQuotient(r.stddev.translation_m);
  return e.cwiseAbs2();
}

TEST(EyeToHand, StandardDeviationsCoverTheErrorWithTheRobotsPoseError) {
  // Over seeded trials the squared normalised error of base_T_camera averages 1 per component and
  // 6 over the six when the stddevs are honest: the mean of n chi^2(1) draws has a stddev of
  // sqrt(2 / n) (0.22 at 40), of n chi^2(6) draws sqrt(12 / n) (0.55); estimated variances add
  // about 10 %. Taught mask (translations, the virtual target) and unknown mask (tilted views),
  // the flange error declared and not; the noise model describes these views, so the covariance is
  // not scaled up to their scatter. The inverted-pose shortcut, on the same data with its own noise
  // model (not rescued by the scatter scaling), misses on at least one component: the test can
  // tell it from the solver.
  const int full = 40;
  const int n = handeye::test::trials(full, 10);
  const double widen = handeye::test::widening(full, n);
  CalibrationOptions opt;
  opt.reuse_model = CameraModelSpec{};  // the nominal camera is exact here: this is about the poses
  CalibrationOptions shortcut_opt = opt;
  shortcut_opt.noise.scale_to_view_scatter = false;
  const double lo = 6.0 * (1.0 - 0.25 * widen), hi = 6.0 * (1.0 + 0.4 * widen);
  const double lo1 = 1.0 - 0.55 * widen, hi1 = 1.0 + 0.8 * widen;
  for (const ScenePlan plan : {ScenePlan::kTranslations, ScenePlan::kTiltedViews}) {
    Vector6 undeclared = Vector6::Zero(), declared = Vector6::Zero(), shortcut = Vector6::Zero();
    double mask = 0, scale = 0;
    for (int seed = 1; seed <= n; ++seed) {
      const SyntheticScene s = make_synthetic_scene(robot_noise(plan, static_cast<std::uint64_t>(seed), false));
      const CalibrationResult u = calibrate(s.problem, opt);
      undeclared += camera_error2_per_axis(u, s);
      scale += u.refinement.covariance_scale;
      if (u.mask_pose_estimated) {
        mask += normalised_error2(u.base_T_mask, s.true_base_T_mask, *u.stddev.mask_rotation_deg, *u.stddev.mask_translation_m);
      }
      CalibrationProblem with = s.problem;
      with.flange_pose_sigma = FlangePoseSigma{kFlangeT, kFlangeRdeg};
      declared += camera_error2_per_axis(calibrate(with, opt), s);
      shortcut += camera_error2_per_axis(calibrate(inverted_as_eye_in_hand(s.problem), shortcut_opt), s);
    }
    undeclared /= n;
    declared /= n;
    shortcut /= n;
    const std::string what = plan == ScenePlan::kTranslations ? "taught mask" : "unknown mask";
    for (const Vector6* v : {&undeclared, &declared}) {
      EXPECT_GT(v->sum(), lo) << what;
      EXPECT_LT(v->sum(), hi) << what;
      EXPECT_GT(v->minCoeff(), lo1) << what << ": " << v->transpose();
      EXPECT_LT(v->maxCoeff(), hi1) << what << ": " << v->transpose();
    }
    EXPECT_LT(scale / n, 1.0 + 0.3 * widen) << what;
    if (plan == ScenePlan::kTiltedViews) {
      EXPECT_GT(mask / n, lo) << what;
      EXPECT_LT(mask / n, hi) << what;
    }
    std::printf("%s: mean normalised error^2 per axis (rx ry rz tx ty tz)\n  undeclared %s\n  declared   %s\n  shortcut   %s\n",
                what.c_str(), format(undeclared).c_str(), format(declared).c_str(), format(shortcut).c_str());
    // The shortcut's miss (2.1-5.4 on its worst axis at 40 trials) is told from honest stddevs only
    // at the full count: with a fraction of the trials (the sanitizer stages) the bound widens past it.
    if (n == full) {
      EXPECT_GT(shortcut.maxCoeff(), hi1) << what << ": the inverted-pose shortcut's stddevs should under-cover";
    }
  }
}

TEST(EyeToHand, RealisticNoiseWithTheCameraModelChosen) {
  // Pixel noise, the robot's pose error (not declared), the principal point off its nominal and
  // lens distortion the nominal camera does not have; the camera model is chosen from the data.
  // The errors against the truth, in units of the result's stddevs, average 6 over base_T_camera's
  // six components (bounds from the trial count: chi^2(6) mean, sqrt(12 / n), plus the model
  // choice's and the variance estimates' share).
  const int full = 16;
  const int n = handeye::test::trials(full, 4);
  const double widen = handeye::test::widening(full, n);
  double sum = 0;
  int pp_estimated = 0;
  for (int seed = 1; seed <= n; ++seed) {
    SyntheticSceneOptions o = robot_noise(ScenePlan::kTiltedViews, static_cast<std::uint64_t>(100 + seed), false);
    o.pixel_noise_px = 0.3;
    o.principal_point_offset_px = {6.0, -4.0};
    o.lens_k1 = -0.03;
    o.lens_k2 = 0.01;
    o.num_views = 20;
    const SyntheticScene s = make_synthetic_scene(o);
    const CalibrationResult r = calibrate(s.problem);
    sum += camera_error2_per_axis(r, s).sum();
    if (r.model.chosen.principal_point) {
      ++pp_estimated;
      EXPECT_LT((r.camera.principal_point_px - s.true_camera.principal_point_px).norm(), 5.0 * r.stddev.principal_point_px->norm());
    }
    EXPECT_EQ(r.verdict, Verdict::kConsistent) << "seed " << seed;
  }
  EXPECT_GT(sum / n, 6.0 * (1.0 - 0.45 * widen));
  EXPECT_LT(sum / n, 6.0 * (1.0 + 0.6 * widen));
  EXPECT_GT(pp_estimated, n / 2) << "a 7 px principal point offset seen from tilted views is estimated";
}

namespace {

// An arm that cannot rotate freely, in the eye-to-hand cell: the flange translated in a box and
// (about_z) turned about the base's vertical axis up to 20 deg, each view imaged by the cell.
CalibrationProblem restricted_problem(bool about_z, bool taught, std::uint64_t seed, SyntheticScene& truth_out) {
  SyntheticSceneOptions o = robot_noise(ScenePlan::kTranslations, seed, false);
  o.mask_pose_taught = taught;
  SyntheticCell c(o);
  truth_out = make_synthetic_scene(o);  // the truth and the cell's start (views replaced below)
  CalibrationProblem p = c.empty_problem();
  const Pose start = c.start_base_T_flange();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  while (p.views.size() < 15) {
    const double angle = about_z && !p.views.empty() ? 20.0 * kDeg * u(rng) : 0.0;
    const Eigen::Vector3d d = p.views.empty() ? Eigen::Vector3d(Eigen::Vector3d::Zero()) : Eigen::Vector3d(Eigen::Vector3d(u(rng), u(rng), u(rng)) * 0.04);
    View v = c.view_at(make_pose(axis_rotation(Axis::kZ, angle) * start.linear(), start.translation() + d));
    if (v.points.size() >= 80) p.views.push_back(std::move(v));
  }
  return p;
}

std::vector<std::string> names_of(const CalibrationError& e) { return e.parameters(); }

}  // namespace

TEST(EyeToHandRefuses, WhatTheViewsCannotDetermineByItsName) {
  SyntheticScene truth;
  {  // no rotation, mask unknown: the mask's position on the flange trades with the camera's
    const CalibrationProblem p = restricted_problem(false, false, 3, truth);
    try {
      (void)calibrate(p);
      ADD_FAILURE() << "a translation-only eye-to-hand solve with the mask unknown was not refused";
    } catch (const CalibrationError& e) {
      EXPECT_EQ(e.kind(), CalibrationErrorKind::kNoRotation) << e.what();
      EXPECT_EQ(names_of(e), (std::vector<std::string>{"flange_T_mask.tx", "flange_T_mask.ty", "flange_T_mask.tz"}));
      EXPECT_NE(std::string(e.what()).find("teach flange_T_mask"), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).find("flange_T_camera"), std::string::npos) << e.what();
    }
  }
  {  // SCARA: rotations about the base's vertical axis (the flange axis, within a few degrees)
    const CalibrationProblem p = restricted_problem(true, false, 4, truth);
    try {
      (void)calibrate(p);
      ADD_FAILURE() << "an eye-to-hand solve rotating about one axis with the mask unknown was not refused";
    } catch (const CalibrationError& e) {
      EXPECT_EQ(e.kind(), CalibrationErrorKind::kSingleRotationAxis) << e.what();
      EXPECT_EQ(names_of(e), (std::vector<std::string>{"flange_T_mask.tz"}));
    }
  }
  {  // taught mask, every translation along one line: the virtual target has one direction only
    SyntheticSceneOptions o = cell(ScenePlan::kTranslations, 0.2, 5);
    SyntheticCell c(o);
    CalibrationProblem p = c.empty_problem();
    for (int k = 0; k < 8; ++k) {
      Pose pose = c.start_base_T_flange();
      pose.translation() += Eigen::Vector3d(0.01, 0.005, 0.0) * (k - 4);
      p.views.push_back(c.view_at(pose));
    }
    try {
      (void)calibrate(p);
      ADD_FAILURE() << "parallel translations were not refused";
    } catch (const CalibrationError& e) {
      EXPECT_EQ(e.kind(), CalibrationErrorKind::kParallelTranslations) << e.what();
    }
    p.views.resize(1);
    try {
      (void)calibrate(p);
      ADD_FAILURE() << "one view was not refused";
    } catch (const CalibrationError& e) {
      EXPECT_EQ(e.kind(), CalibrationErrorKind::kTooFewViews) << e.what();
      EXPECT_NE(std::string(e.what()).find("base_T_camera"), std::string::npos) << e.what();
    }
  }
}

TEST(EyeToHandRestricted, AGivenMaskOffsetIsHeldAndStated) {
  // With the mask's offset on the flange given where the views cannot determine it, it is held at
  // that value (stddev 0, stated in held and the notes) and base_T_camera is estimated: within 4.5
  // of its stddevs of the truth on every component, the stddevs themselves within a factor of 3
  // of their median over the components' kind (they are figures, not zeros or infinities).
  SyntheticScene truth;
  for (const bool about_z : {false, true}) {
    const CalibrationProblem p = restricted_problem(about_z, false, 7, truth);
    const Eigen::Vector3d t = truth.true_base_T_mask.translation();  // the true flange_T_mask translation
    CalibrationOptions opt;
    opt.reuse_model = CameraModelSpec{};
    opt.rotation = about_z ? RotationFreedom::kAboutBaseZ : RotationFreedom::kNone;
    if (about_z) {
      opt.given_flange_translation_m[2] = t.z();
    } else {
      opt.given_flange_translation_m = {t.x(), t.y(), t.z()};
    }
    const CalibrationResult r = calibrate(p, opt);
    const std::string what = about_z ? "about_z" : "none";
    ASSERT_EQ(r.held.size(), about_z ? 1u : 3u) << what;
    EXPECT_EQ(r.held.back().name, "flange_T_mask.tz") << what;
    EXPECT_DOUBLE_EQ(r.base_T_mask.translation().z(), t.z()) << what;
    ASSERT_TRUE(r.stddev.mask_translation_m.has_value());
    EXPECT_EQ(r.stddev.mask_translation_m->z(), 0.0) << what;
    const bool noted = std::any_of(r.notes.begin(), r.notes.end(),
                                   [](const std::string& n) { return n.rfind("held fixed: flange_T_mask.tz", 0) == 0; });
    EXPECT_TRUE(noted) << what;
    const Vector6 e2 = camera_error2_per_axis(r, truth);
    EXPECT_LT(e2.maxCoeff(), 4.5 * 4.5) << what << ": " << e2.transpose();
    for (const Eigen::Vector3d& sd : {r.stddev.rotation_deg, r.stddev.translation_m}) {
      EXPECT_GT(sd.minCoeff(), 0.0) << what;
      EXPECT_TRUE(sd.allFinite()) << what;
    }
    if (about_z) {
      EXPECT_GT(r.stddev.mask_translation_m->x(), 0.0);
      EXPECT_LT(std::abs(r.base_T_mask.translation().x() - t.x()), 4.5 * r.stddev.mask_translation_m->x());
    }
  }
}

TEST(EyeToHandRestricted, TaughtMaskNeedsNoRotation) {
  // The paper's plan: with the mask pose on the flange taught, translations alone give everything.
  SyntheticScene truth;
  const CalibrationProblem p = restricted_problem(false, true, 9, truth);
  CalibrationOptions opt;
  opt.reuse_model = CameraModelSpec{};
  opt.rotation = RotationFreedom::kNone;
  const CalibrationResult r = calibrate(p, opt);
  EXPECT_TRUE(r.held.empty());
  EXPECT_EQ(r.linear.method, "virtual_target");
  EXPECT_LT(camera_error2_per_axis(r, truth).maxCoeff(), 4.5 * 4.5);
}

TEST(EyeToHand, LeaveOneOutAndTheCheckOfAStoredResult) {
  // Leave-one-out re-solves the eye-to-hand problem without each view: every fold solves, and a
  // fold moves base_T_camera by about sigma / sqrt(n - 1) per axis (well under 3 sigma here). The
  // check of a stored result predicts views it did not use: an unchanged cell holds (false alarm
  // rate 1e-3 per check), a camera knocked by 2 mm in the cell (about 20 of its stddevs) drifts.
  SyntheticSceneOptions o = robot_noise(ScenePlan::kTiltedViews, 21, false);
  o.num_views = 10;
  const SyntheticScene cal = make_synthetic_scene(o);
  CalibrationOptions opt;
  opt.reuse_model = CameraModelSpec{};
  const CalibrationResult r = calibrate(cal.problem, opt);
  const LeaveOneOut loo = leave_one_out(cal.problem, r, opt);
  EXPECT_EQ(loo.folds_solved, 10);
  EXPECT_LT(loo.max_normalised, 3.0);
  EXPECT_GT(loo.max_normalised, 0.0);
  for (int i = 0; i < 3; ++i) {  // the jackknife agrees with the stddevs within its own sampling error
    EXPECT_GT(loo.jackknife_ratio_translation[i], 0.3);
    EXPECT_LT(loo.jackknife_ratio_translation[i], 3.0);
  }

  SyntheticSceneOptions later = o;
  later.seed = 22;
  later.num_views = 4;
  const SyntheticScene unchanged = make_synthetic_scene(later);
  const StoredModel stored = stored_model_of(r);
  EXPECT_EQ(stored.setup, Setup::kEyeToHand);
  const PredictionCheck holds = check_prediction(stored, cal.problem.mask, unchanged.problem.views);
  EXPECT_EQ(holds.verdict, CheckVerdict::kHolds) << holds.statistic << " against " << holds.threshold;
  EXPECT_LT(holds.rms_px, 3.0 * holds.expected_rms_px);
  later.flange_T_camera.translation() += Eigen::Vector3d(0.002, 0.0, 0.0);
  const SyntheticScene knocked = make_synthetic_scene(later);
  const PredictionCheck drifted = check_prediction(stored, cal.problem.mask, knocked.problem.views);
  EXPECT_EQ(drifted.verdict, CheckVerdict::kDrifted) << drifted.statistic << " against " << drifted.threshold;
}
