// Next-best-view planning (core/next_view.hpp): the prediction against actual solves, the checks,
// the allowed motions.
#include "handeye/core/next_view.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "synthetic_cells.hpp"  // adaptive_cell, plan_scene
#include "trials.hpp"

using namespace handeye::core;

namespace {

// Realistic noise: pixel noise, flange pose error (declared or not), principal point off its
// nominal, lens distortion the nominal camera does not have (tests/support/synthetic_cells.hpp).
SyntheticSceneOptions realistic(bool taught, std::uint64_t seed, bool declared = true) {
  return handeye::test::adaptive_cell(taught, seed, declared);
}

// The true mounting and mask pose, replaced by the estimate where it matters.
using handeye::test::plan_scene;

Plan fixed_plan(const SyntheticCell& cell, int views) {
  PlanOptions po;
  po.kind = cell.options().mask_pose_taught ? PlanOptions::Kind::kTranslations : PlanOptions::Kind::kTilted;
  po.views = views;
  return plan_views(plan_scene(cell), PlanLimits{}, po);
}

/// The cell's problem after visiting the fixed plan's first n poses.
CalibrationProblem seeded(SyntheticCell& cell, int n) {
  CalibrationProblem p = cell.empty_problem();
  const Plan plan = fixed_plan(cell, n);
  for (const Pose& pose : plan.base_T_flange) p.views.push_back(cell.view_at(pose));
  return p;
}

// The test's own limit check: plain arithmetic, not check_view_pose.
bool inside(const Pose& p, const Pose& start, const PlanLimits& l) {
  const Eigen::Vector3d t = p.translation();
  for (int i = 0; i < 3; ++i) {
    if (t[i] < l.workspace_min_m[i] || t[i] > l.workspace_max_m[i]) return false;
  }
  const Eigen::Matrix3d dR = p.linear().transpose() * start.linear();
  const double angle_deg = std::acos(std::clamp((dR.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI;
  return (t - start.translation()).norm() <= l.max_distance_from_start_m + 1e-12 &&
         angle_deg <= l.max_rotation_from_start_deg + 1e-9;
}

}  // namespace

// The predicted stddevs after a view, against the noise-model stddevs of an actual solve with that
// view taken (new pixel noise and pose error, variances estimated again; the view-scatter scale,
// which the prediction leaves out, is not part of that covariance). Bounded both sides: the
// re-estimated variances move by their sampling error (pixel sigma from ~1500 residuals: a few %;
// the flange sigmas, from 7 views and the declared prior, by tens of %), and the prediction holds
// the camera model and linearisation point fixed. Both solves estimate the principal point and k1
// (the scene has both off nominal): a model holding the principal point at its nominal value
// cannot predict a view that exposes it (a distance change of 0.15 m, say): the re-estimated
// flange translation sigma absorbs the misfit (about twice the truth on these scenes), which is
// the model choice's business, not the prediction's.
TEST(NextView, PredictedStddevsMatchAnActualSolveWithTheChosenView) {
  CalibrationOptions model;
  model.reuse_model = CameraModelSpec{true, true, false, true, false};
  for (const bool taught : {true, false}) {
    for (std::uint64_t seed = 1; seed <= 6; ++seed) {
      SCOPED_TRACE(std::string(taught ? "taught" : "unknown") + " mask, seed " + std::to_string(seed));
      SyntheticCell cell(realistic(taught, seed));
      CalibrationProblem problem = seeded(cell, 6);
      const CalibrationResult before = calibrate(problem, model);
      const NextView next = choose_next_view(problem, before, plan_scene(cell), PlanLimits{}, NextViewOptions{});
      ASSERT_EQ(next.status, NextViewStatus::kChosen) << to_string(next.status);
      EXPECT_LT(next.predicted.criterion, next.now_noise_model.criterion);
      const CalibrationProblem seeds = problem;
      problem.views.push_back(cell.view_at(next.base_T_flange));
      const CalibrationResult after = calibrate(problem, model);
      const PredictedStddev actual = stddev_of(after.refinement.covariance_noise_model.topLeftCorner<6, 6>(), {});
      // The view-scatter ratio the solve finds, against the one foreseen: a jackknife over 7 views
      // has a relative stddev of about 0.6, so within a factor of 4 either way (measured with the
      // mask taught: 5.1-5.2 foreseen, 2.1-7.3 found; before the view, where each seed view
      // carries one translation direction, 2e4-6e4 foreseen and 2e3-4e4 found).
      const double foreseen = CovariancePredictor(seeds, before).expected_scatter(next.base_T_flange).ratio;
      EXPECT_GT(foreseen, after.refinement.view_scatter_ratio / 4);
      EXPECT_LT(foreseen, after.refinement.view_scatter_ratio * 4);
      // predicted carries the expected covariance scale; the noise-model part is what is compared.
      const double unscale = 1.0 / std::sqrt(next.scale_predicted);
      for (int i = 0; i < 3; ++i) {
        const double rr = unscale * next.predicted.rotation_deg[i] / actual.rotation_deg[i];
        const double rt = unscale * next.predicted.translation_m[i] / actual.translation_m[i];
        EXPECT_GT(rr, 0.7) << "rotation axis " << i;
        EXPECT_LT(rr, 1.3) << "rotation axis " << i;
        EXPECT_GT(rt, 0.7) << "translation axis " << i;
        EXPECT_LT(rt, 1.3) << "translation axis " << i;
      }
    }
  }
}

// The chosen view really shrinks the covariance more than the others: the same scene solved with
// the chosen view and with the candidate the chooser ranks worst (both actually taken, the same
// noise draws), over seeds; compared on the noise model's covariance, as the choice is.
TEST(NextView, TheChosenViewShrinksTheActualStddevsMoreThanTheWorstCandidate) {
  int better = 0, trials = 0;
  for (const bool taught : {true, false}) {
    for (std::uint64_t seed = 11; seed <= 16; ++seed) {
      SyntheticCell cell(realistic(taught, seed));
      const CalibrationProblem problem = seeded(cell, 6);
      const CalibrationResult before = calibrate(problem);
      PlanScene scene = plan_scene(cell);
      scene.flange_T_camera = before.flange_T_camera;
      scene.base_T_mask = before.base_T_mask;
      scene.camera = before.camera;
      const CovariancePredictor predictor(problem, before);
      const UncertaintyTarget target;
      Pose worst = scene.start_base_T_flange;
      double worst_criterion = -1;
      for (const Pose& p : view_candidates(scene, CandidateOptions{})) {
        if (!check_view_pose(p, scene, PlanLimits{}, 20.0).ok()) continue;
        const double c = stddev_of(predictor.with_view(p), target).criterion;
        if (c > worst_criterion) {
          worst_criterion = c;
          worst = p;
        }
      }
      const NextView next = choose_next_view(problem, before, plan_scene(cell), PlanLimits{}, NextViewOptions{});
      ASSERT_EQ(next.status, NextViewStatus::kChosen);
      ASSERT_LT(next.predicted.criterion, worst_criterion);
      CalibrationOptions reuse;
      reuse.reuse_model = before.model.chosen;
      // The same noise draws for both: two cells of the same seed.
      SyntheticCell a(realistic(taught, seed)), b(realistic(taught, seed));
      CalibrationProblem pa = seeded(a, 6), pb = seeded(b, 6);
      pa.views.push_back(a.view_at(next.base_T_flange));
      pb.views.push_back(b.view_at(worst));
      auto criterion = [&](const CalibrationProblem& p) {
        return stddev_of(calibrate(p, reuse).refinement.covariance_noise_model.topLeftCorner<6, 6>(), target).criterion;
      };
      const double ca = criterion(pa), cb = criterion(pb);
      better += ca < cb;
      ++trials;
    }
  }
  // Independent trials, each a clear preference in prediction: at most one may go the other way.
  EXPECT_GE(better, trials - 1) << better << " of " << trials;
}

// Nothing that fails the limits ever comes out, however tight they are; the test checks them with
// its own arithmetic.
TEST(NextView, NoChosenPoseBreaksTheLimits) {
  int chosen = 0, refused = 0;
  for (std::uint64_t seed = 21; seed <= 26; ++seed) {
    SyntheticCell cell(realistic(seed % 2 == 0, seed));
    const CalibrationProblem problem = seeded(cell, 6);
    const CalibrationResult before = calibrate(problem);
    const Pose start = cell.start_base_T_flange();
    for (const double box : {0.01, 0.03, 0.2}) {
      for (const double dist : {0.005, 0.03, 0.1}) {
        for (const double rot : {0.5, 8.0, 30.0}) {
          PlanLimits l;
          l.workspace_min_m = start.translation() - Eigen::Vector3d(box, box, box);
          l.workspace_max_m = start.translation() + Eigen::Vector3d(box, box, 0.5 * box);
          l.max_distance_from_start_m = dist;
          l.max_rotation_from_start_deg = rot;
          const NextView next = choose_next_view(problem, before, plan_scene(cell), l, NextViewOptions{});
          EXPECT_EQ(next.rejected > 0, !next.first_rejection.ok());
          refused += next.rejected;
          if (next.status != NextViewStatus::kChosen) continue;
          ++chosen;
          EXPECT_TRUE(inside(next.base_T_flange, start, l)) << "box " << box << " dist " << dist << " rot " << rot;
        }
      }
    }
    PlanLimits none;  // a workspace the start itself is outside of: nothing at all
    none.workspace_min_m = start.translation() + Eigen::Vector3d(0.5, 0.5, 0.5);
    none.workspace_max_m = none.workspace_min_m + Eigen::Vector3d(0.1, 0.1, 0.1);
    const NextView next = choose_next_view(problem, before, plan_scene(cell), none, NextViewOptions{});
    EXPECT_EQ(next.status, NextViewStatus::kNoCandidate);
    EXPECT_EQ(next.rejected, next.candidates);
    EXPECT_EQ(next.first_rejection.refusal, PoseRefusal::kOutsideWorkspace) << next.first_rejection.reason;
  }
  EXPECT_GT(chosen, 0);
  EXPECT_GT(refused, 0);
}

// The hook for arm rotation restrictions: translation only keeps the start orientation; spin only
// turns about the viewing axis alone.
TEST(NextView, CandidatesRespectTheAllowedMotions) {
  SyntheticCell cell(realistic(true, 3));
  const PlanScene scene = plan_scene(cell);
  const Pose start_camera = scene.start_base_T_flange * scene.flange_T_camera;
  CandidateOptions translations;
  translations.allowed = {false, false, false};
  const auto t = view_candidates(scene, translations);
  ASSERT_GE(t.size(), 9u);
  for (const Pose& p : t) EXPECT_LT(rotation_error_deg(p, scene.start_base_T_flange), 1e-9);
  CandidateOptions spins;
  spins.allowed = {false, true, false};
  const auto s = view_candidates(scene, spins);
  ASSERT_GT(s.size(), t.size());
  bool spun = false;
  for (const Pose& p : s) {
    const Pose camera = p * scene.flange_T_camera;
    // The viewing axis keeps its direction; only the spin about it changes.
    EXPECT_LT((camera.linear().col(2) - start_camera.linear().col(2)).norm(), 1e-9);
    spun |= rotation_error_deg(p, scene.start_base_T_flange) > 1.0;
  }
  EXPECT_TRUE(spun);
  const auto all = view_candidates(scene, CandidateOptions{});
  bool tilted = false;
  for (const Pose& p : all) {
    tilted |= ((p * scene.flange_T_camera).linear().col(2) - start_camera.linear().col(2)).norm() > 0.1;
  }
  EXPECT_TRUE(tilted);
}

// Distance changes: in steps of distance_m up to distance_range_m each way (the last limit_margin_m
// inside it), none beyond; without a range, one step.
TEST(NextView, DistanceChangesSpanTheirRange) {
  SyntheticCell cell(realistic(true, 3));
  const PlanScene scene = plan_scene(cell);
  const Pose start_camera = scene.start_base_T_flange * scene.flange_T_camera;
  const auto along_axis = [&](const CandidateOptions& o) {
    std::vector<double> dz;
    for (const Pose& p : view_candidates(scene, o)) {
      if (rotation_error_deg(p, scene.start_base_T_flange) > 1e-9) continue;
      const Eigen::Vector3d d = start_camera.linear().transpose() * ((p * scene.flange_T_camera).translation() - start_camera.translation());
      if (d.head<2>().norm() < 1e-12) dz.push_back(d.z());
    }
    std::sort(dz.begin(), dz.end());
    return dz;
  };
  CandidateOptions o;
  o.allowed = {false, false, false};
  o.distance_m = 0.05;
  const std::vector<double> one = along_axis(o);
  ASSERT_EQ(one.size(), 3u);
  EXPECT_NEAR(one.front(), -0.05, 1e-12);
  EXPECT_NEAR(one.back(), 0.05, 1e-12);
  o.distance_range_m = 0.2;
  const std::vector<double> range = along_axis(o);
  ASSERT_EQ(range.size(), 9u);
  for (std::size_t i = 0; i < range.size(); ++i) EXPECT_NEAR(range[i], -0.2 + 0.05 * static_cast<double>(i), 1e-12);
  // With a margin (choose_next_view's 1 mm from the limit): the ends that far inside, the rest as they were.
  o.limit_margin_m = 0.001;
  const std::vector<double> inside_range = along_axis(o);
  ASSERT_EQ(inside_range.size(), 9u);
  for (std::size_t i = 1; i + 1 < inside_range.size(); ++i) EXPECT_NEAR(inside_range[i], range[i], 1e-12);
  EXPECT_NEAR(inside_range.front(), -0.199, 1e-12);
  EXPECT_NEAR(inside_range.back(), 0.199, 1e-12);
}

// Already at the target: the chooser says so and returns no pose.
TEST(NextView, StopsWhenTheTargetIsMet) {
  SyntheticCell cell(realistic(true, 5));
  const CalibrationProblem problem = seeded(cell, 8);
  const CalibrationResult before = calibrate(problem);
  NextViewOptions loose;
  loose.target = {before.stddev.rotation_deg.maxCoeff() * 3, before.stddev.translation_m.maxCoeff() * 3};
  const NextView met = choose_next_view(problem, before, plan_scene(cell), PlanLimits{}, loose);
  EXPECT_EQ(met.status, NextViewStatus::kTargetMet);
  NextViewOptions greedy;
  greedy.min_relative_gain = 0.9;  // no single view removes 90 % of the largest stddev
  EXPECT_EQ(choose_next_view(problem, before, plan_scene(cell), PlanLimits{}, greedy).status, NextViewStatus::kNoGain);
}

// The criteria on a covariance worked out by hand: stddevs 0.02 deg (rx) and 0.3 mm (tz), the
// others at their targets (0.01 deg, 0.1 mm): ratios 2, 1, 1, 1, 1, 3.
TEST(NextView, CriterionScoresByHand) {
  const UncertaintyTarget t{0.01, 1e-4};
  Eigen::Matrix<double, 6, 1> sd;
  sd << 0.02 * M_PI / 180, 0.01 * M_PI / 180, 0.01 * M_PI / 180, 1e-4, 1e-4, 3e-4;
  const Eigen::Matrix<double, 6, 6> cov = sd.cwiseAbs2().asDiagonal();
  EXPECT_NEAR(criterion_score(cov, t, NextViewCriterion::kLargestRatio), 3.0, 1e-12);
  EXPECT_NEAR(criterion_score(cov, t, NextViewCriterion::kSumOfSquares), 4 + 1 + 1 + 1 + 1 + 9, 1e-9);
  EXPECT_NEAR(criterion_score(cov, t, NextViewCriterion::kLogDeterminant), std::log(4.0 * 9.0), 1e-9);
  const PredictedStddev s = stddev_of(cov, t);
  EXPECT_NEAR(s.rotation_deg[0], 0.02, 1e-12);
  EXPECT_NEAR(s.translation_m[2], 3e-4, 1e-15);
  EXPECT_NEAR(s.criterion, 3.0, 1e-12);
}

// Below min_views the adaptive plan does not end on a target already met: a calibration needs the
// views. At min_views it does.
TEST(NextView, TheAdaptivePlanDoesNotEndBeforeMinViews) {
  SyntheticCell cell(realistic(false, 7));
  const Plan fixed = fixed_plan(cell, 18);
  const CalibrationProblem problem = seeded(cell, 5);
  const CalibrationResult estimate = calibrate(problem);
  AdaptiveOptions o;
  o.min_views = 6;
  o.next.target = {estimate.stddev.rotation_deg.maxCoeff() * 10, estimate.stddev.translation_m.maxCoeff() * 10};  // met
  const AdaptiveStep below = adaptive_step(fixed, 5, problem, &estimate, plan_scene(cell), PlanLimits{}, o);
  EXPECT_EQ(below.kind, AdaptiveStep::Kind::kChosen);
  EXPECT_TRUE(check_view_pose(below.base_T_flange, plan_scene(cell), PlanLimits{}, 0.0).ok());
  o.min_views = 5;
  const AdaptiveStep at = adaptive_step(fixed, 5, problem, &estimate, plan_scene(cell), PlanLimits{}, o);
  EXPECT_EQ(at.kind, AdaptiveStep::Kind::kStop);
  EXPECT_EQ(at.choice.status, NextViewStatus::kTargetMet);
  EXPECT_FALSE(at.budget_used);
  o.views = 5;
  EXPECT_TRUE(adaptive_step(fixed, 5, problem, &estimate, plan_scene(cell), PlanLimits{}, o).budget_used);
  // Before the seeds are in: the fixed plan's pose, whatever the estimate.
  const AdaptiveStep seed = adaptive_step(fixed, 2, problem, &estimate, plan_scene(cell), PlanLimits{}, o);
  EXPECT_EQ(seed.kind, AdaptiveStep::Kind::kSeed);
  EXPECT_LT(translation_error_m(seed.base_T_flange, fixed.base_T_flange[2]), 1e-15);
}

// Issue 16 (about_z): a pose whose view failed is never chosen again (within min_separation_m and
// min_separation_deg of it) and, with repeats refused, no candidate repeats a view already taken,
// on a free arm and on one that may only turn about base z; every choice still passes the limits.
TEST(NextView, AFailedPoseAndTheViewsTakenAreNotChosenAgain) {
  for (const RotationFreedom freedom : {RotationFreedom::kFree, RotationFreedom::kAboutBaseZ}) {
    SCOPED_TRACE(to_string(freedom));
    SyntheticCell cell(realistic(true, 41));
    const CalibrationProblem problem = seeded(cell, 6);
    const CalibrationResult before = calibrate(problem);
    PlanLimits l;
    l.rotation = freedom;
    l.max_distance_from_start_m = 0.2;
    l.max_rotation_from_start_deg = 40;
    NextViewOptions o;
    o.repeats_allowed = false;
    std::vector<Pose> failed;
    for (int round = 0; round < 4; ++round) {
      o.avoid = failed;
      const NextView next = choose_next_view(problem, before, plan_scene(cell), l, o);
      ASSERT_EQ(next.status, NextViewStatus::kChosen) << "round " << round << ": " << next.first_rejection.reason;
      EXPECT_TRUE(inside(next.base_T_flange, cell.start_base_T_flange(), l));
      EXPECT_LT(rotation_freedom_excess_deg(next.base_T_flange.linear(), cell.start_base_T_flange().linear(), freedom), 1e-6);
      for (const Pose& f : failed) {
        EXPECT_FALSE(translation_error_m(next.base_T_flange, f) < o.min_separation_m &&
                     rotation_error_deg(next.base_T_flange, f) < o.min_separation_deg)
            << "round " << round << " chose a failed pose again";
      }
      for (const View& v : problem.views) {
        EXPECT_FALSE(translation_error_m(next.base_T_flange, v.base_T_flange) < o.min_separation_m &&
                     rotation_error_deg(next.base_T_flange, v.base_T_flange) < o.min_separation_deg)
            << "round " << round << " repeats a view taken";
      }
      failed.push_back(next.base_T_flange);
    }
    // With repeats allowed and nothing to avoid, the first round's choice is the same pose again:
    // the avoidance, not chance, moved the later rounds.
    o.avoid.clear();
    const NextView again = choose_next_view(problem, before, plan_scene(cell), l, o);
    ASSERT_EQ(again.status, NextViewStatus::kChosen);
    EXPECT_LT(translation_error_m(again.base_T_flange, failed.front()), 1e-12);
  }
}

// Issue 16 (about_z): the margin covers each dot's edge, the larger origin dot's too. From the
// start pose, with the margin just inside the nearest dot centre, check_view_pose passes; so does
// check_dot_extent for points (no diameters), and it refuses 8 mm dots. With the margin a little
// more than an 8 mm dot's radius further out, 8 mm dots pass and a 24 mm origin dot is refused.
TEST(NextView, TheMarginCoversTheOriginDotsEdge) {
  SyntheticCell cell(realistic(true, 42));
  PlanScene scene = plan_scene(cell);
  const Pose p = cell.start_base_T_flange();
  const Pose camera_T_mask = (p * scene.flange_T_camera).inverse() * scene.base_T_mask;
  // The test's own arithmetic: each dot centre's distance to the nearest image edge, and its depth.
  const auto edge_distance = [&](int r, int c) {
    const Eigen::Vector2d px = scene.camera.project(camera_T_mask * scene.mask.point_m(r, c));
    return std::min({px.x(), px.y(), scene.image_width_px - 1 - px.x(), scene.image_height_px - 1 - px.y()});
  };
  double nearest = INFINITY, farthest_depth = 0;
  for (int r = 0; r < scene.mask.rows; ++r) {
    for (int c = 0; c < scene.mask.cols; ++c) {
      nearest = std::min(nearest, edge_distance(r, c));
      farthest_depth = std::max(farthest_depth, (camera_T_mask * scene.mask.point_m(r, c)).z());
    }
  }
  const double origin = edge_distance(0, 0);
  const double dot_px = scene.camera.focal_length_px * 0.004 / farthest_depth;  // an 8 mm dot's radius, at least
  ASSERT_GT(nearest, 3 * dot_px) << "the start view must leave room for the margins below";
  scene.mask.type = MaskType::kModifiedCircleGrid;
  double margin = nearest - 1.0;
  EXPECT_TRUE(check_view_pose(p, scene, PlanLimits{}, margin).ok());
  EXPECT_TRUE(check_dot_extent(p, scene, margin).ok()) << check_dot_extent(p, scene, margin).reason;  // no diameters: the centres
  scene.mask.dot_diameter_m = 0.008;
  EXPECT_EQ(check_dot_extent(p, scene, margin).refusal, PoseRefusal::kDotOutsideImage);
  // 8 mm dots pass with the margin 1.6 radii further out; a 24 mm origin dot (3 radii) reaches past
  // it when its centre is within 1.4 radii of the nearest one's distance.
  margin = nearest - 1.6 * dot_px;
  ASSERT_LT(origin - 3 * dot_px, margin) << "the origin dot's centre must be near the nearest edge here";
  EXPECT_TRUE(check_dot_extent(p, scene, margin).ok()) << check_dot_extent(p, scene, margin).reason;
  scene.mask.origin_dot_diameter_m = 0.024;
  const PoseCheck dots = check_dot_extent(p, scene, margin);
  EXPECT_EQ(dots.refusal, PoseRefusal::kDotOutsideImage) << dots.reason;
  EXPECT_NE(dots.reason.find("origin dot"), std::string::npos) << dots.reason;
  EXPECT_TRUE(check_view_pose(p, scene, PlanLimits{}, margin).ok());  // the centres alone pass
}

// Issue 16 (handeye-sim, adaptive plan): the detector needs a modified circle grid's origin dot
// distinctly larger than every other dot in the image; the chooser refuses a pose where it would
// not be. Head-on from the start a 13 mm origin dot among 8 mm dots (2.6 x the area) passes; one
// of 9 mm (1.3 x) does not; and the check follows the perspective, not the nominal sizes.
TEST(NextView, TheOriginDotMustImageDistinctlyLarger) {
  SyntheticCell cell(realistic(true, 43));
  PlanScene scene = plan_scene(cell);
  scene.mask.type = MaskType::kModifiedCircleGrid;
  scene.mask.dot_diameter_m = 0.008;
  const Pose p = cell.start_base_T_flange();
  const double margin = 5.0;
  scene.mask.origin_dot_diameter_m = 0.013;
  EXPECT_TRUE(check_dot_extent(p, scene, margin).ok()) << check_dot_extent(p, scene, margin).reason;
  scene.mask.origin_dot_diameter_m = 0.009;
  const PoseCheck small = check_dot_extent(p, scene, margin);
  EXPECT_EQ(small.refusal, PoseRefusal::kOriginDotIndistinct) << small.reason;
  EXPECT_NE(small.reason.find("not distinctly larger"), std::string::npos) << small.reason;
  // An 11.5 mm origin dot (2.07 x the area, just above the 2 x the check needs) passes head-on;
  // tilting the mask plane 35 deg about its y axis through its centre passes when the origin side
  // comes nearer and is refused when it goes farther.
  scene.mask.origin_dot_diameter_m = 0.0115;
  ASSERT_TRUE(check_dot_extent(p, scene, margin).ok()) << check_dot_extent(p, scene, margin).reason;
  const Eigen::Vector3d centre((scene.mask.cols - 1) * scene.mask.pitch_m / 2, (scene.mask.rows - 1) * scene.mask.pitch_m / 2, 0);
  for (const double angle_deg : {35.0, -35.0}) {
    PlanScene turned = scene;
    Pose tilt = Pose::Identity();
    tilt.linear() = axis_rotation(Axis::kY, angle_deg * M_PI / 180);
    tilt.translation() = centre - tilt.linear() * centre;
    turned.base_T_mask = scene.base_T_mask * tilt;
    const Pose camera_T_mask = (p * turned.flange_T_camera).inverse() * turned.base_T_mask;
    const bool origin_far = (camera_T_mask * turned.mask.point_m(0, 0)).z() >
                            (camera_T_mask * turned.mask.point_m(0, turned.mask.cols - 1)).z();
    EXPECT_EQ(check_dot_extent(p, turned, margin).refusal, origin_far ? PoseRefusal::kOriginDotIndistinct : PoseRefusal::kNone) << angle_deg << " deg: " << check_dot_extent(p, turned, margin).reason;
  }
}

// Issue 16 (handeye-sim, a target set): with the mask taught, the final validation solves again
// without each view, and the linear start (the virtual target over the views at the start
// orientation) needs their translations in two directions. Views at the start, 4 cm along the
// camera's +x and -x and 4 cm towards the mask: without the last the rest are parallel, so the
// chooser stays at the start orientation (a turned view would not help the linear start), on six
// seeds, and its view moves off the x line.
TEST(NextView, TheTaughtMasksLinearStartSurvivesAnyViewLeftOut) {
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    SyntheticCell cell(realistic(true, seed));
    const PlanScene scene = plan_scene(cell);
    const Pose start = cell.start_base_T_flange();
    const Eigen::Matrix3d base_R_camera = start.linear() * scene.flange_T_camera.linear();
    CalibrationProblem problem = cell.empty_problem();
    for (const Eigen::Vector3d& d : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.04, 0, 0), Eigen::Vector3d(-0.04, 0, 0),
                                     Eigen::Vector3d(0, 0, 0.04)}) {
      Pose p = start;
      p.translation() += base_R_camera * d;
      problem.views.push_back(cell.view_at(p));
    }
    PlanLimits l;
    l.max_distance_from_start_m = 0.2;
    l.max_rotation_from_start_deg = 40;
    const Plan fixed = fixed_plan(cell, 18);
    const CalibrationResult estimate = calibrate(problem);
    const AdaptiveStep step = adaptive_step(fixed, 4, problem, &estimate, scene, l, AdaptiveOptions{});
    ASSERT_EQ(step.kind, AdaptiveStep::Kind::kChosen);
    EXPECT_LT(rotation_error_deg(step.base_T_flange, start), 1e-6) << "the chosen view turns away";
    // The test's own arithmetic: the chosen view's translation leaves two directions without +z.
    const Eigen::Vector3d dx = base_R_camera.col(0);
    const Eigen::Vector3d chosen = step.base_T_flange.translation() - start.translation();
    EXPECT_GT((chosen - chosen.dot(dx) * dx).norm(), 0.005) << "the chosen view moves only along x";
  }
}

namespace {

// The start moved closer along the viewing axis, by the test's own arithmetic: the camera along its
// viewing axis (eye_in_hand), the mask towards the fixed camera (eye_to_hand).
Eigen::Vector3d closer_direction(const PlanScene& s) {
  if (s.setup == Setup::kEyeToHand) return -s.flange_T_camera.linear().col(2);
  return (s.start_base_T_flange.linear() * s.flange_T_camera.linear()).col(2);
}

// Every mask point imaged at least margin_px inside the image by the true camera and mounts.
bool mask_inside(const SyntheticCell& cell, const Pose& base_T_flange, double margin_px) {
  const SyntheticSceneOptions& o = cell.options();
  const Pose camera_T_mask = o.setup == Setup::kEyeToHand ? Pose(o.flange_T_camera.inverse() * base_T_flange * o.base_T_mask)
                                                           : Pose((base_T_flange * o.flange_T_camera).inverse() * o.base_T_mask);
  for (int r = 0; r < o.mask.rows; ++r) {
    for (int c = 0; c < o.mask.cols; ++c) {
      const Eigen::Vector3d q = camera_T_mask * o.mask.point_m(r, c);
      if (!(q.z() > 0)) return false;
      const Eigen::Vector2d px = cell.true_camera().project(q);
      if (px.x() < margin_px || px.y() < margin_px || px.x() > o.image_width_px - 1 - margin_px ||
          px.y() > o.image_height_px - 1 - margin_px) {
        return false;
      }
    }
  }
  return true;
}

PlanLimits report_limits() {  // bench/core/adaptive_report.cpp's: 0.2 m and 40 deg from the start, a +-2 m box
  PlanLimits l;
  l.workspace_min_m = {-2.0, -2.0, -0.5};
  l.workspace_max_m = {2.0, 2.0, 2.0};
  l.max_distance_from_start_m = 0.2;
  l.max_rotation_from_start_deg = 40.0;
  return l;
}

}  // namespace

// Issue 16 (b): with the mask taught the seeds are the start, the fixed plan's first step, then the
// start and the plan's second step moved closer along the viewing axis by the largest multiple of
// distance_m the checks let pass, at most the limit less 1 mm
// (AdaptiveOptions::SeedDistance::kStartCloser); the fixed plan's seeds with the mask unknown
// or with kPlan. Checked by the test's own arithmetic (limits, the whole mask in the image with the
// true camera and mounts, the direction and size of the move), in both set-ups.
TEST(NextView, TheTaughtMasksSeedsAreMovedCloserAsFarAsTheChecksAllow) {
  for (const handeye::core::Setup setup : {Setup::kEyeInHand, Setup::kEyeToHand}) {
    for (const bool taught : {true, false}) {
      SCOPED_TRACE(std::string(setup == Setup::kEyeToHand ? "eye_to_hand" : "eye_in_hand") + (taught ? ", taught" : ", unknown"));
      SyntheticCell cell(handeye::test::adaptive_cell(taught, 5, true, {}, setup));
      const PlanScene scene = plan_scene(cell);
      const PlanLimits limits = report_limits();
      PlanOptions po;
      po.kind = taught ? PlanOptions::Kind::kTranslations : PlanOptions::Kind::kTilted;
      po.views = 18;
      const Plan fixed = plan_views(scene, limits, po);
      ASSERT_GE(fixed.base_T_flange.size(), 4u);
      const Pose& start = scene.start_base_T_flange;
      const Eigen::Vector3d closer = closer_direction(scene);
      AdaptiveOptions plan_seeds;
      plan_seeds.seed_distance = AdaptiveOptions::SeedDistance::kPlan;
      AdaptiveOptions o;
      o.seed_distance = AdaptiveOptions::SeedDistance::kStartCloser;
      const double step = o.next.candidates.distance_m;
      CalibrationProblem problem = cell.empty_problem();
      for (int k = 0; k < o.seed_views; ++k) {
        const auto K = static_cast<std::size_t>(k);
        const AdaptiveStep s = adaptive_step(fixed, k, problem, nullptr, scene, limits, o);
        ASSERT_EQ(s.kind, AdaptiveStep::Kind::kSeed);
        EXPECT_LT(translation_error_m(adaptive_step(fixed, k, problem, nullptr, scene, limits, plan_seeds).base_T_flange,
                                      fixed.base_T_flange[K]), 1e-15);
        EXPECT_TRUE(inside(s.base_T_flange, start, limits)) << "seed " << k;
        EXPECT_TRUE(mask_inside(cell, s.base_T_flange, o.next.margin_px)) << "seed " << k;
        if (!taught || k < 2) {
          EXPECT_LT(translation_error_m(s.base_T_flange, fixed.base_T_flange[K]), 1e-15) << "seed " << k;
          EXPECT_LT(rotation_error_deg(s.base_T_flange, fixed.base_T_flange[K]), 1e-12) << "seed " << k;
        } else {
          // The start (seed 2), then the plan's second step (seed 3), moved closer.
          const Pose& base = k == 2 ? start : fixed.base_T_flange[K - 1];
          EXPECT_LT(rotation_error_deg(s.base_T_flange, start), 1e-12) << "seed " << k;
          const Eigen::Vector3d d = s.base_T_flange.translation() - base.translation();
          const double along = d.dot(closer);
          EXPECT_LT((d - along * closer).norm(), 1e-12) << "seed " << k << " leaves the viewing axis";
          EXPECT_GE(along, 2 * step - 1e-12) << "seed " << k << " hardly closer";  // 0.16 m and 0.2 m in these cells
          // A multiple of the step, or the limit less 1 mm.
          const double limit = limits.max_distance_from_start_m - 1e-3;
          EXPECT_LE((s.base_T_flange.translation() - start.translation()).norm(), limit + 1e-12) << "seed " << k;
          EXPECT_TRUE(std::abs(along / step - std::round(along / step)) < 1e-9 || std::abs(along - limit) < 1e-12)
              << "seed " << k;
          // The largest: one step more (at most to the limit less 1 mm) is refused, or it is there.
          Pose further = base;
          further.translation() += std::min(along + step, limit) * closer;
          const bool passes = check_view_pose(further, scene, limits, o.next.margin_px).ok() &&
                              check_dot_extent(further, scene, o.next.margin_px).ok();
          EXPECT_TRUE(along > limit - 1e-12 || !passes) << "seed " << k;
        }
        problem.views.push_back(cell.view_at(s.base_T_flange));
      }
      // The linear start works from them, and from any 3 of them (the final validation's
      // leave-one-out solves; the start moved closer twice once failed it without the start).
      const CalibrationResult r = calibrate(problem);
      EXPECT_TRUE(r.refined);
      for (std::size_t out = 0; taught && out < problem.views.size(); ++out) {
        CalibrationProblem three = problem;
        three.views.erase(three.views.begin() + static_cast<std::ptrdiff_t>(out));
        EXPECT_NO_THROW(calibrate(three)) << "without seed " << out;
      }
    }
  }
}

// Issue 16 (b), with the taught mask's seeds at distance (SeedDistance::kStartCloser, not the
// default): 0.01 deg and 0.1 mm in at most 8 views in most seeds with the mask taught at the
// realistic noise, eye_in_hand (bench/core/adaptive_report ADAPTIVE_SEEDS=start: 14 of seeds 1-16;
// the oracle bound for 8 views with these seeds is 0.98 x the target, docs/benchmarks.md), where the fixed plan
// never gets there in 18. Each run stops as the procedure does (the live estimate at the target
// with at least 6 views) or at 12 views. The stopped results are honest: the RMS of error /
// stddev over the six axes and the runs is about 1 (6 x runs values: the RMS has a sampling
// stddev of about 1 / sqrt(12 runs); bounds at 4 of them, widening with fewer runs).
TEST(NextView, TheTaughtMaskReachesTheIssuesTargetInEightViewsInMostSeeds) {
  const int runs = handeye::test::trials(8, 4);
  const UncertaintyTarget target{0.01, 1e-4};
  int within_eight = 0;
  double z2 = 0.0;
  for (int seed = 1; seed <= runs; ++seed) {
    SyntheticCell cell(realistic(true, static_cast<std::uint64_t>(seed)));
    const PlanScene scene = plan_scene(cell);
    const PlanLimits limits = report_limits();
    PlanOptions po;
    po.views = 18;
    const Plan fixed = plan_views(scene, limits, po);
    AdaptiveOptions ao;
    ao.views = 12;
    ao.next.target = target;
    ao.seed_distance = AdaptiveOptions::SeedDistance::kStartCloser;  // not the default: next_view.hpp
    CalibrationProblem problem = cell.empty_problem();
    std::optional<CalibrationResult> live;
    int views = 0;
    for (int k = 0; k < ao.views; ++k) {
      const AdaptiveStep step = adaptive_step(fixed, k, problem, live ? &*live : nullptr, scene, limits, ao);
      if (step.kind == AdaptiveStep::Kind::kStop) break;
      EXPECT_TRUE(inside(step.base_T_flange, scene.start_base_T_flange, limits));
      problem.views.push_back(cell.view_at(step.base_T_flange));
      views = k + 1;
      if (views < 3) continue;
      try {
        live = calibrate(problem);
      } catch (const CalibrationError&) {
        live.reset();
        continue;
      }
      if (views >= ao.min_views && live->stddev.rotation_deg.maxCoeff() <= target.rotation_deg &&
          live->stddev.translation_m.maxCoeff() <= target.translation_m) {
        break;
      }
    }
    ASSERT_TRUE(live.has_value());
    const bool met = live->stddev.rotation_deg.maxCoeff() <= target.rotation_deg &&
                     live->stddev.translation_m.maxCoeff() <= target.translation_m;
    std::printf("seed %d: %s in %d views\n", seed, met ? "target met" : "not met", views);
    within_eight += met && views <= 8;
    const Pose& truth = cell.options().flange_T_camera;
    const Eigen::Vector3d dw = matrix_to_rotation_vector(live->flange_T_camera.linear() * truth.linear().transpose()) * 180 / M_PI;
    const Eigen::Vector3d dt = live->flange_T_camera.translation() - truth.translation();
    for (int i = 0; i < 3; ++i) {
      z2 += std::pow(dw[i] / live->stddev.rotation_deg[i], 2) + std::pow(dt[i] / live->stddev.translation_m[i], 2);
    }
  }
  EXPECT_GE(within_eight, (runs * 5 + 7) / 8) << "at most 8 views in " << within_eight << " of " << runs;
  const double rms = std::sqrt(z2 / (6.0 * runs)), spread = 4.0 / std::sqrt(12.0 * runs);
  EXPECT_GT(rms, 1.0 - spread);
  EXPECT_LT(rms, 1.0 + spread);
}
