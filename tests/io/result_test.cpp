// The typed result reader (parse_result) against what result_to_json writes, the sections a newer
// solver adds, and the optional plan record of a session.
#include <algorithm>
#include <set>

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "handeye/core/budget.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/session.hpp"

using namespace handeye;
using json = nlohmann::ordered_json;  // keys in insertion order, as a file holds them

namespace {

struct Solved {
  core::CalibrationResult result;
  std::string text;
};

Solved solve_unknown_mask() {
  core::SyntheticSceneOptions o;
  o.plan = core::SyntheticSceneOptions::Plan::kTiltedViews;
  o.mask_pose_taught = false;
  o.num_views = 9;
  o.seed = 11;
  const core::SyntheticScene s = core::make_synthetic_scene(o);
  core::CalibrationOptions opt;
  opt.intrinsics.principal_point = core::IntrinsicSetting::kEstimate;
  opt.intrinsics.k1 = opt.intrinsics.k2 = opt.intrinsics.aspect = core::IntrinsicSetting::kHold;
  Solved out;
  out.result = core::calibrate(s.problem, opt);
  io::ResultContext ctx;
  ctx.image_width_px = 1280;
  ctx.image_height_px = 1024;
  ctx.leave_one_out = core::leave_one_out(s.problem, out.result, opt);
  out.text = io::result_to_json(out.result, ctx);
  return out;
}

std::string error_of(const std::string& text) {
  try {
    (void)io::parse_result(text, "state/result.json");
  } catch (const io::InputError& e) {
    return e.what();
  }
  return {};
}

}  // namespace

TEST(ResultReader, ReadsBackWhatTheWriterWrote) {
  const Solved s = solve_unknown_mask();
  const io::StoredResult r = io::parse_result(s.text, "state/result.json");
  EXPECT_EQ(r.file, "state/result.json");
  EXPECT_LT((r.flange_T_camera.matrix() - s.result.flange_T_camera.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((r.base_T_mask.matrix() - s.result.base_T_mask.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_TRUE(r.mask_pose_estimated);
  EXPECT_DOUBLE_EQ(r.camera.focal_length_px, s.result.camera.focal_length_px);
  EXPECT_EQ(r.camera.principal_point_px, s.result.camera.principal_point_px);
  EXPECT_EQ(r.image_width_px, 1280);
  EXPECT_EQ(r.image_height_px, 1024);
  EXPECT_EQ(r.stddev.translation_m, s.result.stddev.translation_m);
  EXPECT_EQ(r.stddev.rotation_deg, s.result.stddev.rotation_deg);
  ASSERT_TRUE(r.stddev.principal_point_px.has_value());
  EXPECT_EQ(*r.stddev.principal_point_px, *s.result.stddev.principal_point_px);
  ASSERT_TRUE(r.stddev.mask_translation_m.has_value());
  EXPECT_FALSE(r.stddev.k1.has_value());
  EXPECT_FALSE(r.stddev.k2.has_value());
  EXPECT_EQ(r.views_used, s.result.views_used);
  ASSERT_EQ(r.views.size(), s.result.view_rms_px.size());
  EXPECT_DOUBLE_EQ(r.views[2].rms_px, s.result.view_rms_px[2]);
  ASSERT_TRUE(r.linear.has_value());
  EXPECT_EQ(r.linear->method, s.result.linear.method);
  EXPECT_TRUE(r.refined);
  ASSERT_TRUE(r.solver.has_value());
  EXPECT_EQ(r.solver->iterations, s.result.refinement.iterations);
  ASSERT_TRUE(r.leave_one_out.has_value());
  EXPECT_EQ(r.leave_one_out->views.size(), static_cast<std::size_t>(s.result.views_used));
  // The covariance block: the refinement's, in the order translation then rotation.
  ASSERT_TRUE(r.flange_T_camera_covariance.has_value());
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(std::sqrt((*r.flange_T_camera_covariance)(a, a)), r.stddev.translation_m[a], 1e-9 * r.stddev.translation_m[a]);
    EXPECT_NEAR(std::sqrt((*r.flange_T_camera_covariance)(a + 3, a + 3)) * 180 / M_PI, r.stddev.rotation_deg[a],
                1e-9 * r.stddev.rotation_deg[a]);
  }
  EXPECT_LT((*r.flange_T_camera_covariance - r.flange_T_camera_covariance->transpose()).cwiseAbs().maxCoeff(), 1e-20);
  // The budget, the verdict, the camera model, the noise model and the jackknife are read as sections.
  EXPECT_TRUE(r.error_budget && r.verdict && r.camera_model && r.noise && r.jackknife && r.weakest_direction && r.notes);
  ASSERT_TRUE(r.verdict.has_value());
  EXPECT_NE(r.verdict->rows.at(0).second.find(core::to_string(s.result.verdict)), std::string::npos);
  // What the reader has no place for is kept as rows, in file order (the report shows them).
  std::set<std::string> other;
  for (const auto& sec : r.other_sections) other.insert(sec.key);
  EXPECT_EQ(other, (std::set<std::string>{"weighting", "stddev_scatter", "reprojection_rms_reported_poses_px", "leave_one_view_out_rms_px"}));
}

TEST(ResultReader, SectionsOfNewerSolversAreKeptAsRowsInFileOrder) {
  json j = json::parse(solve_unknown_mask().text);
  j["verdict"] = {{"usable", true}, {"summary", "robot pose error dominates"}};
  j["error_budget"] = {{"detection_px", 0.12}, {"robot_pose", {{"translation_mm", 0.4}, {"rotation_deg", 0.01}}}};
  j["camera"]["model"] = {{"principal_point", {{"estimated", true}, {"why", "26 px from the nominal"}}}};
  j["convergence_hint"] = json::array({1, 2, 3});
  j["weakest_direction"] = {{"kind", "rotation"}, {"nearest_camera_axis", "x"}};
  j["notes"] = json::array({"principal point estimated: 26 px from the nominal"});
  j["validation"]["leave_one_out"]["jackknife"] = {{"folds", 9}, {"translation_m", {0.001, 0.002, 0.003}}};
  j["stddev"]["radial_distortion_k1_k2"] = {nullptr, 0.004};  // k1 held, k2 estimated
  const io::StoredResult r = io::parse_result(j.dump(), "r.json");
  ASSERT_TRUE(r.verdict.has_value());
  EXPECT_EQ(r.verdict->key, "verdict");
  ASSERT_EQ(r.verdict->rows.size(), 2u);
  EXPECT_EQ(r.verdict->rows[1], (std::pair<std::string, std::string>{"summary", "robot pose error dominates"}));
  ASSERT_TRUE(r.error_budget.has_value());
  EXPECT_EQ(r.error_budget->rows[1].first, "robot_pose.translation_mm");
  EXPECT_EQ(r.error_budget->rows[1].second, "0.4");
  ASSERT_TRUE(r.camera_model.has_value());
  EXPECT_EQ(r.camera_model->key, "camera.model");
  EXPECT_EQ(r.camera_model->rows[1].second, "26 px from the nominal");
  ASSERT_TRUE(r.weakest_direction.has_value());
  EXPECT_EQ(r.weakest_direction->rows[1].second, "x");
  ASSERT_TRUE(r.notes.has_value());
  EXPECT_EQ(r.notes->rows[0].second, "[\"principal point estimated: 26 px from the nominal\"]");
  ASSERT_TRUE(r.jackknife.has_value());
  EXPECT_EQ(r.jackknife->key, "validation.leave_one_out.jackknife");
  EXPECT_EQ(r.jackknife->rows[1], (std::pair<std::string, std::string>{"translation_m", "[0.001,0.002,0.003]"}));
  EXPECT_FALSE(r.stddev.k1.has_value()) << "a null k1 stddev: k1 was held";
  ASSERT_TRUE(r.stddev.k2.has_value());
  EXPECT_EQ(*r.stddev.k2, 0.004);
  const auto hint = std::find_if(r.other_sections.begin(), r.other_sections.end(), [](const io::ResultSection& sec) { return sec.key == "convergence_hint"; });
  ASSERT_NE(hint, r.other_sections.end());
  EXPECT_EQ(hint->rows[0].second, "[1,2,3]");
  EXPECT_EQ(hint, r.other_sections.end() - 1) << "kept in file order: the hint was added last";
}

TEST(ResultReader, BadInputNamesTheFileTheJsonPathAndTheRule) {
  const json good = json::parse(solve_unknown_mask().text);
  EXPECT_NE(error_of("{").find("state/result.json: (top level): not valid JSON"), std::string::npos);
  json j = good;
  j["format"] = "handeye-result/2";
  EXPECT_NE(error_of(j.dump()).find("format: unsupported format \"handeye-result/2\""), std::string::npos) << error_of(j.dump());
  j = good;
  j["stddev"]["translation_m"] = {1, 2};
  EXPECT_NE(error_of(j.dump()).find("stddev.translation_m: expected an array of 3 numbers"), std::string::npos);
  j = good;
  j["base_T_mask"]["estimated"] = "yes";
  EXPECT_NE(error_of(j.dump()).find("base_T_mask.estimated: expected true or false"), std::string::npos) << error_of(j.dump());
  j = good;
  j["covariance"]["flange_T_camera"] = {1, 2, 3};
  EXPECT_NE(error_of(j.dump()).find("covariance.flange_T_camera: expected an array of 36"), std::string::npos);
  j = good;
  j["camera"]["image_size_px"] = {640, -1};
  EXPECT_NE(error_of(j.dump()).find("camera.image_size_px[1]"), std::string::npos) << error_of(j.dump());
  j = good;
  j.erase("flange_T_camera");
  EXPECT_NE(error_of(j.dump()).find("flange_T_camera: missing"), std::string::npos);
  EXPECT_EQ(error_of(good.dump()), "");
}

TEST(SessionPlan, IsOptionalAndRoundTrips) {
  io::Session s;
  s.file = "DIR/session.json";
  s.image_width_px = 640;
  s.image_height_px = 480;
  s.camera.focal_length_px = 550;
  s.camera.principal_point_px = {320, 240};
  s.mask = {core::MaskType::kDotGrid, 4, 5, 0.02};
  s.views.push_back({core::make_pose(Eigen::Matrix3d::Identity(), {0.1, 0.2, 0.3}), std::vector<core::PointObservation>{{0, 0, {1, 2}}},
                     std::nullopt});
  const io::Session without = io::parse_session(io::session_to_json(s), s.file);
  EXPECT_FALSE(without.plan.has_value());
  s.plan = io::SessionPlan{"tilted", {core::make_pose(Eigen::Matrix3d::Identity(), {0.1, 0.2, 0.3}),
                                      core::make_pose(Eigen::Matrix3d::Identity(), {0.15, 0.2, 0.3})}};
  const io::Session with = io::parse_session(io::session_to_json(s), s.file);
  ASSERT_TRUE(with.plan.has_value());
  EXPECT_EQ(with.plan->kind, "tilted");
  ASSERT_EQ(with.plan->base_T_flange.size(), 2u);
  EXPECT_DOUBLE_EQ(with.plan->base_T_flange[1].translation().x(), 0.15);
  json j = json::parse(io::session_to_json(s));
  j["plan"]["base_T_flange"][1]["quaternion_xyzw"] = {0, 0, 0};
  try {
    (void)io::parse_session(j.dump(), "DIR/session.json");
    FAIL() << "a malformed planned pose was accepted";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("plan.base_T_flange[1].quaternion_xyzw"), std::string::npos) << e.what();
  }
  j = json::parse(io::session_to_json(s));
  j["plan"]["poses"] = json::array();
  try {
    (void)io::parse_session(j.dump(), "DIR/session.json");
    FAIL() << "an unknown key in plan was accepted";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("plan.poses: unknown key"), std::string::npos) << e.what();
  }
}

TEST(SessionProblem, ViewsWithoutPointsAreDetectedOrRejectedWithTheReason) {
  io::Session s;
  s.file = "DIR/session.json";
  s.camera.focal_length_px = 550;
  s.mask = {core::MaskType::kDotGrid, 3, 3, 0.02};
  s.image_width_px = 640;
  s.image_height_px = 480;
  s.views.push_back({core::Pose::Identity(), std::vector<core::PointObservation>{{0, 0, {1, 2}}}, std::nullopt});
  s.views.push_back({core::Pose::Identity(), std::nullopt, std::filesystem::path("DIR/images/1.png")});
  s.views.push_back({core::Pose::Identity(), std::nullopt, std::filesystem::path("DIR/images/2.png")});
  const io::SessionProblem none = io::session_problem(s, {});
  EXPECT_EQ(none.problem.views.size(), 1u);
  ASSERT_EQ(none.context.views_rejected_before_solve.size(), 2u);
  EXPECT_NE(none.context.views_rejected_before_solve[0].reason.find("cannot detect the mask in DIR/images/1.png"), std::string::npos);
  const io::ViewDetector second_only = [](const io::SessionView& v, const io::Session&, std::string& reason)
      -> std::optional<std::vector<core::PointObservation>> {
    if (v.image->filename() == "2.png") return std::vector<core::PointObservation>{{1, 1, {5, 6}}};
    reason = "no mask here";
    return std::nullopt;
  };
  const io::SessionProblem sp = io::session_problem(s, second_only);
  ASSERT_EQ(sp.problem.views.size(), 2u);
  EXPECT_EQ(sp.context.session_index, (std::vector<int>{0, 2}));
  EXPECT_DOUBLE_EQ(sp.problem.views[1].points[0].px.x(), 5.0);
  ASSERT_EQ(sp.context.views_rejected_before_solve.size(), 1u);
  EXPECT_EQ(sp.context.views_rejected_before_solve[0].view, 1);
  EXPECT_EQ(sp.context.views_rejected_before_solve[0].reason, "no mask here");
  EXPECT_EQ(sp.context.image_width_px, 640);
}
