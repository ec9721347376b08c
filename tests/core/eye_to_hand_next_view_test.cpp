// Next-best-view planning in eye-to-hand (core/next_view.hpp; issues 13 and 16): the camera fixed
// in the cell, the mask on the flange. The chooser moves the mask in front of the camera; its
// prediction is the solver's noise model with the pose corrections on the real base_T_flange
// (refine.hpp), its poses pass every check, and the plan it makes ends near the truth.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "handeye/core/next_view.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "synthetic_cells.hpp"  // adaptive_cell, plan_scene
#include "trials.hpp"

using namespace handeye::core;

namespace {

// Realistic noise (tests/support/synthetic_cells.hpp): 0.3 px, 5e-5 m / 0.005 deg flange pose
// error declared, principal point (6, -4) px off nominal, k1 = -0.03; the eye-to-hand cell.
SyntheticSceneOptions cell_options(bool taught, std::uint64_t seed) {
  return handeye::test::adaptive_cell(taught, seed, true, {}, Setup::kEyeToHand);
}

using handeye::test::plan_scene;

// The configuration's default distance and rotation limits about the start; the workspace a box
// about the start (the eye-to-hand cell's flange is about 1.1 m from the base origin).
PlanLimits limits_about(const Pose& start) {
  PlanLimits l;
  l.workspace_min_m = start.translation() - Eigen::Vector3d(0.3, 0.3, 0.3);
  l.workspace_max_m = start.translation() + Eigen::Vector3d(0.3, 0.3, 0.3);
  l.max_distance_from_start_m = 0.2;
  l.max_rotation_from_start_deg = 40.0;
  return l;
}

Plan fixed_plan(const SyntheticCell& cell, int views) {
  PlanOptions po;
  po.kind = cell.options().mask_pose_taught ? PlanOptions::Kind::kTranslations : PlanOptions::Kind::kTilted;
  po.views = views;
  return plan_views(plan_scene(cell), limits_about(cell.start_base_T_flange()), po);
}

CalibrationProblem seeded(SyntheticCell& cell, int n) {
  CalibrationProblem p = cell.empty_problem();
  for (const Pose& pose : fixed_plan(cell, n).base_T_flange) p.views.push_back(cell.view_at(pose));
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

// The smallest distance (px) of any mask point to the image border, the mask imaged with the true
// mounts (base_T_camera, flange_T_mask) by the nominal camera, computed here; -1 when a point is
// behind the camera.
double true_image_clearance_px(const SyntheticSceneOptions& o, const Pose& base_T_flange) {
  const Pose camera_T_mask = Pose(o.flange_T_camera.inverse() * base_T_flange * o.base_T_mask);
  double clearance = 1e9;
  for (int r = 0; r < o.mask.rows; ++r) {
    for (int c = 0; c < o.mask.cols; ++c) {
      const Eigen::Vector3d q = camera_T_mask * o.mask.point_m(r, c);
      if (!(q.z() > 0)) return -1;
      const Eigen::Vector2d px = o.camera.project(q);
      clearance = std::min({clearance, px.x(), px.y(), o.image_width_px - 1 - px.x(), o.image_height_px - 1 - px.y()});
    }
  }
  return clearance;
}

}  // namespace

// The chooser moves the mask (the candidates are flange poses, the mask on the flange) and
// predicts the solver's noise-model covariance of base_T_camera after its view: against an actual
// solve with that view taken (new pixel noise and pose error, variances estimated again), within
// 30 % on every axis (the sampling error of the re-estimated sigmas; next_view_test.cpp's
// PredictedStddevsMatchAnActualSolveWithTheChosenView says why).
TEST(EyeToHandNextView, PredictedStddevsMatchAnActualSolveWithTheChosenView) {
  CalibrationOptions model;
  model.reuse_model = CameraModelSpec{true, true, false, true, false};
  const int seeds = handeye::test::trials(4, 2);
  for (const bool taught : {true, false}) {
    for (std::uint64_t seed = 1; seed <= static_cast<std::uint64_t>(seeds); ++seed) {
      SCOPED_TRACE(std::string(taught ? "taught" : "unknown") + " mask, seed " + std::to_string(seed));
      SyntheticCell cell(cell_options(taught, seed));
      CalibrationProblem problem = seeded(cell, 6);
      ASSERT_EQ(problem.views.size(), 6u);
      const CalibrationResult before = calibrate(problem, model);
      ASSERT_EQ(before.setup, Setup::kEyeToHand);
      const Pose start = cell.start_base_T_flange();
      const NextView next = choose_next_view(problem, before, plan_scene(cell), limits_about(start), NextViewOptions{});
      ASSERT_EQ(next.status, NextViewStatus::kChosen) << to_string(next.status) << ": " << next.first_rejection.reason;
      EXPECT_LT(next.predicted.criterion, next.now_noise_model.criterion);
      problem.views.push_back(cell.view_at(next.base_T_flange));
      const CalibrationResult after = calibrate(problem, model);
      const PredictedStddev actual = stddev_of(after.refinement.covariance_noise_model.topLeftCorner<6, 6>(), {});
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

// Every chosen pose passes check_view_pose and the dot extent check with the live estimate, keeps
// the limits by the test's own arithmetic however tight they are, departs from the start
// orientation only as limits.rotation allows, and images the whole mask inside the image and in
// front of the camera with the true mounts (computed here, not by the chooser).
TEST(EyeToHandNextView, EveryChosenPoseKeepsTheLimitsAndShowsTheMask) {
  int chosen = 0, refused = 0;
  const int seeds = handeye::test::trials(4, 2);
  for (int s = 0; s < seeds; ++s) {
    const auto seed = static_cast<std::uint64_t>(21 + s);
    const bool taught = s % 2 == 0;
    SyntheticCell cell(cell_options(taught, seed));
    const CalibrationProblem problem = seeded(cell, 6);
    const CalibrationResult before = calibrate(problem);
    const Pose start = cell.start_base_T_flange();
    PlanScene live = plan_scene(cell);
    live.flange_T_camera = before.flange_T_camera;
    live.base_T_mask = before.base_T_mask;
    live.camera = before.camera;
    std::vector<RotationFreedom> freedoms = {RotationFreedom::kFree};
    if (taught) freedoms = {RotationFreedom::kFree, RotationFreedom::kNone, RotationFreedom::kAboutBaseZ};
    for (const RotationFreedom freedom : freedoms) {
      for (const double dist : {0.01, 0.05, 0.2}) {
        for (const double rot : {0.5, 8.0, 40.0}) {
          PlanLimits l = limits_about(start);
          l.workspace_max_m.z() = start.translation().z() + 0.02;  // a ceiling just above the start
          l.max_distance_from_start_m = dist;
          l.max_rotation_from_start_deg = rot;
          l.rotation = freedom;
          const NextView next = choose_next_view(problem, before, plan_scene(cell), l, NextViewOptions{});
          SCOPED_TRACE("seed " + std::to_string(seed) + ", " + to_string(freedom) + ", dist " + std::to_string(dist) +
                       ", rot " + std::to_string(rot));
          EXPECT_EQ(next.rejected > 0, !next.first_rejection.ok());
          refused += next.rejected;
          if (next.status != NextViewStatus::kChosen) continue;
          ++chosen;
          const Pose& p = next.base_T_flange;
          EXPECT_TRUE(check_view_pose(p, live, l, 20.0).ok()) << check_view_pose(p, live, l, 20.0).reason;
          EXPECT_TRUE(check_dot_extent(p, live, 20.0).ok()) << check_dot_extent(p, live, 20.0).reason;
          EXPECT_TRUE(inside(p, start, l));
          EXPECT_LE(p.translation().z(), start.translation().z() + 0.02 + 1e-12);
          EXPECT_LE(rotation_freedom_excess_deg(p.linear(), start.linear(), freedom), 1e-6);
          // The estimate differs from the truth by far less than the 20 px margin's worth.
          EXPECT_GT(true_image_clearance_px(cell.options(), p), 10.0);
        }
      }
    }
  }
  EXPECT_GT(chosen, 0);
  EXPECT_GT(refused, 0);
}

// The adaptive plan in eye-to-hand: after the 4 seed views of the fixed plan each next view is
// chosen (predicted to shrink the scaled criterion), the reported stddevs of base_T_camera fall
// from the first estimate to the last, and the result's errors against the cell's truth are what
// its stddevs say: the RMS of error / stddev over the six axes and the runs between 0.4 and 1.8
// (1 when honest; 6 x 2 x seeds values) and no axis beyond 5 stddevs.
TEST(EyeToHandNextView, TheAdaptivePlanShrinksTheStddevsAndEndsNearTheTruth) {
  const int seeds = handeye::test::trials(4, 2);
  double z2 = 0;
  int axes = 0;
  for (const bool taught : {true, false}) {
    for (std::uint64_t seed = 41; seed < 41 + static_cast<std::uint64_t>(seeds); ++seed) {
      SCOPED_TRACE(std::string(taught ? "taught" : "unknown") + " mask, seed " + std::to_string(seed));
      SyntheticCell cell(cell_options(taught, seed));
      const PlanScene scene = plan_scene(cell);
      const PlanLimits limits = limits_about(cell.start_base_T_flange());
      const Plan fixed = fixed_plan(cell, 18);
      AdaptiveOptions ao;
      ao.views = 10;
      ao.stop_at_target = false;
      CalibrationProblem problem = cell.empty_problem();
      std::optional<CalibrationResult> live;
      double first_criterion = -1;
      int chosen = 0;
      for (int k = 0; k < ao.views; ++k) {
        const AdaptiveStep step = adaptive_step(fixed, k, problem, live ? &*live : nullptr, scene, limits, ao);
        ASSERT_NE(step.kind, AdaptiveStep::Kind::kStop) << "view " << k + 1 << ": " << to_string(step.choice.status);
        if (step.kind == AdaptiveStep::Kind::kChosen) {
          ++chosen;
          EXPECT_LT(step.choice.score_predicted, step.choice.score_now) << "view " << k + 1;
          PlanScene estimate = scene;  // the chooser checks on the live estimate (the truth: the test above)
          estimate.flange_T_camera = live->flange_T_camera;
          estimate.base_T_mask = live->base_T_mask;
          estimate.camera = live->camera;
          const PoseCheck c = check_view_pose(step.base_T_flange, estimate, limits, 20.0);
          EXPECT_TRUE(c.ok()) << c.reason;
        }
        problem.views.push_back(cell.view_at(step.base_T_flange));
        if (k + 1 < 3) continue;
        try {
          live = calibrate(problem);
        } catch (const CalibrationError&) {
          live.reset();
          continue;
        }
        const double c = std::max(live->stddev.rotation_deg.maxCoeff() / 0.01, live->stddev.translation_m.maxCoeff() / 1e-4);
        if (first_criterion < 0 && k + 1 >= ao.seed_views) first_criterion = c;
      }
      EXPECT_EQ(chosen, ao.views - ao.seed_views);
      ASSERT_TRUE(live.has_value());
      const double last = std::max(live->stddev.rotation_deg.maxCoeff() / 0.01, live->stddev.translation_m.maxCoeff() / 1e-4);
      EXPECT_LT(last, 0.7 * first_criterion);
      const Pose& truth = cell.options().flange_T_camera;  // base_T_camera
      const Eigen::Vector3d dw = matrix_to_rotation_vector(live->flange_T_camera.linear() * truth.linear().transpose()) * 180 / M_PI;
      const Eigen::Vector3d dt = live->flange_T_camera.translation() - truth.translation();
      for (int i = 0; i < 3; ++i) {
        const double zr = dw[i] / live->stddev.rotation_deg[i], zt = dt[i] / live->stddev.translation_m[i];
        EXPECT_LT(std::abs(zr), 5.0) << "rotation axis " << i;
        EXPECT_LT(std::abs(zt), 5.0) << "translation axis " << i;
        z2 += zr * zr + zt * zt;
        axes += 2;
      }
    }
  }
  const double rms = std::sqrt(z2 / axes);
  EXPECT_GT(rms, 0.4);
  EXPECT_LT(rms, 1.8);
}

// With the mask taught the linear start is the virtual target over the largest set of views at
// one flange orientation: a chosen view must never make another orientation's set as large as the
// start's (with one start view left out, as the final validation does, the other set would be
// taken: repeats of one chosen pose made a set of views all at one position, and the eye_to_hand
// system run was refused). An arm that turns about base z only (4 turned orientations among the
// candidates), the start orientation's candidates all refused as failed poses: with 3 views at
// each turned orientation beside the start's 4, every candidate left would crowd the start's set
// and none is chosen; with 2 at each, a turned one is chosen, and the problem with it solves with
// any one view left out.
TEST(EyeToHandNextView, AChosenViewNeverCrowdsTheStartOrientation) {
  const int seeds = handeye::test::trials(2, 1);
  for (std::uint64_t seed = 51; seed < 51 + static_cast<std::uint64_t>(seeds); ++seed) {
    for (const int copies : {3, 2}) {
      SCOPED_TRACE("seed " + std::to_string(seed) + ", " + std::to_string(copies) + " views at each turned orientation");
      SyntheticCell cell(cell_options(true, seed));
      CalibrationProblem problem = seeded(cell, 4);  // start, +x, +y, +z: 4 views at the start orientation
      const Pose start = cell.start_base_T_flange();
      PlanLimits limits = limits_about(start);
      limits.rotation = RotationFreedom::kAboutBaseZ;
      const PlanScene scene = plan_scene(cell);
      CandidateOptions co;
      co.allowed = allowed_motions(RotationFreedom::kAboutBaseZ);
      co.distance_range_m = limits.max_distance_from_start_m;  // as choose_next_view sets it
      NextViewOptions o;
      o.candidates.allowed = co.allowed;
      o.min_relative_gain = -INFINITY;  // a choice whatever it gains
      std::vector<Pose> turned;  // one pose per turned orientation
      for (const Pose& p : view_candidates(scene, co)) {
        if (rotation_error_deg(p, start) < 0.05) {
          o.avoid.push_back(p);
          continue;
        }
        const bool known = std::any_of(turned.begin(), turned.end(), [&](const Pose& q) { return rotation_error_deg(p, q) < 0.05; });
        if (!known && check_view_pose(p, scene, limits, 20.0).ok()) turned.push_back(p);
      }
      ASSERT_EQ(turned.size(), 4u);
      for (const Pose& q : turned) {
        for (int k = 0; k < copies; ++k) problem.views.push_back(cell.view_at(q));
      }
      const CalibrationResult before = calibrate(problem);
      ASSERT_FALSE(before.mask_pose_estimated);
      const NextView next = choose_next_view(problem, before, scene, limits, o);
      if (copies == 3) {
        EXPECT_EQ(next.status, NextViewStatus::kNoCandidate) << to_string(next.status);
        EXPECT_EQ(next.rejected, next.candidates);
        continue;
      }
      ASSERT_EQ(next.status, NextViewStatus::kChosen) << to_string(next.status) << ": " << next.first_rejection.reason;
      EXPECT_GT(rotation_error_deg(next.base_T_flange, start), 1.0);  // the start's candidates are refused
      problem.views.push_back(cell.view_at(next.base_T_flange));
      for (std::size_t out = 0; out < problem.views.size(); ++out) {
        CalibrationProblem less = problem;
        less.views.erase(less.views.begin() + static_cast<std::ptrdiff_t>(out));
        EXPECT_NO_THROW(calibrate(less)) << "without view " << out;
      }
    }
  }
}
