#include "handeye/core/plan.hpp"

#include <gtest/gtest.h>

#include <limits>
#include <random>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "synthetic_cells.hpp"  // plan_scene

using namespace handeye::core;

namespace {

PlanScene scene_from(const SyntheticSceneOptions& o) {
  // Start: camera 0.45 m above the mask centre, looking at it.
  const Eigen::Vector3d centre = o.base_T_mask * Eigen::Vector3d(0.09, 0.09, 0);
  const Pose base_T_camera = make_pose(o.base_T_mask.linear(), centre - 0.45 * o.base_T_mask.linear().col(2));
  return handeye::test::plan_scene(o, base_T_camera * o.flange_T_camera.inverse());
}

// The test's own visibility and limit check: plain pinhole arithmetic, not the planner's code.
bool independently_safe(const Pose& base_T_flange, const PlanScene& s, const PlanLimits& l, double margin,
                        std::string& why) {
  const Eigen::Vector3d t = base_T_flange.translation();
  for (int i = 0; i < 3; ++i) {
    if (t[i] < l.workspace_min_m[i] - 1e-12 || t[i] > l.workspace_max_m[i] + 1e-12) {
      why = "outside box";
      return false;
    }
  }
  if ((t - s.start_base_T_flange.translation()).norm() > l.max_distance_from_start_m + 1e-12) {
    why = "too far";
    return false;
  }
  const Eigen::Matrix3d dR = base_T_flange.linear().transpose() * s.start_base_T_flange.linear();
  const double angle = std::acos(std::clamp((dR.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI;
  if (angle > l.max_rotation_from_start_deg + 1e-9) {
    why = "too much rotation";
    return false;
  }
  const Eigen::Matrix4d cam_T_mask = (base_T_flange.matrix() * s.flange_T_camera.matrix()).inverse() * s.base_T_mask.matrix();
  for (int r = 0; r < s.mask.rows; ++r) {
    for (int c = 0; c < s.mask.cols; ++c) {
      const Eigen::Vector4d p = cam_T_mask * Eigen::Vector4d(c * s.mask.pitch_m, r * s.mask.pitch_m, 0, 1);
      if (p.z() <= 0) {
        why = "behind";
        return false;
      }
      const double u = s.camera.focal_length_px * p.x() / p.z() + s.camera.principal_point_px.x();
      const double v = s.camera.focal_length_px * p.y() / p.z() + s.camera.principal_point_px.y();
      if (u < margin || v < margin || u > s.image_width_px - 1 - margin || v > s.image_height_px - 1 - margin) {
        why = "mask point outside the image";
        return false;
      }
    }
  }
  return true;
}

}  // namespace

TEST(Plan, EveryPlannedPoseIsInsideTheLimitsAndSeesTheWholeMask) {
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> u(-1, 1);
  int planned = 0, rejected = 0;
  for (int trial = 0; trial < 300; ++trial) {
    SyntheticSceneOptions o;
    o.flange_T_camera = make_pose(euler_to_matrix(Eigen::Vector3d(u(rng) * 3, u(rng) * 0.2, u(rng) * 0.2), kIntrinsicZYX),
                                  Eigen::Vector3d(u(rng), u(rng), 1 + u(rng)) * 0.06);
    PlanScene s = scene_from(o);
    PlanLimits l;
    const Eigen::Vector3d st = s.start_base_T_flange.translation();
    // Random boxes, sometimes cutting through the plan.
    l.workspace_min_m = st - Eigen::Vector3d(0.02 + 0.05 * (1 + u(rng)), 0.02 + 0.05 * (1 + u(rng)), 0.02 + 0.05 * (1 + u(rng)));
    l.workspace_max_m = st + Eigen::Vector3d(0.02 + 0.05 * (1 + u(rng)), 0.02 + 0.05 * (1 + u(rng)), 0.02 + 0.05 * (1 + u(rng)));
    l.max_distance_from_start_m = 0.03 + 0.05 * (1 + u(rng));
    l.max_rotation_from_start_deg = 15 + 10 * (1 + u(rng));
    PlanOptions opt;
    opt.kind = trial % 2 ? PlanOptions::Kind::kTilted : PlanOptions::Kind::kTranslations;
    opt.translation_m = 0.03 + 0.02 * (1 + u(rng));
    opt.tilt_deg = 10 + 10 * (1 + u(rng));
    opt.views = 15;
    const Plan plan = plan_views(s, l, opt);
    for (const Pose& p : plan.base_T_flange) {
      std::string why;
      ASSERT_TRUE(independently_safe(p, s, l, opt.margin_px, why)) << "trial " << trial << ": " << why;
      if (opt.kind == PlanOptions::Kind::kTranslations) {
        EXPECT_LT(rotation_error_deg(p, s.start_base_T_flange), 1e-9);
      }
    }
    planned += static_cast<int>(plan.base_T_flange.size());
    rejected += static_cast<int>(plan.rejected.size());
  }
  // The generated limits do cut plans: both outcomes occur, so the property is not vacuous.
  EXPECT_GT(planned, 1000);
  EXPECT_GT(rejected, 100);
}

TEST(Plan, RejectionsNameTheLimit) {
  PlanScene s = scene_from(SyntheticSceneOptions{});
  PlanLimits l;
  const Eigen::Vector3d st = s.start_base_T_flange.translation();
  l.workspace_min_m = st - Eigen::Vector3d(1, 1, 1);
  l.workspace_max_m = st + Eigen::Vector3d(1, 1, 0.001);  // nothing may rise
  PlanOptions opt;
  const Plan plan = plan_views(s, l, opt);
  bool named = false;
  for (const PoseCheck& r : plan.rejected) {
    named |= r.refusal == PoseRefusal::kOutsideWorkspace && r.reason.find("flange z") != std::string::npos;  // the sentence names the axis
  }
  EXPECT_TRUE(named);
  const PoseCheck far = check_view_pose(make_pose(s.start_base_T_flange.linear(), st + Eigen::Vector3d(0.5, 0, 0)), s,
                                        PlanLimits{st - Eigen::Vector3d(1, 1, 1), st + Eigen::Vector3d(1, 1, 1), 0.15, 40}, 20);
  EXPECT_EQ(far.refusal, PoseRefusal::kTooFarFromStart) << far.reason;
  EXPECT_NE(far.reason.find("from the start pose"), std::string::npos) << far.reason;
}

// Each check of check_view_pose refuses with its own kind, and only the pose that breaks it.
TEST(Plan, EachRefusalHasItsKind) {
  const PlanScene s = scene_from(SyntheticSceneOptions{});
  const Pose start = s.start_base_T_flange;
  const Eigen::Vector3d st = start.translation();
  PlanLimits l;
  l.workspace_min_m = st - Eigen::Vector3d(1, 1, 1);
  l.workspace_max_m = st + Eigen::Vector3d(1, 1, 1);
  l.max_distance_from_start_m = 2.0;
  l.max_rotation_from_start_deg = 30;
  const auto refusal = [&](const Pose& p, const PlanLimits& lim, double margin = 20) {
    return check_view_pose(p, s, lim, margin).refusal;
  };
  EXPECT_EQ(refusal(start, l), PoseRefusal::kNone);
  EXPECT_TRUE(check_view_pose(start, s, l, 20).reason.empty());
  Pose nan = start;
  nan.translation().x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(refusal(nan, l), PoseRefusal::kNotFinite);
  EXPECT_EQ(refusal(make_pose(start.linear(), st + Eigen::Vector3d(1.5, 0, 0)), l), PoseRefusal::kOutsideWorkspace);
  PlanLimits near = l;
  near.max_distance_from_start_m = 0.1;
  EXPECT_EQ(refusal(make_pose(start.linear(), st + Eigen::Vector3d(0.2, 0, 0)), near), PoseRefusal::kTooFarFromStart);
  const Pose turned = make_pose(start.linear() * axis_rotation(Axis::kZ, 40 * M_PI / 180), st);
  EXPECT_EQ(refusal(turned, l), PoseRefusal::kTurnedTooFar);
  PlanLimits gantry = l;
  gantry.rotation = RotationFreedom::kNone;
  const Pose spun = make_pose(start.linear() * axis_rotation(Axis::kZ, 3 * M_PI / 180), st);
  EXPECT_EQ(refusal(spun, l), PoseRefusal::kNone);
  EXPECT_EQ(refusal(spun, gantry), PoseRefusal::kRotationFreedom);
  // 0.45 m above the mask: 0.5 m down the viewing axis puts the mask behind the camera; 0.15 m
  // across it takes the mask out of the image; the margin alone (half the image) does too.
  const Eigen::Vector3d view = (start * s.flange_T_camera).linear().col(2);
  const Eigen::Vector3d across = (start * s.flange_T_camera).linear().col(0);
  EXPECT_EQ(refusal(make_pose(start.linear(), st + 0.5 * view), l), PoseRefusal::kMaskBehindCamera);
  EXPECT_EQ(refusal(make_pose(start.linear(), st + 0.15 * across), l), PoseRefusal::kMaskOutsideImage);
  EXPECT_EQ(refusal(start, l, 0.5 * s.image_height_px), PoseRefusal::kMaskOutsideImage);
  EXPECT_STREQ(to_string(PoseRefusal::kOutsideWorkspace), "outside_workspace");
}

TEST(Plan, PlannedViewsCalibrateToTheTruth) {
  for (auto kind : {PlanOptions::Kind::kTranslations, PlanOptions::Kind::kTilted}) {
    SyntheticSceneOptions o;
    PlanScene s = scene_from(o);
    PlanLimits l;
    l.workspace_min_m = s.start_base_T_flange.translation() - Eigen::Vector3d(0.3, 0.3, 0.3);
    l.workspace_max_m = s.start_base_T_flange.translation() + Eigen::Vector3d(0.3, 0.3, 0.3);
    l.max_distance_from_start_m = 0.35;  // a 20 degree orbit at 0.45 m moves the flange ~0.19 m
    PlanOptions opt;
    opt.kind = kind;
    opt.views = 15;
    // Plan with a guess of flange_T_camera 5 mm and 1 degree off: the checks use estimates.
    PlanScene guess = s;
    guess.flange_T_camera = perturb_left(s.flange_T_camera, (Eigen::Matrix<double, 6, 1>() << 0.017, 0, 0, 0.005, 0, 0).finished());
    const Plan plan = plan_views(guess, l, opt);
    ASSERT_GE(plan.base_T_flange.size(), 10u);
    CalibrationProblem p;
    p.camera = o.camera;
    p.mask = o.mask;
    if (kind == PlanOptions::Kind::kTranslations) p.base_T_mask = o.base_T_mask;
    std::mt19937_64 rng(5);
    std::normal_distribution<double> n(0, 0.3);
    for (const Pose& f : plan.base_T_flange) {
      View v;
      v.base_T_flange = f;
      const Pose cam_T_mask = (f * o.flange_T_camera).inverse() * o.base_T_mask;
      for (int r = 0; r < o.mask.rows; ++r)
        for (int c = 0; c < o.mask.cols; ++c)
          v.points.push_back({r, c, o.camera.project(cam_T_mask * o.mask.point_m(r, c)) + Eigen::Vector2d(n(rng), n(rng))});
      p.views.push_back(v);
    }
    const CalibrationResult r = calibrate(p);
    const Eigen::Vector3d dt = r.flange_T_camera.translation() - o.flange_T_camera.translation();
    for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(dt[i]), 3.5 * r.stddev.translation_m[i]) << "axis " << i;
    EXPECT_LT(rotation_error_deg(r.flange_T_camera, o.flange_T_camera), 3.5 * r.stddev.rotation_deg.norm());
  }
}
