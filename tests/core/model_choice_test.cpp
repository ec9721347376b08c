// The camera model choice's significance rule (model_choice.hpp): its false choice rate on a
// camera that is exactly nominal, and that the principal point and k1 are still chosen where the
// camera is realistically off its nominal values.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/model_choice.hpp"
#include "handeye/core/synthetic.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye::core;
using Plan = SyntheticSceneOptions::Plan;

namespace {

// A nominal camera (the principal point and distortion exactly as given), 0.3 px pixel noise only.
SyntheticSceneOptions nominal(Plan plan, int seed) {
  SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == Plan::kTranslations;
  o.pixel_noise_px = 0.3;
  o.seed = static_cast<std::uint64_t>(seed);
  return o;
}

CameraModelSpec with_principal_point() {
  CameraModelSpec s;
  s.principal_point = true;
  return s;
}

// The candidate solved as calibrate() solves it (the model given, not chosen).
SolvedCandidate solve(const CalibrationProblem& problem, const CameraModelSpec& spec) {
  CalibrationOptions opt;
  opt.reuse_model = spec;
  return {spec, calibrate(problem, opt).refinement};
}

double summed(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s;
}

// Binomial slack: three standard deviations of a count of `n` trials at rate `p`.
double slack(int n, double p) { return 3.0 * std::sqrt(n * p * (1.0 - p)); }

}  // namespace

TEST(ModelChoice, DevianceMarginIsTheLikelihoodRatioThresholdLessTheLeaveOneOutPenalty) {
  // Chi-square quantiles from the tables: 1 dof at 5 %: 3.841; 2 dof at 0.1 %: 13.816; 4 dof at 1 %: 13.277.
  EXPECT_NEAR(deviance_margin(1, 0.05), 3.841 - 2.0, 1e-3);
  EXPECT_NEAR(deviance_margin(2, 1e-3), 13.816 - 4.0, 1e-3);
  EXPECT_NEAR(deviance_margin(4, 0.01), 13.277 - 8.0, 1e-3);
  EXPECT_EQ(deviance_margin(0, 0.05), 0.0);
  EXPECT_EQ(deviance_margin(-2, 0.05), 0.0);
  EXPECT_EQ(deviance_margin(2, 0.5), 0.0);  // the quantile (1.39) below the penalty: no margin, not a negative one
  for (double bad : {0.0, 1.0, -0.1, std::nan("")}) {
    try {
      deviance_margin(1, bad);
      ADD_FAILURE() << "accepted significance " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("significance"), std::string::npos) << e.what();
    }
  }
}

TEST(ModelChoice, FalseChoiceRateOnANominalCameraIsTheSignificanceLevel) {
  // On a nominal camera the principal point fits only noise. Its two parameters then lower the
  // left-out views' summed deviance by about chi-square(2) - 4, so the margin at significance a
  // is passed in a fraction a of the scenes (the design; the leave-one-out deviance is an
  // approximation of the likelihood ratio, so "about": within a factor 2 either way, with the
  // binomial sampling slack of the count). At a = 0.1 the rate is large enough to be bounded from
  // below as well. At the default level (0.3 %) the choice itself (margin and one standard
  // error) takes the principal point in about that fraction or fewer.
  const int per_setup = handeye::test::trials(150, 40);
  const double a = 0.1;
  int passed = 0, chosen_default = 0, n = 0;
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (int seed = 1; seed <= per_setup; ++seed) {
      const CalibrationProblem problem = make_synthetic_scene(nominal(plan, seed)).problem;
      const std::vector<SolvedCandidate> solved = {solve(problem, CameraModelSpec{}), solve(problem, with_principal_point())};
      const double gain = summed(solved[0].fit.view_loo_deviance) - summed(solved[1].fit.view_loo_deviance);
      ASSERT_TRUE(std::isfinite(gain)) << "seed " << seed;
      passed += gain > deviance_margin(2, a);
      const CameraModelChoice c = choose_camera_model(solved, IntrinsicSettings{}, problem);
      EXPECT_EQ(c.significance, kModelChoiceSignificance);
      chosen_default += c.chosen.principal_point;
      ++n;
    }
  }
  std::printf("margin at %.2f passed in %d of %d nominal scenes; principal point chosen at %.3f in %d\n", a, passed, n,
              kModelChoiceSignificance, chosen_default);
  EXPECT_GE(passed, n * a / 2 - slack(n, a / 2));
  EXPECT_LE(passed, n * a * 2 + slack(n, a * 2));
  EXPECT_LE(chosen_default, n * kModelChoiceSignificance * 2 + slack(n, kModelChoiceSignificance * 2));
}

TEST(ModelChoice, ANominalCameraKeepsTheFocalLengthOnlyModel) {
  // The whole choice (every candidate, S_x staged) on nominal scenes, both set-ups: the richer
  // models' margins at 0.3 % each; measured on seeds 1..200: 4 of 200 (taught), 1 of 200 (unknown).
  const int per_setup = handeye::test::trials(12, 4);
  int richer = 0, n = 0;
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (int seed = 1; seed <= per_setup; ++seed) {
      const CalibrationResult r = calibrate(make_synthetic_scene(nominal(plan, seed)).problem);
      richer += !(r.model.chosen == CameraModelSpec{});
      ++n;
    }
  }
  EXPECT_LE(richer, 1) << "of " << n;
}

TEST(ModelChoice, APrincipalPointRealisticallyOffIsEstimated) {
  // A realistic camera: the principal point (6, -4) px off its nominal value, k1 = -0.03, with
  // the robot's pose error (0.05 mm, 0.005 deg per axis, declared) or pixel noise only: the
  // principal point and k1 are estimated in every scene, taught and unknown mask, and the
  // principal point lands within 4 of its stddevs of the truth.
  const int per_setup = handeye::test::trials(8, 3);
  for (Plan plan : {Plan::kTranslations, Plan::kTiltedViews}) {
    for (bool pose_error : {false, true}) {
      for (int seed = 1; seed <= per_setup; ++seed) {
        SyntheticSceneOptions o = nominal(plan, seed);
        o.principal_point_offset_px = {6.0, -4.0};
        o.lens_k1 = -0.03;
        if (pose_error) {
          o.flange_translation_noise_m = 5e-5;
          o.flange_rotation_noise_deg = 0.005;
          o.declare_flange_noise = true;
        }
        const SyntheticScene s = make_synthetic_scene(o);
        const CalibrationResult r = calibrate(s.problem);
        const std::string what = std::string(plan == Plan::kTranslations ? "taught" : "unknown") + " mask, pose error " +
                                 (pose_error ? "yes" : "no") + ", seed " + std::to_string(seed);
        ASSERT_TRUE(r.model.chosen.principal_point) << what << ": " << r.model.chosen.describe();
        EXPECT_TRUE(r.model.chosen.k1) << what << ": " << r.model.chosen.describe();
        EXPECT_EQ(r.model.parameters[static_cast<int>(Intrinsic::kPrincipalPoint)].reason, ChoiceReason::kPredictsBetter);
        const Eigen::Vector2d e = r.camera.principal_point_px - s.true_camera.principal_point_px;
        const Eigen::Vector2d sd = *r.stddev.principal_point_px;
        EXPECT_LT(std::abs(e.x()), 4 * sd.x()) << what;
        EXPECT_LT(std::abs(e.y()), 4 * sd.y()) << what;
      }
    }
  }
}
