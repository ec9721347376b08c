// `handeyectl import` of eye-to-hand samples (issue 13): the camera fixed in the cell, the mask on
// the flange. easy_handeye2's eye_on_base files state it (and write the robot as effector_T_base);
// other layouts say it with --setup eye_to_hand. The convention is decided on the eye-to-hand
// equation base_T_camera * camera_T_mask = base_T_flange * flange_T_mask, each convention written
// is found again with its margin, the session is written with setup = "eye_to_hand" and solves to
// the scene's truth, an ambiguous case is refused with both figures, and samples of the other
// set-up are refused naming the flag that reads them.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/cli/import.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "import_fixtures.hpp"

using namespace handeye;
using namespace handeye::cli::importer;
using nlohmann::json;
using Plan = core::SyntheticSceneOptions::Plan;
namespace fs = std::filesystem;

namespace {

// The fixtures' realistic noise (0.3 px, undeclared flange error 0.05 mm / 0.005 deg, principal
// point 5 px off, k1 = -0.03) in the eye-to-hand cell of core/synthetic.hpp.
core::SyntheticSceneOptions eye_to_hand_options(Plan plan, int views, std::uint64_t seed) {
  core::SyntheticSceneOptions o = fixtures::realistic_options(plan, views, seed);
  const core::SyntheticSceneOptions cell = core::SyntheticSceneOptions::eye_to_hand();
  o.setup = cell.setup;
  o.flange_T_camera = cell.flange_T_camera;  // base_T_camera
  o.base_T_mask = cell.base_T_mask;          // flange_T_mask
  return o;
}

cli::ImportArgs args_for(cli::SampleFormat format, const fs::path& src, const fs::path& dir, const core::MaskSpec& m) {
  cli::ImportArgs a;
  a.format = format;
  a.source = src;
  a.directory = dir;
  a.mask_type = "dot_grid";
  a.rows = m.rows;
  a.cols = m.cols;
  a.pitch_m = m.pitch_m;
  return a;
}

struct Imported {
  cli::ImportOutcome outcome;
  std::string out, err;
};

Imported run(const cli::ImportArgs& a) {
  std::ostringstream out, err;
  Imported r{cli::import_samples(a, out, err), out.str(), err.str()};
  return r;
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

Convention conv(RotationForm r, LengthUnit l, PoseDirection d, AngleUnit a = AngleUnit::kRadians) {
  Convention c;
  c.rotation = r;
  c.length = l;
  c.direction = d;
  c.angle = a;
  return c;
}

// handeyectl solve on the imported session (focal length held when `fix_focal`); the result's
// base_T_camera against the truth, per axis within 4 of its own stddevs.
json solve_and_expect_truth(const fs::path& dir, const core::SyntheticScene& scene, bool fix_focal, const std::string& what) {
  cli::SolveArgs s;
  s.session = dir;
  s.estimate_focal_length = !fix_focal;
  std::ostringstream out, err;
  EXPECT_EQ(cli::run_solve(s, out, err), 0) << what << ": " << err.str();
  const json r = json::parse(out.str());
  EXPECT_EQ(r.at("setup"), "eye_to_hand") << what;
  const io::StoredResult stored = io::parse_result(out.str(), "result.json");
  const core::Pose& camera = stored.flange_T_camera;  // base_T_camera
  const Eigen::Vector3d dt = camera.translation() - scene.true_flange_T_camera.translation();
  const Eigen::Vector3d dr =
      core::matrix_to_rotation_vector(camera.linear() * scene.true_flange_T_camera.linear().transpose()) * 180.0 / M_PI;
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(stored.stddev.translation_m[i], 0.0) << what;
    EXPECT_LT(std::abs(dt[i]), 4 * stored.stddev.translation_m[i]) << what << ": base_T_camera translation axis " << i;
    EXPECT_LT(std::abs(dr[i]), 4 * stored.stddev.rotation_deg[i]) << what << ": base_T_camera rotation axis " << i;
  }
  return r;
}

}  // namespace

// easy_handeye2 eye_on_base: the set-up and the robot's direction (effector_T_base) are stated by
// the file; the session is eye_to_hand with base_T_flange poses, and solves to the truth.
TEST(ImportEyeToHand, EasyHandeye2EyeOnBaseImportsAsAnEyeToHandSession) {
  auto o = eye_to_hand_options(Plan::kTiltedViews, 14, 61);
  o.camera.k1 = 0.0;  // the other tool modelled the lens: its poses are unbiased
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("e2h_eob_src"), dir = fixtures::fresh_dir("e2h_eob_out");
  fixtures::write_easy_handeye2(src / "eob.samples", scene, "eye_on_base");
  cli::ImportArgs a = args_for(cli::SampleFormat::kEasyHandeye2, src / "eob.samples", dir, scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.principal_point_px = scene.true_camera.principal_point_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(r.outcome.setup, core::Setup::kEyeToHand);
  EXPECT_EQ(r.outcome.chosen->direction, PoseDirection::kFlangeTBase);
  EXPECT_EQ(r.outcome.views_reconstructed, 14);
  EXPECT_TRUE(contains(r.out, "set-up: eye_to_hand  [stated by the format]")) << r.out;
  EXPECT_TRUE(contains(r.out, "easy_handeye2 eye_on_base")) << r.out;
  const io::Session session = io::load_session(dir);
  EXPECT_EQ(session.setup, core::Setup::kEyeToHand);
  ASSERT_EQ(session.views.size(), scene.problem.views.size());
  for (std::size_t k = 0; k < session.views.size(); ++k) {  // written as base_T_flange
    EXPECT_LT(core::translation_error_m(session.views[k].base_T_flange, scene.problem.views[k].base_T_flange), 1e-9);
  }
  (void)solve_and_expect_truth(dir, scene, true, "easy_handeye2 eye_on_base");
}

// OpenCV-style lists with --setup eye_to_hand and nothing stated: quaternion order, units and
// direction found again for each convention written, with the margin to the next best reported.
TEST(ImportEyeToHand, EveryWrittenConventionIsFoundAgainOnTheEyeToHandEquation) {
  const core::SyntheticScene scene = core::make_synthetic_scene(eye_to_hand_options(Plan::kTiltedViews, 14, 62));
  const std::vector<Convention> written = {
      conv(RotationForm::kQuaternionXyzw, LengthUnit::kMetres, PoseDirection::kBaseTFlange),
      conv(RotationForm::kQuaternionWxyz, LengthUnit::kMillimetres, PoseDirection::kFlangeTBase),
      conv(RotationForm::kRotationVector, LengthUnit::kMillimetres, PoseDirection::kBaseTFlange, AngleUnit::kDegrees),
      conv(RotationForm::kMatrix, LengthUnit::kMetres, PoseDirection::kFlangeTBase),
  };
  for (std::size_t i = 0; i < written.size(); ++i) {
    const std::string what = written[i].describe();
    const fs::path src = fixtures::fresh_dir("e2h_cv_src" + std::to_string(i)), dir = fixtures::fresh_dir("e2h_cv_out" + std::to_string(i));
    fixtures::write_opencv_json(src / "s.json", scene, written[i], 1280, 1024);
    cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "s.json", dir, scene.problem.mask);
    a.focal_length_px = scene.problem.camera.focal_length_px;
    a.setup = core::Setup::kEyeToHand;
    const Imported r = run(a);
    ASSERT_EQ(r.outcome.exit_status, 0) << what << ": " << r.err;
    EXPECT_TRUE(*r.outcome.chosen == written[i]) << what << " read as " << r.outcome.chosen->describe();
    EXPECT_GE(r.outcome.decision->margin, 3.0) << what;
    EXPECT_TRUE(contains(r.out, "set-up: eye_to_hand  [stated by --setup]")) << r.out;
    EXPECT_TRUE(contains(r.out, "margin")) << r.out;
    // The figures are the eye-to-hand mounts: the camera about 1.3 m up, the mask near the flange.
    const Consistency& f = r.outcome.decision->best().figures;
    EXPECT_LT(core::translation_error_m(f.flange_T_camera, scene.true_flange_T_camera), 0.005) << what;
    EXPECT_LT(core::translation_error_m(f.base_T_mask, scene.true_base_T_mask), 0.005) << what;
    EXPECT_EQ(io::load_session(dir).setup, core::Setup::kEyeToHand);
    if (i == 0) (void)solve_and_expect_truth(dir, scene, false, what);
  }
}

// Pure translations of the flange: the quaternion order cannot be told apart (as in eye-in-hand);
// refused with both readings' figures, and imported once the flag decides.
TEST(ImportEyeToHand, AnAmbiguousConventionIsRefusedWithBothFigures) {
  auto o = eye_to_hand_options(Plan::kTranslations, 12, 63);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("e2h_amb_src"), dir = fixtures::fresh_dir("e2h_amb_out");
  fixtures::write_opencv_json(src / "t.json", scene, conv(RotationForm::kQuaternionXyzw, LengthUnit::kMetres, PoseDirection::kBaseTFlange),
                              o.image_width_px, o.image_height_px);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "t.json", dir, scene.problem.mask);
  a.focal_length_px = o.camera.focal_length_px;
  a.setup = core::Setup::kEyeToHand;
  const Imported r = run(a);
  EXPECT_EQ(r.outcome.exit_status, cli::kExitDataError);
  ASSERT_TRUE(r.outcome.decision);
  EXPECT_EQ(r.outcome.decision->verdict, DetectionVerdict::kAmbiguous);
  std::size_t figures = 0;
  for (std::size_t p = r.err.find("mm at the mask"); p != std::string::npos; p = r.err.find("mm at the mask", p + 1)) ++figures;
  EXPECT_EQ(figures, 2u) << r.err;
  EXPECT_TRUE(contains(r.err, "--quaternion-order")) << r.err;
  EXPECT_TRUE(fs::is_empty(dir));
  a.forced.rotation = RotationForm::kQuaternionXyzw;
  const Imported f = run(a);
  ASSERT_EQ(f.outcome.exit_status, 0) << f.err;
  EXPECT_EQ(f.outcome.chosen->direction, PoseDirection::kBaseTFlange);
  EXPECT_TRUE(contains(f.out, "the mask never rotates about two axes: flange_T_mask's translation cannot be checked")) << f.out;
}

// The set-up must match the data: eye-to-hand samples that MoveIt stated as base_T_eef, imported
// as eye_in_hand, are contradicted and refused naming --setup eye_to_hand; with it they import.
// An eye-in-hand scene written as easy_handeye2 eye_on_base is refused naming --setup eye_in_hand.
TEST(ImportEyeToHand, SamplesOfTheOtherSetUpAreRefusedNamingTheFlag) {
  auto o = eye_to_hand_options(Plan::kTiltedViews, 12, 64);
  o.camera.k1 = 0.0;
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  std::vector<core::Pose> eff, obj;
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    eff.push_back(scene.problem.views[k].base_T_flange);
    obj.push_back(fixtures::estimated_camera_T_mask(scene, k));
  }
  const fs::path src = fixtures::fresh_dir("e2h_moveit_src");
  fixtures::write_moveit(src / "samples.yaml", eff, obj);
  cli::ImportArgs a = args_for(cli::SampleFormat::kMoveIt, src / "samples.yaml", fixtures::fresh_dir("e2h_moveit_out"), scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.principal_point_px = scene.true_camera.principal_point_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported wrong = run(a);
  EXPECT_EQ(wrong.outcome.exit_status, cli::kExitDataError);
  ASSERT_TRUE(wrong.outcome.decision);
  EXPECT_EQ(wrong.outcome.decision->verdict, DetectionVerdict::kContradicted);
  EXPECT_TRUE(contains(wrong.err, "import them with --setup eye_to_hand")) << wrong.err;
  EXPECT_FALSE(fs::exists(a.directory / "session.json"));
  a.setup = core::Setup::kEyeToHand;
  const Imported right = run(a);
  ASSERT_EQ(right.outcome.exit_status, 0) << right.err;
  EXPECT_EQ(right.outcome.chosen->direction, PoseDirection::kBaseTFlange);
  EXPECT_EQ(right.outcome.decision->runner_up, -1);  // MoveIt states everything
  (void)solve_and_expect_truth(a.directory, scene, true, "moveit --setup eye_to_hand");

  auto ih = fixtures::realistic_options(Plan::kTiltedViews, 12, 65);
  ih.camera.k1 = 0.0;
  const core::SyntheticScene in_hand = core::make_synthetic_scene(ih);
  fixtures::write_easy_handeye2(src / "mislabelled.samples", in_hand, "eye_on_base");
  cli::ImportArgs b = args_for(cli::SampleFormat::kEasyHandeye2, src / "mislabelled.samples", fixtures::fresh_dir("e2h_mis_out"),
                               in_hand.problem.mask);
  b.focal_length_px = in_hand.true_camera.focal_length_px;
  b.principal_point_px = in_hand.true_camera.principal_point_px;
  b.image_size_px = std::make_pair(ih.image_width_px, ih.image_height_px);
  const Imported mis = run(b);
  EXPECT_EQ(mis.outcome.exit_status, cli::kExitDataError);
  ASSERT_TRUE(mis.outcome.decision);
  EXPECT_EQ(mis.outcome.decision->verdict, DetectionVerdict::kContradicted);
  EXPECT_TRUE(contains(mis.err, "import them with --setup eye_in_hand")) << mis.err;
}
