#include "handeye/core/calibrate.hpp"

#include <gtest/gtest.h>

#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "jacobian_check.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye::core;
using Plan = SyntheticSceneOptions::Plan;

namespace {

SyntheticSceneOptions scene_options(Plan plan, double noise, std::uint64_t seed) {
  SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == Plan::kTranslations;
  o.pixel_noise_px = noise;
  o.seed = seed;
  return o;
}

// Squared Mahalanobis-like error per component: (error / stddev)^2 summed over the 6 pose components.
double normalised_error2(const CalibrationResult& r, const Pose& truth) {
  const Eigen::Vector3d w = matrix_to_rotation_vector(r.flange_T_camera.linear() * truth.linear().transpose());
  const Eigen::Vector3d t = r.flange_T_camera.translation() - truth.translation();
  double s = 0;
  for (int i = 0; i < 3; ++i) {
    s += std::pow(w[i] * 180 / M_PI / r.stddev.rotation_deg[i], 2);
    s += std::pow(t[i] / r.stddev.translation_m[i], 2);
  }
  return s;
}

}  // namespace

TEST(Calibrate, ExactDataGivesTheExactAnswer) {
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (double spin : {0.0, 90.0}) {
      auto o = scene_options(plan, 0.0, 11);
      o.camera_spin_deg = spin;
      const SyntheticScene s = make_synthetic_scene(o);
      const CalibrationResult r = calibrate(s.problem);
      const char* name = plan == Plan::kTranslations ? "translations" : "tilted";
      EXPECT_LT(rotation_error_deg(r.linear.flange_T_camera, s.true_flange_T_camera), 1e-7) << name << " spin " << spin;
      EXPECT_LT(translation_error_m(r.linear.flange_T_camera, s.true_flange_T_camera), 1e-9) << name;
      EXPECT_LT(rotation_error_deg(r.flange_T_camera, s.true_flange_T_camera), 1e-7) << name;
      EXPECT_LT(translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 1e-9) << name;
      EXPECT_NEAR(r.camera.focal_length_px, s.true_camera.focal_length_px, 1e-9 * s.true_camera.focal_length_px);
      EXPECT_LT(r.reprojection_rms_px, 1e-9);
      if (plan == Plan::kTiltedViews) {
        EXPECT_TRUE(r.mask_pose_estimated);
        EXPECT_LT(translation_error_m(r.base_T_mask, s.true_base_T_mask), 1e-9);
        EXPECT_EQ(r.linear.method, "per_view_axzb");
      } else {
        EXPECT_EQ(r.linear.method, "virtual_target");
      }
    }
  }
}

TEST(Calibrate, NoisyResultsLieWithinTheirOwnUncertainty) {
  // Over many seeds the normalised squared error of the 6 pose components has mean ~6 (chi^2, 6
  // dof) when the reported standard deviations are right: bounds from both sides. Over 40 seeds
  // (fewer under HANDEYE_TRIAL_FRACTION, tests/support/trials.hpp) the mean / 6 lies in
  // (0.5, 1.6): 3 sampling stddevs of it (sqrt(2 / (6 trials)) = 0.091 at 40) and an allowance
  // for stddevs wrong by a little beyond them; the sampling part grows as 1/sqrt(trials).
  const int trials = handeye::test::trials(40, 10);
  const double sampling = 3 * std::sqrt(2.0 / (6.0 * trials)), at_full = 3 * std::sqrt(2.0 / (6.0 * 40));
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    double sum = 0;
    for (int seed = 1; seed <= trials; ++seed) {
      const SyntheticScene s = make_synthetic_scene(scene_options(plan, 0.5, static_cast<std::uint64_t>(seed)));
      const CalibrationResult r = calibrate(s.problem);
      const double e2 = normalised_error2(r, s.true_flange_T_camera);
      EXPECT_LT(e2, 40.0) << "seed " << seed;  // chi^2(6) beyond 40 has probability ~1e-6
      sum += e2;
      // The residual matches the injected noise: RMS of 2-D errors is sigma sqrt(2).
      EXPECT_NEAR(r.reprojection_rms_px, 0.5 * std::sqrt(2.0), 0.1);
    }
    const double mean = sum / trials;
    EXPECT_GT(mean, 6.0 * (0.5 - (sampling - at_full))) << "stddevs too large";
    EXPECT_LT(mean, 6.0 * (1.6 + (sampling - at_full))) << "stddevs too small";
  }
}

TEST(Calibrate, RefinementImprovesOnTheLinearStage) {
  double lin = 0, ref = 0;
  for (int seed = 1; seed <= 20; ++seed) {
    const SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.5, static_cast<std::uint64_t>(seed)));
    const CalibrationResult r = calibrate(s.problem);
    lin += std::pow(translation_error_m(r.linear.flange_T_camera, s.true_flange_T_camera), 2);
    ref += std::pow(translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 2);
  }
  EXPECT_LT(ref, lin);
}

TEST(Calibrate, RobustLossResistsStrayBlobs) {
  auto o = scene_options(Plan::kTiltedViews, 0.3, 4);
  o.outliers_per_view = 3;
  const SyntheticScene s = make_synthetic_scene(o);
  const CalibrationResult r = calibrate(s.problem);
  auto clean_o = o;
  clean_o.outliers_per_view = 0;
  const CalibrationResult clean = calibrate(make_synthetic_scene(clean_o).problem);
  // Within a few of the clean result's standard deviations.
  EXPECT_LT(translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 5 * clean.stddev.translation_m.norm() + 2e-4);
  EXPECT_LT(rotation_error_deg(r.flange_T_camera, s.true_flange_T_camera), 5 * clean.stddev.rotation_deg.norm() + 0.01);
}

TEST(Calibrate, PrincipalPointAndDistortionWhenAsked) {
  auto o = scene_options(Plan::kTiltedViews, 0.0, 8);
  o.camera.k1 = -0.12;
  o.camera.k2 = 0.03;
  o.camera.principal_point_px = {652.0, 500.0};
  o.num_views = 20;
  SyntheticScene s = make_synthetic_scene(o);
  s.problem.camera.k1 = s.problem.camera.k2 = 0.0;
  s.problem.camera.principal_point_px = {640.0, 512.0};  // the nominal value, off by 12 px
  CalibrationOptions opt;
  opt.intrinsics.principal_point = IntrinsicSetting::kEstimate;
  opt.intrinsics.k1 = opt.intrinsics.k2 = IntrinsicSetting::kEstimate;
  const CalibrationResult r = calibrate(s.problem, opt);
  EXPECT_NEAR(r.camera.k1, -0.12, 1e-6);
  EXPECT_NEAR(r.camera.k2, 0.03, 1e-5);
  EXPECT_LT((r.camera.principal_point_px - Eigen::Vector2d(652.0, 500.0)).norm(), 1e-5);
  EXPECT_LT(r.reprojection_rms_px, 1e-6);
  ASSERT_TRUE(r.stddev.principal_point_px.has_value());
  // Held when asked (the behaviour of the old default): the principal point stays at its value.
  CalibrationOptions hold;
  hold.intrinsics.principal_point = hold.intrinsics.k1 = hold.intrinsics.k2 = IntrinsicSetting::kHold;
  const CalibrationResult fixed = calibrate(s.problem, hold);
  EXPECT_EQ(fixed.camera.principal_point_px, Eigen::Vector2d(640.0, 512.0));
  EXPECT_GT(fixed.reprojection_rms_px, 0.1);
  // By default the model is chosen from the data: these views need the principal point and
  // distortion (issue 11; before, the default held the nominal principal point).
  const CalibrationResult chosen = calibrate(s.problem);
  EXPECT_TRUE(chosen.model.chosen.principal_point);
  EXPECT_TRUE(chosen.model.chosen.k1);
  EXPECT_LT((chosen.camera.principal_point_px - Eigen::Vector2d(652.0, 500.0)).norm(), 1e-4);
  EXPECT_LT(chosen.reprojection_rms_px, 1e-3);
}

TEST(Calibrate, AspectWhenAsked) {
  auto o = scene_options(Plan::kTiltedViews, 0.0, 8);
  o.camera.scale_factor_x = 1.004;  // fx = 1.004 fy
  SyntheticScene s = make_synthetic_scene(o);
  s.problem.camera.scale_factor_x = 1.0;
  CalibrationOptions opt;
  opt.intrinsics.aspect = IntrinsicSetting::kEstimate;
  const CalibrationResult r = calibrate(s.problem, opt);
  EXPECT_NEAR(r.camera.scale_factor_x, 1.004, 1e-8);
  EXPECT_LT(r.reprojection_rms_px, 1e-6);
  ASSERT_TRUE(r.stddev.scale_factor_x.has_value());
}

TEST(Calibrate, FocalLengthHeldFixedWhenAsked) {
  auto o = scene_options(Plan::kTranslations, 0.2, 3);
  SyntheticScene s = make_synthetic_scene(o);
  s.problem.camera.focal_length_px = 1200.0;
  CalibrationOptions opt;
  opt.intrinsics.focal_length = IntrinsicSetting::kHold;
  const CalibrationResult r = calibrate(s.problem, opt);
  EXPECT_DOUBLE_EQ(r.camera.focal_length_px, 1200.0);
  EXPECT_EQ(r.stddev.focal_length_px, 0.0);
}

// ---- Degenerate data: refused with the reason, never a number ----------------------------------

namespace {
CalibrationErrorKind refusal(const CalibrationProblem& p) {
  try {
    calibrate(p);
  } catch (const CalibrationError& e) {
    EXPECT_GT(std::string(e.what()).size(), 20u);
    return e.kind();
  }
  ADD_FAILURE() << "calibration was not refused";
  return CalibrationErrorKind::kInvalidInput;
}
}  // namespace

TEST(CalibrateRefuses, TooFewPoints) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTranslations, 0.1, 1));
  for (auto& v : s.problem.views) v.points.resize(4);
  EXPECT_EQ(refusal(s.problem), CalibrationErrorKind::kTooFewPoints);
}

TEST(CalibrateRefuses, CollinearPoints) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTranslations, 0.1, 1));
  for (auto& v : s.problem.views) {
    std::vector<PointObservation> row;
    for (const auto& p : v.points)
      if (p.row == 3) row.push_back(p);
    v.points = row;
  }
  EXPECT_EQ(refusal(s.problem), CalibrationErrorKind::kCollinearPoints);
}

TEST(CalibrateRefuses, ParallelTranslations) {
  auto o = scene_options(Plan::kTranslations, 0.0, 1);
  SyntheticScene s = make_synthetic_scene(o);
  // Move every view along one direction only.
  const Eigen::Vector3d dir = Eigen::Vector3d(0.3, 0.2, 1.0).normalized();
  CalibrationProblem p = s.exact;
  for (std::size_t k = 0; k < p.views.size(); ++k) {
    Pose base_T_flange = s.true_base_T_flange.front();
    base_T_flange.translation() += dir * 0.01 * static_cast<double>(k);
    const Pose camera_T_mask = (base_T_flange * s.true_flange_T_camera).inverse() * s.true_base_T_mask;
    p.views[k].base_T_flange = base_T_flange;
    p.views[k].points.clear();
    for (int r = 0; r < o.mask.rows; ++r)
      for (int c = 0; c < o.mask.cols; ++c)
        p.views[k].points.push_back({r, c, o.camera.project(camera_T_mask * o.mask.point_m(r, c))});
  }
  EXPECT_EQ(refusal(p), CalibrationErrorKind::kParallelTranslations);
}

TEST(CalibrateRefuses, TranslationsInTheMaskPlane) {
  auto o = scene_options(Plan::kTranslations, 0.0, 1);
  SyntheticScene s = make_synthetic_scene(o);
  CalibrationProblem p = s.exact;
  const Eigen::Vector3d ex = s.true_base_T_mask.linear().col(0), ey = s.true_base_T_mask.linear().col(1);
  for (std::size_t k = 0; k < p.views.size(); ++k) {
    Pose base_T_flange = s.true_base_T_flange.front();
    base_T_flange.translation() += 0.004 * (static_cast<double>(k % 4) * ex + static_cast<double>(k / 4) * ey);
    const Pose camera_T_mask = (base_T_flange * s.true_flange_T_camera).inverse() * s.true_base_T_mask;
    p.views[k].base_T_flange = base_T_flange;
    p.views[k].points.clear();
    for (int r = 0; r < o.mask.rows; ++r)
      for (int c = 0; c < o.mask.cols; ++c)
        p.views[k].points.push_back({r, c, o.camera.project(camera_T_mask * o.mask.point_m(r, c))});
  }
  EXPECT_EQ(refusal(p), CalibrationErrorKind::kPlanarTranslations);
}

TEST(CalibrateRefuses, NoRotationWhileTheMaskPoseIsUnknown) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTranslations, 0.1, 1));
  s.problem.base_T_mask.reset();
  EXPECT_EQ(refusal(s.problem), CalibrationErrorKind::kNoRotation);
}

TEST(CalibrateRefuses, RotationsAboutOneAxisOnly) {
  auto o = scene_options(Plan::kTiltedViews, 0.0, 1);
  SyntheticScene s = make_synthetic_scene(o);
  CalibrationProblem p = s.exact;
  p.base_T_mask.reset();
  // Every view: the start pose turned about the camera's optical axis (base z), nothing else.
  const Pose base_T_camera0 = s.true_base_T_flange.front() * s.true_flange_T_camera;
  for (std::size_t k = 0; k < p.views.size(); ++k) {
    Pose base_T_camera = base_T_camera0;
    base_T_camera.linear() = axis_rotation(Axis::kZ, 0.1 * static_cast<double>(k)) * base_T_camera0.linear();
    const Pose camera_T_mask = base_T_camera.inverse() * s.true_base_T_mask;
    p.views[k].base_T_flange = base_T_camera * s.true_flange_T_camera.inverse();
    p.views[k].points.clear();
    for (int r = 0; r < o.mask.rows; ++r)
      for (int c = 0; c < o.mask.cols; ++c)
        p.views[k].points.push_back({r, c, o.camera.project(camera_T_mask * o.mask.point_m(r, c))});
  }
  EXPECT_EQ(refusal(p), CalibrationErrorKind::kSingleRotationAxis);
}

TEST(CalibrateRefuses, InvalidInputNamesTheField) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTranslations, 0.1, 1));
  CalibrationProblem p = s.problem;
  p.mask.pitch_m = 0;
  try {
    calibrate(p);
    FAIL();
  } catch (const CalibrationError& e) {
    EXPECT_EQ(e.kind(), CalibrationErrorKind::kInvalidInput);
    EXPECT_NE(std::string(e.what()).find("pitch_m"), std::string::npos);
  }
}

TEST(Calibrate, BadViewsAreSkippedWithTheirReason) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.2, 2));
  s.problem.views[3].points.resize(3);
  s.problem.views[5].points.push_back(s.problem.views[5].points.front());  // duplicate label
  s.problem.views[7].points[0].row = 99;
  const CalibrationResult r = calibrate(s.problem);
  ASSERT_EQ(r.views_rejected.size(), 3u);
  EXPECT_EQ(r.views_rejected[0].view, 3);
  EXPECT_NE(r.views_rejected[0].reason.find("too few points"), std::string::npos);
  EXPECT_EQ(r.views_rejected[1].view, 5);
  EXPECT_NE(r.views_rejected[1].reason.find("twice"), std::string::npos);
  EXPECT_EQ(r.views_rejected[2].view, 7);
  EXPECT_NE(r.views_rejected[2].reason.find("outside"), std::string::npos);
  EXPECT_EQ(r.views_used, static_cast<int>(s.problem.views.size()) - 3);
}

TEST(AxZb, ExactPosesGiveExactTransforms) {
  const SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.0, 9));
  std::vector<Pose> A, B;
  for (const Pose& base_T_flange : s.true_base_T_flange) {
    A.push_back(base_T_flange);
    B.push_back(s.true_base_T_mask.inverse() * base_T_flange * s.true_flange_T_camera);
  }
  const auto [X, Z] = solve_ax_zb(A, B);
  EXPECT_LT(rotation_error_deg(X, s.true_flange_T_camera), 1e-9);
  EXPECT_LT(translation_error_m(X, s.true_flange_T_camera), 1e-10);
  EXPECT_LT(translation_error_m(Z, s.true_base_T_mask), 1e-10);
}

TEST(SingleViewPose, RecoversMaskTCameraFromOneTiltedView) {
  const SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.0, 6));
  const SingleViewPose pose = single_view_pose(s.exact.views[2], s.exact.mask, s.exact.camera);
  const Pose truth = s.true_base_T_mask.inverse() * s.true_base_T_flange[2] * s.true_flange_T_camera;
  EXPECT_LT(rotation_error_deg(pose.mask_T_camera, truth), 1e-8);
  EXPECT_LT(translation_error_m(pose.mask_T_camera, truth), 1e-10);
}

// A view that cannot give a pose is refused with a kind (issue 14 item 5), not an empty optional and
// a reason to search: the points of one mask row make one line.
TEST(SingleViewPose, AViewThatCannotGiveAPoseThrowsWithItsKind) {
  const SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.0, 6));
  View one_row = s.exact.views[2];
  std::erase_if(one_row.points, [](const PointObservation& p) { return p.row != 0; });
  ASSERT_GE(one_row.points.size(), 3u);
  try {
    (void)single_view_pose(one_row, s.exact.mask, s.exact.camera);
    ADD_FAILURE() << "a single row of points gave a pose";
  } catch (const CalibrationError& e) {
    EXPECT_EQ(e.kind(), CalibrationErrorKind::kTooFewPoints) << e.what();
    EXPECT_NE(std::string(e.what()).find("too few mask lines ("), std::string::npos) << e.what();
  }
}

TEST(ReprojectionModel, AnalyticJacobianMatchesCentralDifferences) {
  auto o = scene_options(Plan::kTiltedViews, 0.2, 13);
  o.camera.k1 = -0.1;
  o.camera.k2 = 0.02;
  const SyntheticScene s = make_synthetic_scene(o);
  RefineOptions ro;
  ro.intrinsics = {true, true, true, true, true};
  ModelParameters p{s.true_flange_T_camera, s.true_base_T_mask, s.true_camera};
  p.camera.scale_factor_x = 1.003;
  const ReprojectionModel model(s.problem, ro);
  ASSERT_EQ(model.num_parameters(), 18);  // 6 + f + 6 + cx, cy + k1, k2 + S_x
  PoseCorrection delta;
  delta << 2e-3, -1e-3, 3e-3, 1e-3, -2e-3, 5e-4;  // away from 0, where the rotation's Jacobian is not I
  handeye::test::expect_jacobians_match_central_differences(model, 3, p, delta);
}

TEST(Calibrate, FlangePoseNoiseEntersTheStandardDeviations) {
  // Robot pose noise dominates here. Declared or not, it is estimated and weighed: the normalised
  // squared error averages near 6. With the reported poses taken as exact (pose corrections off)
  // and the covariance not scaled to the views' scatter, the standard deviations are far too small
  // (the behaviour before issue 11); the scaling alone makes them honest again.
  // The mean of 60 chi^2(6) draws has a stddev of 0.45; estimated variances add about 10 %.
  double declared = 0, undeclared = 0, exact_poses = 0, scaled = 0;
  const int trials = 60;
  CalibrationOptions opt;
  opt.reuse_model = CameraModelSpec{};  // the nominal camera is exact here: this is about the poses
  for (int seed = 1; seed <= trials; ++seed) {
    auto o = scene_options(Plan::kTranslations, 0.1, static_cast<std::uint64_t>(seed));
    o.flange_translation_noise_m = 5e-5;
    o.flange_rotation_noise_deg = 0.005;
    SyntheticScene s = make_synthetic_scene(o);
    undeclared += normalised_error2(calibrate(s.problem, opt), s.true_flange_T_camera);
    CalibrationOptions pixel_only = opt;
    pixel_only.noise.pose_corrections = false;
    scaled += normalised_error2(calibrate(s.problem, pixel_only), s.true_flange_T_camera);
    pixel_only.noise.scale_to_view_scatter = false;
    exact_poses += normalised_error2(calibrate(s.problem, pixel_only), s.true_flange_T_camera);
    s.problem.flange_pose_sigma = FlangePoseSigma{5e-5, 0.005};
    declared += normalised_error2(calibrate(s.problem, opt), s.true_flange_T_camera);
  }
  EXPECT_GT(declared / trials, 6.0 * 0.75);
  EXPECT_LT(declared / trials, 6.0 * 1.4);
  EXPECT_GT(undeclared / trials, 6.0 * 0.75);
  EXPECT_LT(undeclared / trials, 6.0 * 1.4);
  EXPECT_GT(exact_poses / trials, 6.0 * 3.0);
  EXPECT_GT(scaled / trials, 6.0 * 0.6);
  EXPECT_LT(scaled / trials, 6.0 * 1.6);
}

TEST(Calibrate, AViewWhoseFrameDoesNotBelongToItsPoseIsDropped) {
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTiltedViews, 0.2, 5));
  // View 4's points come from view 9's pose (a frame exposed elsewhere).
  s.problem.views[4].points = s.problem.views[9].points;
  const CalibrationResult r = calibrate(s.problem);
  bool dropped = false;
  for (const auto& v : r.views_rejected) dropped |= v.view == 4 && v.reason.find("outlier view") != std::string::npos;
  EXPECT_TRUE(dropped);
  EXPECT_EQ(r.views_used, static_cast<int>(s.problem.views.size()) - 1);
  EXPECT_NEAR(r.reprojection_rms_px, 0.2 * std::sqrt(2.0), 0.05);
  EXPECT_LT(translation_error_m(r.flange_T_camera, s.true_flange_T_camera), 5 * r.stddev.translation_m.norm());
}

// ---- Leave-one-out stability ------------------------------------------------------------------

TEST(LeaveOneOut, CleanDataIsStableAndTheChangesHaveTheExpectedSize) {
  // Removing one of n comparable views moves each axis by about sigma / sqrt(n - 1): the largest
  // of six axes stays well under 3 sigma, and well above zero.
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    std::vector<double> all;
    for (int seed = 1; seed <= 3; ++seed) {
      const SyntheticScene s = make_synthetic_scene(scene_options(plan, 0.3, static_cast<std::uint64_t>(seed)));
      const CalibrationResult r = calibrate(s.problem);
      const LeaveOneOut loo = leave_one_out(s.problem, r);
      ASSERT_EQ(static_cast<int>(loo.views.size()), r.views_used);
      EXPECT_LT(loo.max_normalised, 3.0) << "seed " << seed << ", worst view " << loo.worst_view;
      for (const auto& v : loo.views) {
        EXPECT_TRUE(v.refused.empty()) << v.refused;
        all.push_back(v.normalised);
      }
    }
    std::sort(all.begin(), all.end());
    const double median = all[all.size() / 2];
    EXPECT_GT(median, 0.05);
    EXPECT_LT(median, 1.5);
  }
}

TEST(LeaveOneOut, ABadFlangePoseIsWeighedAsRobotPoseError) {
  // One flange pose reported 0.25 mm off, the others exact. With the reported poses taken as exact
  // and the pixel noise's covariance (the model before issue 11) the result rests on that view:
  // leaving it out moves the answer by many stddevs. With the pose error estimated, the view's error is weighed
  // as robot pose error: the result stays within its uncertainty of the truth and the worst view
  // of leave-one-out is still the bad one.
  SyntheticScene s = make_synthetic_scene(scene_options(Plan::kTranslations, 0.1, 7));
  const int bad = 3;
  s.problem.views[bad].base_T_flange.translation() += Eigen::Vector3d(0.00025, -0.00015, 0.0);
  CalibrationOptions pixel_only;
  pixel_only.reuse_model = CameraModelSpec{};
  pixel_only.noise.pose_corrections = false;
  pixel_only.noise.scale_to_view_scatter = false;
  const CalibrationResult old = calibrate(s.problem, pixel_only);
  ASSERT_EQ(old.views_used, static_cast<int>(s.problem.views.size())) << "the outlier rule took it already";
  const LeaveOneOut old_loo = leave_one_out(s.problem, old, pixel_only);
  EXPECT_EQ(old_loo.worst_view, bad);
  EXPECT_GT(old_loo.max_normalised, 3.0);

  const CalibrationResult r = calibrate(s.problem);
  ASSERT_EQ(r.views_used, static_cast<int>(s.problem.views.size()));
  EXPECT_GT(r.noise.flange.translation_m, 1e-5);
  const LeaveOneOut loo = leave_one_out(s.problem, r);
  EXPECT_EQ(loo.worst_view, bad);
  EXPECT_LT(loo.max_normalised, 3.0);
  EXPECT_LT(normalised_error2(r, s.true_flange_T_camera), 20.0);  // chi^2(6) beyond 20 has probability 0.3 %
  double largest = 0;
  int largest_view = -1;
  for (std::size_t k = 0; k < r.refinement.pose_corrections.size(); ++k) {
    const double d = r.refinement.pose_corrections[k].tail<3>().norm();
    if (d > largest) {
      largest = d;
      largest_view = static_cast<int>(k);
    }
  }
  EXPECT_EQ(largest_view, bad);
}
