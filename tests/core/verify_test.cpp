// Issue 13 item 3: checking a stored calibration on new views (core/verify.hpp). The false alarm
// rate is tested over seeded unchanged cells, the power on a moved camera mount, the statistic's
// distribution by its mean; the comparison of two results with known stddevs by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/core/verify.hpp"
#include "synthetic_cells.hpp"  // verify_cell
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye::core;
using ScenePlan = SyntheticSceneOptions::Plan;

namespace {

// Realistic noise: 0.3 px, flange pose error 0.2 mm / 0.02 deg (undeclared), the principal point
// off its nominal value and a real lens's distortion the solver is not told (the cell
// bench/core/verify_report.cpp reports on).
using handeye::test::verify_cell;

struct Trial {
  PredictionCheck check;
};

// Calibrates on one scene, checks on 4 fresh views of the same cell (another seed), whose true
// flange_T_camera is `knock` * the calibrated cell's.
Trial trial(ScenePlan plan, std::uint64_t seed, const Pose& knock = Pose::Identity()) {
  const SyntheticScene cal = make_synthetic_scene(verify_cell(plan, seed, 15));
  const CalibrationResult r = calibrate(cal.problem);
  SyntheticSceneOptions o = verify_cell(plan, seed + 100000, 4);
  o.flange_T_camera = cal.true_flange_T_camera * knock;
  o.base_T_mask = cal.true_base_T_mask;
  const SyntheticScene check = make_synthetic_scene(o);
  return {check_prediction(stored_model_of(r), cal.problem.mask, check.problem.views)};
}

}  // namespace

TEST(VerifyTest, UnchangedCellHoldsAtTheStatedFalseAlarmRate) {
  for (const ScenePlan plan : {ScenePlan::kTranslations, ScenePlan::kTiltedViews}) {
    int drifted = 0;
    double sum_ratio = 0, sum_mse_ratio = 0;
    // 24 seeds per plan, fewer under HANDEYE_TRIAL_FRACTION (tests/support/trials.hpp): the
    // bounds on the means below are stated at 24 and widen as sqrt(24 / trials).
    const int trials = handeye::test::trials(24, 6);
    const double wide = handeye::test::widening(24, trials);
    for (int s = 1; s <= trials; ++s) {
      const Trial t = trial(plan, static_cast<std::uint64_t>(s));
      EXPECT_EQ(t.check.degrees_of_freedom, 24);
      EXPECT_NEAR(t.check.false_alarm_rate, 1e-3, 1e-12);
      sum_ratio += t.check.statistic / t.check.degrees_of_freedom;
      if (t.check.verdict == CheckVerdict::kDrifted) {
        ++drifted;
        std::printf("seed %d: %s\n", s, t.check.sentence.c_str());
      }
      sum_mse_ratio += std::pow(t.check.rms_px / t.check.expected_rms_px, 2);
    }
    const double mean_ratio = sum_ratio / trials;
    std::printf("plan %d: %d of %d drifted, mean statistic / dof %.3f\n", static_cast<int>(plan), drifted, trials, mean_ratio);
    // At 0.1 % a false alarm in 24 trials has probability 2.4 %; two would be 3e-4 (fewer trials:
    // less).
    EXPECT_LE(drifted, 1);
    // Unchanged, the statistic follows chi-square(24): its mean over 24 trials is 1 +- 0.06 (one
    // sd) in units of dof. Bounded on both sides: a covariance too large (a test without power)
    // fails as surely as one too small.
    EXPECT_GT(mean_ratio, 1 - 0.3 * wide);
    EXPECT_LT(mean_ratio, 1 + 0.35 * wide);
    // The expected RMS is the measured one's expectation: the mean squared ratio is about 1 (one
    // trial alone varies much: the stored result's own error is one draw shared by its views).
    const double mse_ratio = sum_mse_ratio / trials;
    std::printf("mean (rms / expected rms)^2 %.3f\n", mse_ratio);
    EXPECT_GT(mse_ratio, 1 - 0.3 * wide);
    EXPECT_LT(mse_ratio, 1 + 0.4 * wide);
  }
}

TEST(VerifyTest, MovedCameraMountDrifts) {
  // 1.5 mm along the camera's axis and, separately, 0.3 deg about x: each several times the
  // stored stddevs and the flange pose error.
  const Pose shifted = make_pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.0, 0.0015, 0.0));
  const Pose turned = make_pose(rotation_vector_to_matrix(Eigen::Vector3d(0.3 * M_PI / 180.0, 0, 0)), Eigen::Vector3d::Zero());
  // Every seed must drift: 6 per plan, fewer under HANDEYE_TRIAL_FRACTION (tests/support/trials.hpp).
  const int seeds = handeye::test::trials(6, 2);
  for (const ScenePlan plan : {ScenePlan::kTranslations, ScenePlan::kTiltedViews}) {
    for (int s = 1; s <= seeds; ++s) {
      for (const Pose& knock : {shifted, turned}) {
        const Trial t = trial(plan, static_cast<std::uint64_t>(s), knock);
        EXPECT_EQ(t.check.verdict, CheckVerdict::kDrifted) << t.check.sentence;
        EXPECT_GT(t.check.rms_px, t.check.expected_rms_px) << t.check.sentence;
        EXPECT_NE(t.check.sentence.find("drifted: recalibrate"), std::string::npos);
        EXPECT_LT(t.check.p_value, 1e-3);
      }
    }
  }
}

TEST(VerifyTest, RefusesWhatItCannotCheck) {
  const SyntheticScene cal = make_synthetic_scene(verify_cell(ScenePlan::kTranslations, 3, 15));
  const StoredModel m = stored_model_of(calibrate(cal.problem));
  EXPECT_THROW(check_prediction(m, cal.problem.mask, {}), std::invalid_argument);
  std::vector<View> few = {cal.problem.views[0]};
  few[0].points.resize(5);
  try {
    check_prediction(m, cal.problem.mask, few);
    FAIL() << "a view with 5 points was checked";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("view 1 has 5 mask points"), std::string::npos) << e.what();
  }
  StoredModel bad = m;
  bad.covariance.resize(3, 3);
  EXPECT_THROW(check_prediction(bad, cal.problem.mask, {cal.problem.views[0]}), std::invalid_argument);
  EXPECT_THROW(check_prediction(m, cal.problem.mask, {cal.problem.views[0]}, 0.0), std::invalid_argument);
}

TEST(VerifyTest, CheckPlanAvoidsRecordedViewsAndKeepsTheLimits) {
  const SyntheticScene cal = make_synthetic_scene(verify_cell(ScenePlan::kTranslations, 5, 15));
  PlanScene scene;
  scene.start_base_T_flange = cal.problem.views[0].base_T_flange;
  scene.flange_T_camera = cal.true_flange_T_camera;
  scene.base_T_mask = cal.true_base_T_mask;
  scene.camera = cal.problem.camera;
  scene.image_width_px = 1280;
  scene.image_height_px = 1024;
  scene.mask = cal.problem.mask;
  PlanLimits limits;
  limits.workspace_min_m = Eigen::Vector3d(-2, -2, -2);
  limits.workspace_max_m = Eigen::Vector3d(2, 2, 2);
  limits.max_distance_from_start_m = 0.08;
  CheckPlanOptions o;
  o.views = 5;
  o.plan.kind = PlanOptions::Kind::kTilted;
  std::vector<Pose> recorded;
  for (const View& v : cal.problem.views) recorded.push_back(v.base_T_flange);
  const CheckPlan plan = plan_check_views(scene, limits, o, recorded);
  ASSERT_EQ(plan.base_T_flange.size(), 5u);
  for (const Pose& p : plan.base_T_flange) {
    EXPECT_TRUE(check_view_pose(p, scene, limits, o.plan.margin_px).ok());
    for (const Pose& r : recorded) {
      EXPECT_TRUE(translation_error_m(p, r) >= o.min_separation_m || rotation_error_deg(p, r) >= o.min_separation_deg);
    }
  }
  // The start pose itself is a recorded view: it is never chosen.
  recorded = {scene.start_base_T_flange};
  const CheckPlan around_start = plan_check_views(scene, limits, o, recorded);
  for (const Pose& p : around_start.base_T_flange) {
    EXPECT_FALSE(translation_error_m(p, scene.start_base_T_flange) < o.min_separation_m &&
                 rotation_error_deg(p, scene.start_base_T_flange) < o.min_separation_deg);
  }
  // ... and is refused as such, naming the recorded view (each candidate plan starts there).
  int near_recorded = 0;
  for (const PoseCheck& r : around_start.rejected) {
    if (r.refusal != PoseRefusal::kNearARecordedView) continue;
    ++near_recorded;
    EXPECT_NE(r.reason.find("of recorded view 1"), std::string::npos) << r.reason;
  }
  EXPECT_GT(near_recorded, 0);
}

TEST(VerifyTest, ComparisonWithThePreviousResultInSigmas) {
  const Pose prev = make_pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.01, 0.02, 0.1));
  // 4 mm in z with stddevs 1 mm and 1 mm: 4 / sqrt(2) = 2.83 sigma; 0.1 deg about x with 0.03 and
  // 0.04 deg: 0.1 / 0.05 = 2 sigma.
  const Pose cur = make_pose(rotation_vector_to_matrix(Eigen::Vector3d(0.1 * M_PI / 180.0, 0, 0)), Eigen::Vector3d(0.01, 0.02, 0.104));
  const ResultComparison c = compare_results(prev, Eigen::Vector3d(0.03, 0.03, 0.03), Eigen::Vector3d(1e-3, 1e-3, 1e-3), cur,
                                             Eigen::Vector3d(0.04, 0.04, 0.04), Eigen::Vector3d(1e-3, 1e-3, 1e-3));
  EXPECT_NEAR(c.translation_m.z(), 0.004, 1e-12);
  EXPECT_NEAR(c.translation_sigma.z(), 4.0 / std::sqrt(2.0), 1e-9);
  EXPECT_NEAR(c.translation_sigma.x(), 0.0, 1e-9);
  EXPECT_NEAR(c.rotation_deg.x(), 0.1, 1e-9);
  EXPECT_NEAR(c.rotation_sigma.x(), 2.0, 1e-9);
  EXPECT_NEAR(c.max_sigma, 4.0 / std::sqrt(2.0), 1e-9);
  EXPECT_EQ(c.largest, "translation z");
  EXPECT_THROW(compare_results(prev, Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), cur, Eigen::Vector3d::Ones(), Eigen::Vector3d::Ones()),
               std::invalid_argument);
}
