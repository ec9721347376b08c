// Arms with restricted rotation (issue 13 item 2): a gantry that only translates (kNone) and a
// SCARA / 4-axis arm that turns about the base's vertical axis (kAboutBaseZ). The planner never
// asks for more than the freedom allows; with the mask taught the solver recovers flange_T_camera
// with honest stddevs; with it unknown it refuses what the views cannot determine by name, or holds
// a given value and says so.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/next_view.hpp"
#include "handeye/core/plan.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "synthetic_cells.hpp"  // plan_scene

using namespace handeye::core;
using handeye::test::plan_scene;

namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr double kPixelSigma = 0.3;
constexpr double kFlangeT = 5e-5, kFlangeRdeg = 0.005;

// Realistic noise: pixel noise, flange pose error (declared or not), principal point off its
// nominal, lens distortion the nominal camera does not have.
SyntheticSceneOptions realistic(bool taught, std::uint64_t seed, bool declared) {
  SyntheticSceneOptions o;
  o.mask_pose_taught = taught;
  o.pixel_noise_px = kPixelSigma;
  o.flange_translation_noise_m = kFlangeT;
  o.flange_rotation_noise_deg = kFlangeRdeg;
  o.declare_flange_noise = declared;
  o.principal_point_offset_px = {6.0, -4.0};
  o.lens_k1 = -0.03;
  o.seed = seed;
  return o;
}

PlanLimits limits_for(RotationFreedom freedom) {
  PlanLimits l;
  l.rotation = freedom;
  return l;
}

// The test's own check of an orientation against the freedom, in plain matrix arithmetic: none
// keeps the start's rotation matrix; about base z keeps base z fixed under the relative rotation.
double orientation_departure(const Pose& p, const Pose& start, RotationFreedom freedom) {
  const Eigen::Matrix3d dR = p.linear() * start.linear().transpose();  // base frame
  if (freedom == RotationFreedom::kNone) return (dR - Eigen::Matrix3d::Identity()).norm();
  return (dR * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitZ()).norm();
}

struct Collected {
  CalibrationProblem problem;  // noisy, as the solver sees it
  CalibrationProblem exact;    // the commanded (true) poses, for the Cramer-Rao bound
};

Collected collect(SyntheticCell& cell, const Plan& plan) {
  Collected c{cell.empty_problem(), cell.empty_problem()};
  for (const Pose& pose : plan.base_T_flange) {
    c.problem.views.push_back(cell.view_at(pose));
    View exact = c.problem.views.back();
    exact.base_T_flange = pose;
    c.exact.views.push_back(exact);
  }
  return c;
}

Plan restricted_plan(const SyntheticCell& cell, RotationFreedom freedom, int views = 12) {
  PlanOptions po;
  po.views = views;
  return plan_views(plan_scene(cell), limits_for(freedom), po);
}

ModelParameters truth_of(const SyntheticCell& cell) {
  return {cell.options().flange_T_camera, cell.options().base_T_mask, cell.true_camera()};
}

// Error per axis of flange_T_camera (rotation about the flange axes, as the stddevs).
Eigen::Matrix<double, 6, 1> error_of(const Pose& estimate, const Pose& truth) {
  Eigen::Matrix<double, 6, 1> e;
  e << matrix_to_rotation_vector(estimate.linear() * truth.linear().transpose()), estimate.translation() - truth.translation();
  return e;
}

Eigen::Matrix<double, 6, 1> stddev_of(const CalibrationResult& r) {
  Eigen::Matrix<double, 6, 1> s;
  s << r.stddev.rotation_deg * kDeg, r.stddev.translation_m;
  return s;
}

const RotationFreedom kRestricted[] = {RotationFreedom::kNone, RotationFreedom::kAboutBaseZ};

}  // namespace

// ---- The planner ------------------------------------------------------------------------------

TEST(RestrictedPlan, EveryPlannedPoseHasTheAllowedOrientation) {
  for (const RotationFreedom freedom : kRestricted) {
    for (const auto kind : {PlanOptions::Kind::kTranslations, PlanOptions::Kind::kTilted}) {
      for (std::uint64_t seed = 1; seed <= 3; ++seed) {
        SyntheticSceneOptions o = realistic(true, seed, true);
        o.camera_spin_deg = 30.0 * static_cast<double>(seed - 1);
        SyntheticCell cell(o);
        const PlanScene scene = plan_scene(cell);
        PlanOptions po;
        po.kind = kind;
        po.views = 14;
        const Plan plan = plan_views(scene, limits_for(freedom), po);
        EXPECT_GE(plan.base_T_flange.size(), 10u) << to_string(freedom);
        double turned = 0.0;
        for (const Pose& p : plan.base_T_flange) {
          EXPECT_LT(orientation_departure(p, scene.start_base_T_flange, freedom), 1e-9) << to_string(freedom);
          turned = std::max(turned, rotation_error_deg(p, scene.start_base_T_flange));
        }
        // about z turns (the lever arm the solver needs); none stays put.
        if (freedom == RotationFreedom::kAboutBaseZ) {
          EXPECT_GT(turned, 10.0);
        } else {
          EXPECT_EQ(turned, 0.0);
        }
      }
    }
  }
}

TEST(RestrictedPlan, CheckViewPoseRefusesAPoseBeyondTheFreedom) {
  SyntheticCell cell(realistic(true, 1, true));
  const PlanScene scene = plan_scene(cell);
  PlanOptions tilted;
  tilted.kind = PlanOptions::Kind::kTilted;
  const Plan free_plan = plan_views(scene, PlanLimits{}, tilted);
  ASSERT_GE(free_plan.base_T_flange.size(), 3u);
  const Pose tilt = free_plan.base_T_flange[1];  // an orbit: its viewing direction changes
  ASSERT_GT(orientation_departure(tilt, scene.start_base_T_flange, RotationFreedom::kAboutBaseZ), 1e-3);
  for (const RotationFreedom freedom : kRestricted) {
    const PoseCheck c = check_view_pose(tilt, scene, limits_for(freedom), 20.0);
    EXPECT_EQ(c.refusal, PoseRefusal::kRotationFreedom) << c.reason;
    EXPECT_NE(c.reason.find("limits.rotation = \"" + to_string(freedom) + "\""), std::string::npos) << c.reason;
  }
  // A pure turn about base z through the mask centre passes about_z and fails none.
  Pose turn = Pose::Identity();
  turn.linear() = axis_rotation(Axis::kZ, 10 * kDeg);
  const Eigen::Vector3d c = scene.base_T_mask * Eigen::Vector3d(0.09, 0.09, 0);
  turn.translation() = c - turn.linear() * c;
  const Pose turned = turn * scene.start_base_T_flange;
  EXPECT_TRUE(check_view_pose(turned, scene, limits_for(RotationFreedom::kAboutBaseZ), 20.0).ok());
  EXPECT_EQ(check_view_pose(turned, scene, limits_for(RotationFreedom::kNone), 20.0).refusal, PoseRefusal::kRotationFreedom);
  EXPECT_EQ(rotation_freedom_from_string("about_z"), RotationFreedom::kAboutBaseZ);
  EXPECT_EQ(rotation_freedom_from_string("none"), RotationFreedom::kNone);
  EXPECT_EQ(rotation_freedom_from_string("free"), RotationFreedom::kFree);
  EXPECT_FALSE(rotation_freedom_from_string("about_y").has_value());
}

TEST(RestrictedPlan, NextViewCandidatesAndChoicesKeepTheFreedom) {
  for (const RotationFreedom freedom : kRestricted) {
    SyntheticCell cell(realistic(true, 4, true));
    const PlanScene scene = plan_scene(cell);
    CandidateOptions co;
    co.allowed = allowed_motions(freedom);
    const std::vector<Pose> candidates = view_candidates(scene, co);
    ASSERT_GE(candidates.size(), 9u);
    bool turned = false;
    for (const Pose& p : candidates) {
      EXPECT_LT(orientation_departure(p, scene.start_base_T_flange, freedom), 1e-9);
      turned |= rotation_error_deg(p, scene.start_base_T_flange) > 5.0;
    }
    EXPECT_EQ(turned, freedom == RotationFreedom::kAboutBaseZ);
    // choose_next_view with every motion allowed in its options still keeps limits.rotation.
    Collected c = collect(cell, restricted_plan(cell, freedom, 6));
    const CalibrationResult estimate = calibrate(c.problem);
    NextViewOptions no;
    no.target = {1e-9, 1e-12};
    no.min_relative_gain = -INFINITY;
    const NextView next = choose_next_view(c.problem, estimate, scene, limits_for(freedom), no);
    ASSERT_EQ(next.status, NextViewStatus::kChosen) << to_string(freedom);
    EXPECT_LT(orientation_departure(next.base_T_flange, scene.start_base_T_flange, freedom), 1e-9);
  }
}

// ---- The solver, mask taught: accuracy against the bound and coverage ----------------------------

TEST(RestrictedSolve, TaughtMaskRecoversFlangeTCameraWithHonestStddevs) {
  // Per freedom 16 seeds, pose error declared in half, principal point and distortion off nominal,
  // the camera model chosen by calibrate(). Error against the Cramer-Rao bound of the model with
  // pose error at the truth (the estimated intrinsics: f, principal point, k1): the RMS over 16
  // trials x 3 axes has a relative sampling stddev of about 10 %, bounds 0.7 and 1.45 (the model
  // choice and the estimated variances add a little); error / stddev RMS per axis over 32 trials
  // within [0.6, 1.5], and the 3-sigma coverage over 192 axis-trials at least 95 %.
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int within3 = 0, n = 0;
  for (const RotationFreedom freedom : kRestricted) {
    double err2_r = 0, bound2_r = 0, err2_t = 0, bound2_t = 0;
    for (std::uint64_t seed = 1; seed <= 16; ++seed) {
      SyntheticCell cell(realistic(true, 200 + seed, seed % 2 == 0));
      const Collected c = collect(cell, restricted_plan(cell, freedom));
      CalibrationOptions opt;
      opt.rotation = freedom;
      const CalibrationResult r = calibrate(c.problem, opt);
      EXPECT_TRUE(r.held.empty());
      RefineOptions ro;
      ro.estimate_mask_pose = false;
      ro.intrinsics.principal_point = true;
      ro.intrinsics.k1 = true;
      const Eigen::MatrixXd crb = cramer_rao_bound(c.exact, truth_of(cell), ro, kPixelSigma, {kFlangeT, kFlangeRdeg});
      const Eigen::Matrix<double, 6, 1> e = error_of(r.flange_T_camera, cell.options().flange_T_camera);
      const Eigen::Matrix<double, 6, 1> s = stddev_of(r);
      for (int i = 0; i < 3; ++i) {
        err2_r += e[i] * e[i];
        bound2_r += crb(i, i);
        err2_t += e[3 + i] * e[3 + i];
        bound2_t += crb(3 + i, 3 + i);
      }
      if (std::getenv("RESTRICTED_VERBOSE")) {
        std::printf("  %s seed %d model %s weighting %s scale %.2f z: %.1f %.1f %.1f %.1f %.1f %.1f sd_t %.3f %.3f mm\n", to_string(freedom).c_str(),
                    static_cast<int>(seed), r.model.chosen.describe().c_str(), to_string(r.weighting.chosen).c_str(), r.refinement.covariance_scale,
                    e[0] / s[0], e[1] / s[1], e[2] / s[2], e[3] / s[3], e[4] / s[4], e[5] / s[5], s[3] * 1e3, s[4] * 1e3);
      }
      for (int i = 0; i < 6; ++i) {
        ASSERT_GT(s[i], 0.0);
        z2[i] += std::pow(e[i] / s[i], 2);
        within3 += std::abs(e[i]) <= 3 * s[i];
      }
      ++n;
    }
    const double rr = std::sqrt(err2_r / bound2_r), rt = std::sqrt(err2_t / bound2_t);
    std::printf("%s, mask taught: error / bound rotation %.3f, translation %.3f (bound %.4f deg, %.4f mm RMS per axis)\n",
                to_string(freedom).c_str(), rr, rt, std::sqrt(bound2_r / 48) / kDeg, std::sqrt(bound2_t / 48) * 1e3);
    EXPECT_GT(rr, 0.7) << to_string(freedom);
    EXPECT_LT(rr, 1.45) << to_string(freedom);
    EXPECT_GT(rt, 0.7) << to_string(freedom);
    EXPECT_LT(rt, 1.45) << to_string(freedom);
  }
  for (int i = 0; i < 6; ++i) {
    const double zr = std::sqrt(z2[i] / n);
    std::printf("axis %d: error / stddev RMS %.2f\n", i, zr);
    EXPECT_GT(zr, 0.6) << "axis " << i;
    EXPECT_LT(zr, 1.5) << "axis " << i;
  }
  std::printf("within 3 sigma: %d of %d\n", within3, 6 * n);
  EXPECT_GE(within3, static_cast<int>(0.95 * 6 * n));
}

// ---- The solver, mask unknown: refusal by name, or the given value held and stated ------------

TEST(RestrictedSolve, UnknownMaskRefusesWhatTheViewsCannotDetermineByName) {
  for (const RotationFreedom freedom : kRestricted) {
    SyntheticCell cell(realistic(false, 7, false));
    const Collected c = collect(cell, restricted_plan(cell, freedom));
    CalibrationOptions opt;
    opt.rotation = freedom;
    try {
      (void)calibrate(c.problem, opt);
      ADD_FAILURE() << to_string(freedom) << ": not refused";
    } catch (const CalibrationError& e) {
      const std::string what = e.what();
      if (freedom == RotationFreedom::kNone) {
        EXPECT_EQ(e.kind(), CalibrationErrorKind::kNoRotation);
        EXPECT_EQ(e.parameters(), (std::vector<std::string>{"flange_T_camera.tx", "flange_T_camera.ty", "flange_T_camera.tz"}));
      } else {
        // The synthetic flange z axis is within a few degrees of the base's vertical.
        EXPECT_EQ(e.kind(), CalibrationErrorKind::kSingleRotationAxis);
        EXPECT_EQ(e.parameters(), std::vector<std::string>{"flange_T_camera.tz"});
      }
      for (const std::string& name : e.parameters()) EXPECT_NE(what.find(name), std::string::npos) << what;
      EXPECT_NE(what.find("not observable"), std::string::npos) << what;
    }
  }
}

TEST(RestrictedSolve, AGivenValueIsHeldAndStated) {
  // about z, mask unknown, the camera height given: held exactly, stated, its stddev 0 (not
  // estimated), the rest estimated with stddevs that cover the truth. Given 2 mm off, the height
  // stays where it was given (the data cannot move it). The principal point is estimated without a
  // choice (calibrate() does so when it holds something): with the mask unknown and the camera never
  // tilted against it, a principal point offset looks like a turn of the camera about its x, y axes
  // (6 px at f = 1200 px: 0.29 deg), and the model choice's one-standard-error rule dropped it in 3
  // of these 12 scenes, biasing the rotation up to 6 stddevs (docs/method.md).
  Eigen::Matrix<double, 6, 1> z2 = Eigen::Matrix<double, 6, 1>::Zero();
  int within3 = 0, n = 0;
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    SyntheticCell cell(realistic(false, 300 + seed, seed % 2 == 0));
    const Collected c = collect(cell, restricted_plan(cell, RotationFreedom::kAboutBaseZ));
    const double tz = cell.options().flange_T_camera.translation().z();
    CalibrationOptions opt;
    opt.rotation = RotationFreedom::kAboutBaseZ;
    opt.given_flange_translation_m[2] = tz;
    const CalibrationResult r = calibrate(c.problem, opt);
    ASSERT_EQ(r.held.size(), 1u);
    EXPECT_EQ(r.held[0].name, "flange_T_camera.tz");
    EXPECT_EQ(r.held[0].origin, "given");
    EXPECT_EQ(r.flange_T_camera.translation().z(), tz);
    EXPECT_EQ(r.stddev.translation_m.z(), 0.0);
    bool stated = false;
    for (const std::string& note : r.notes) stated |= note.find("held fixed: flange_T_camera.tz = ") != std::string::npos;
    EXPECT_TRUE(stated);
    EXPECT_TRUE(r.model.chosen.principal_point);
    const Eigen::Matrix<double, 6, 1> e = error_of(r.flange_T_camera, cell.options().flange_T_camera);
    const Eigen::Matrix<double, 6, 1> s = stddev_of(r);
    if (std::getenv("RESTRICTED_VERBOSE")) {
      std::printf("  given seed %d model %s weighting %s scale %.2f z: %.1f %.1f %.1f %.1f %.1f sd_t %.3f %.3f mm\n", static_cast<int>(seed),
                  r.model.chosen.describe().c_str(), to_string(r.weighting.chosen).c_str(), r.refinement.covariance_scale, e[0] / s[0],
                  e[1] / s[1], e[2] / s[2], e[3] / s[3], e[4] / s[4], s[3] * 1e3, s[4] * 1e3);
    }
    for (int i = 0; i < 5; ++i) {
      ASSERT_GT(s[i], 0.0) << "axis " << i;
      z2[i] += std::pow(e[i] / s[i], 2);
      within3 += std::abs(e[i]) <= 3 * s[i];
    }
    ++n;
    if (seed == 1) {
      opt.given_flange_translation_m[2] = tz + 0.002;
      const CalibrationResult off = calibrate(c.problem, opt);
      EXPECT_EQ(off.flange_T_camera.translation().z(), tz + 0.002);
    }
  }
  for (int i = 0; i < 5; ++i) {
    const double zr = std::sqrt(z2[i] / n);
    std::printf("about z, given height, axis %d: error / stddev RMS %.2f\n", i, zr);
    EXPECT_GT(zr, 0.5) << "axis " << i;
    EXPECT_LT(zr, 1.6) << "axis " << i;
  }
  EXPECT_GE(within3, static_cast<int>(0.95 * 5 * n));
}

TEST(RestrictedSolve, TranslationOnlyWithTheWholeTranslationGivenEstimatesTheRotation) {
  SyntheticCell cell(realistic(false, 11, true));
  const Collected c = collect(cell, restricted_plan(cell, RotationFreedom::kNone));
  CalibrationOptions opt;
  opt.rotation = RotationFreedom::kNone;
  const Eigen::Vector3d t = cell.options().flange_T_camera.translation();
  for (int i = 0; i < 3; ++i) opt.given_flange_translation_m[static_cast<std::size_t>(i)] = t[i];
  const CalibrationResult r = calibrate(c.problem, opt);
  ASSERT_EQ(r.held.size(), 3u);
  EXPECT_EQ(r.stddev.translation_m, Eigen::Vector3d::Zero());
  EXPECT_EQ(r.flange_T_camera.translation(), t);
  const Eigen::Matrix<double, 6, 1> e = error_of(r.flange_T_camera, cell.options().flange_T_camera);
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(r.stddev.rotation_deg[i], 0.0);
    EXPECT_LT(std::abs(e[i]) / kDeg, 4 * r.stddev.rotation_deg[i]) << "axis " << i;
  }
}

TEST(RestrictedSolve, AGivenValueTheViewsDetermineIsEstimatedAndSaidSo) {
  SyntheticCell cell(realistic(true, 12, true));
  const Collected c = collect(cell, restricted_plan(cell, RotationFreedom::kAboutBaseZ));
  CalibrationOptions opt;
  opt.given_flange_translation_m[2] = 0.5;
  const CalibrationResult r = calibrate(c.problem, opt);
  EXPECT_TRUE(r.held.empty());
  EXPECT_GT(r.stddev.translation_m.z(), 0.0);
  EXPECT_NEAR(r.flange_T_camera.translation().z(), cell.options().flange_T_camera.translation().z(), 5 * r.stddev.translation_m.z());
  bool said = false;
  for (const std::string& note : r.notes) said |= note.find("was not needed") != std::string::npos;
  EXPECT_TRUE(said);
}
