// The convention detection of `handeyectl import` (import_conventions.hpp) on synthetic scenes:
// every convention it knows is found again from data written in it, with a margin; data that
// cannot tell conventions apart, that contradict what a format states, or that do not belong
// together are refused with the figures.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "handeye/cli/import_conventions.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/io/session.hpp"
#include "import_fixtures.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye;
using namespace handeye::cli::importer;
using Plan = core::SyntheticSceneOptions::Plan;

namespace {

struct SceneData {
  core::SyntheticScene scene;
  std::vector<core::Pose> mask_T_camera;  // from the noisy points, as the import computes them
  std::vector<Eigen::Vector3d> probe;
};

SceneData scene_data(Plan plan, int views, std::uint64_t seed) {
  SceneData d;
  d.scene = core::make_synthetic_scene(fixtures::realistic_options(plan, views, seed));
  for (std::size_t k = 0; k < d.scene.problem.views.size(); ++k) {
    d.mask_T_camera.push_back(fixtures::estimated_camera_T_mask(d.scene, k).inverse());
  }
  const core::MaskSpec& m = d.scene.problem.mask;
  d.probe = {m.point_m(0, 0), m.point_m(0, m.cols - 1), m.point_m(m.rows - 1, 0), m.point_m(m.rows - 1, m.cols - 1),
             0.5 * (m.point_m(0, 0) + m.point_m(m.rows - 1, m.cols - 1))};
  return d;
}

std::vector<RawPose> written_in(const SceneData& d, const Convention& c) {
  std::vector<RawPose> raw;
  for (std::size_t k = 0; k < d.scene.problem.views.size(); ++k) {
    const fixtures::Encoded e = fixtures::encode(d.scene.problem.views[k].base_T_flange, c);
    RawPose p;
    p.translation = e.translation;
    p.rotation = e.rotation;
    p.origin = {"test", "view " + std::to_string(k)};
    raw.push_back(p);
  }
  return raw;
}

bool holds(const RankedReading& r, const Convention& c) {
  return std::find(r.conventions.begin(), r.conventions.end(), c) != r.conventions.end();
}

std::vector<Convention> every_convention() {
  std::vector<Convention> all;
  for (int arity : {3, 4, 9}) {
    for (const Convention& c : candidate_conventions(arity, false)) all.push_back(c);
  }
  return all;
}

}  // namespace

TEST(ImportConventions, ExactDataFitExactlyAndGiveTheTruth) {
  SceneData d = scene_data(Plan::kTiltedViews, 10, 3);
  std::vector<core::Pose> A, B;
  for (std::size_t k = 0; k < d.scene.exact.views.size(); ++k) {
    A.push_back(d.scene.true_base_T_flange[k]);
    B.push_back(core::Pose((A.back() * d.scene.true_flange_T_camera).inverse() * d.scene.true_base_T_mask).inverse());
  }
  const Consistency c = evaluate_consistency(A, B, d.probe);
  EXPECT_LT(c.mask_rms_m, 1e-9);
  EXPECT_LT(c.rotation_rms_deg, 1e-7);
  EXPECT_LT(core::translation_error_m(c.flange_T_camera, d.scene.true_flange_T_camera), 1e-8);
  EXPECT_LT(core::rotation_error_deg(c.flange_T_camera, d.scene.true_flange_T_camera), 1e-7);
  EXPECT_TRUE(c.two_rotation_axes);
}

// Every convention, written with realistic noise, is found again and beats the next distinct
// reading by the margin; what it leaves is what the noise explains: at least the residual of the
// true (noise-free) robot poses against the same camera poses, and at most that plus the robot's
// own error. Under HANDEYE_TRIAL_FRACTION (tests/support/trials.hpp) a part of the conventions,
// spread over the list, each checked in full (the release suite checks every one).
TEST(ImportConventions, EveryConventionIsFoundAgainOnTiltedViews) {
  const SceneData d = scene_data(Plan::kTiltedViews, 12, 7);
  std::vector<core::Pose> true_A(d.scene.true_base_T_flange.begin(), d.scene.true_base_T_flange.end());
  const double floor_m = evaluate_consistency(true_A, d.mask_T_camera, d.probe).mask_rms_m;
  ASSERT_GT(floor_m, 1e-6);  // the camera poses are noisy
  double worst_margin = std::numeric_limits<double>::infinity();
  const std::vector<Convention> all = every_convention();
  const std::vector<Convention> checked = handeye::test::spread(all, handeye::test::trials(static_cast<int>(all.size()), 12));
  for (const Convention& truth : checked) {
    const std::vector<RawPose> raw = written_in(d, truth);
    const int arity = static_cast<int>(raw.front().rotation.size());
    const ConventionDecision dec = detect_convention(raw, d.mask_T_camera, d.probe, candidate_conventions(arity, false), {});
    ASSERT_EQ(dec.verdict, DetectionVerdict::kChosen) << truth.describe() << ": margin " << dec.margin;
    EXPECT_TRUE(holds(dec.best(), truth)) << truth.describe() << " read as " << dec.best().conventions.front().describe();
    EXPECT_GE(dec.margin, 3.0) << truth.describe();
    worst_margin = std::min(worst_margin, dec.margin);
    const double left = dec.best().figures.mask_rms_m;
    EXPECT_GT(left, 0.8 * floor_m) << truth.describe();
    EXPECT_LT(left, 1.5 * floor_m + 3 * 0.05e-3) << truth.describe();
  }
  std::cout << "worst margin over " << checked.size() << " of " << all.size() << " conventions: " << worst_margin << "\n";
}

// With the flange never rotating no rotation convention can be told from another: refused with
// both figures, which are nearly equal. Units and direction still show (the translations span 3-D).
TEST(ImportConventions, PureTranslationsLeaveTheRotationConventionAmbiguous) {
  const SceneData d = scene_data(Plan::kTranslations, 12, 11);
  Convention truth{RotationForm::kQuaternionWxyz};
  truth.length = LengthUnit::kMillimetres;
  truth.direction = PoseDirection::kFlangeTBase;
  const std::vector<RawPose> raw = written_in(d, truth);
  const ConventionDecision dec = detect_convention(raw, d.mask_T_camera, d.probe, candidate_conventions(4, false), {});
  ASSERT_EQ(dec.verdict, DetectionVerdict::kAmbiguous);
  ASSERT_GE(dec.runner_up, 0);
  const double best = dec.best().figures.mask_rms_m, next = dec.ranked[static_cast<std::size_t>(dec.runner_up)].figures.mask_rms_m;
  EXPECT_LT(next / best, 1.2);
  EXPECT_FALSE(dec.best().figures.two_rotation_axes);
  // Given the quaternion order, the rest is decided.
  ConventionConstraints order;
  order.rotation = RotationForm::kQuaternionWxyz;
  const ConventionDecision fixed = detect_convention(raw, d.mask_T_camera, d.probe, candidate_conventions(4, false), order);
  ASSERT_EQ(fixed.verdict, DetectionVerdict::kChosen) << fixed.margin;
  EXPECT_TRUE(holds(fixed.best(), truth));
  EXPECT_GE(fixed.margin, 3.0);
}

TEST(ImportConventions, TwoViewsNeverDecide) {
  SceneData d = scene_data(Plan::kTiltedViews, 2, 5);
  const Convention truth{RotationForm::kQuaternionXyzw};
  const ConventionDecision dec =
      detect_convention(written_in(d, truth), d.mask_T_camera, d.probe, candidate_conventions(4, false), {});
  EXPECT_EQ(dec.verdict, DetectionVerdict::kAmbiguous);
  ASSERT_GE(dec.runner_up, 0);
  EXPECT_TRUE(std::isfinite(dec.ranked[static_cast<std::size_t>(dec.runner_up)].figures.mask_rms_m));
  EXPECT_EQ(dec.best().figures.views, 2);
}

// A format stating base_T_flange for poses that are flange_T_base (or eye-to-hand samples) is
// contradicted by the data, naming the reading that fits.
TEST(ImportConventions, AStatedDirectionTheDataContradictIsReported) {
  const SceneData d = scene_data(Plan::kTiltedViews, 10, 13);
  Convention truth{RotationForm::kQuaternionXyzw};
  truth.direction = PoseDirection::kFlangeTBase;
  ConventionConstraints stated;
  stated.rotation = RotationForm::kQuaternionXyzw;
  stated.length = LengthUnit::kMetres;
  stated.direction = PoseDirection::kBaseTFlange;
  const ConventionDecision dec =
      detect_convention(written_in(d, truth), d.mask_T_camera, d.probe, candidate_conventions(4, false), stated);
  ASSERT_EQ(dec.verdict, DetectionVerdict::kContradicted);
  ASSERT_GE(dec.contradicting, 0);
  EXPECT_TRUE(holds(dec.ranked[static_cast<std::size_t>(dec.contradicting)], truth));
  EXPECT_EQ(dec.best().conventions.front().direction, PoseDirection::kBaseTFlange);
}

// Poses that do not belong to their views (shuffled) fit no convention.
TEST(ImportConventions, ShuffledPosesAreInconsistent) {
  const SceneData d = scene_data(Plan::kTiltedViews, 12, 17);
  std::vector<RawPose> raw = written_in(d, Convention{RotationForm::kRotationVector});
  std::mt19937 rng(4);
  std::shuffle(raw.begin(), raw.end(), rng);
  const ConventionDecision dec = detect_convention(raw, d.mask_T_camera, d.probe, candidate_conventions(3, false), {});
  EXPECT_EQ(dec.verdict, DetectionVerdict::kInconsistent);
  EXPECT_GT(dec.best().figures.mask_rms_m, 0.02);
}

// Conventions that give the same poses on the data are one reading, not an ambiguity: rotations
// about z alone read the same under every Euler order that puts the third number about z.
TEST(ImportConventions, EquivalentReadingsAreMerged) {
  SceneData d = scene_data(Plan::kTiltedViews, 8, 19);
  std::vector<RawPose> raw;
  for (std::size_t k = 0; k < 8; ++k) {
    RawPose p;
    p.translation = Eigen::Vector3d(0.1 * static_cast<double>(k), 0.02, 0.3);
    p.rotation = {0.0, 0.0, 10.0 * static_cast<double>(k)};
    raw.push_back(p);
  }
  const ConventionDecision dec = detect_convention(raw, d.mask_T_camera, d.probe, candidate_conventions(3, false), {});
  std::size_t merged = 0;
  for (const auto& r : dec.ranked) merged = std::max(merged, r.conventions.size());
  EXPECT_GE(merged, 4u);
  EXPECT_LT(dec.ranked.size(), candidate_conventions(3, false).size());
}

TEST(ImportConventions, RawPosesThatAreNoRotationAreRefusedNamingTheirOrigin) {
  RawPose p;
  p.origin = {"poses.json", "R_gripper2base[4]"};
  p.rotation = {1, 0, 0, 0, 1, 0, 0, 0.5, 1};
  try {
    check_raw_pose(p);
    FAIL() << "accepted";
  } catch (const io::InputError& e) {
    EXPECT_EQ(e.file(), "poses.json");
    EXPECT_EQ(e.json_path(), "R_gripper2base[4]");
    EXPECT_NE(std::string(e.what()).find("not a rotation matrix"), std::string::npos) << e.what();
  }
  p.rotation = {0.5, 0.5, 0.5, 0.2};
  EXPECT_THROW(check_raw_pose(p), io::InputError);
  p.rotation = {0.1, 0.2};
  EXPECT_THROW(check_raw_pose(p), io::InputError);
}
