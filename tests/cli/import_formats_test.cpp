// `handeyectl import` on every layout, written from synthetic scenes in the tools' own layouts and
// in conventions the files do not state: the convention found must be the one written, and the
// imported session must solve to the scene's truth within what the noise allows.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <fstream>
#include <random>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/cli/import.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "import_fixtures.hpp"
#include "trials.hpp"  // HANDEYE_TRIAL_FRACTION

using namespace handeye;
using namespace handeye::cli::importer;
using nlohmann::json;
using Plan = core::SyntheticSceneOptions::Plan;
namespace fs = std::filesystem;

namespace {

cli::ImportArgs args_for(cli::SampleFormat format, const fs::path& src, const fs::path& dir, const core::MaskSpec& m,
                         const std::string& mask_type = "dot_grid") {
  cli::ImportArgs a;
  a.format = format;
  a.source = src;
  a.directory = dir;
  a.mask_type = mask_type;
  a.rows = m.rows;
  a.cols = m.cols;
  a.pitch_m = m.pitch_m;
  a.detector = cli::default_image_detector();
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

struct Solved {
  json result;
  core::Pose flange_T_camera;
  Eigen::Vector3d sd_rotation_deg, sd_translation_m;
};

Solved solve(const fs::path& dir, bool free_intrinsics, bool fix_focal = false) {
  cli::SolveArgs s;
  s.session = dir;
  s.estimate_principal_point = free_intrinsics;
  s.estimate_distortion = free_intrinsics;
  s.estimate_focal_length = !fix_focal;
  s.detector = cli::default_image_detector();
  std::ostringstream out, err;
  EXPECT_EQ(cli::run_solve(s, out, err), 0) << err.str();
  Solved r;
  r.result = json::parse(out.str());
  const auto& f = r.result["flange_T_camera"];
  const std::vector<double> t = f["translation_m"].get<std::vector<double>>(), q = f["quaternion_xyzw"].get<std::vector<double>>();
  r.flange_T_camera = core::pose_from_translation_quaternion(Eigen::Vector3d(t[0], t[1], t[2]), Eigen::Vector4d(q[0], q[1], q[2], q[3]));
  for (int i = 0; i < 3; ++i) {
    r.sd_rotation_deg[i] = r.result["stddev"]["rotation_deg"][i];
    r.sd_translation_m[i] = r.result["stddev"]["translation_m"][i];
  }
  return r;
}

// Per axis within k standard deviations of the truth (the result's own, from the noise).
void expect_within_sigma(const Solved& s, const core::Pose& truth, double k, const std::string& what) {
  const Eigen::Vector3d dt = s.flange_T_camera.translation() - truth.translation();
  const Eigen::Vector3d dr =
      core::matrix_to_rotation_vector(s.flange_T_camera.linear() * truth.linear().transpose()) * 180.0 / M_PI;
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(s.sd_translation_m[i], 0.0) << what;
    EXPECT_LT(std::abs(dt[i]), k * s.sd_translation_m[i]) << what << " translation axis " << i;
    EXPECT_LT(std::abs(dr[i]), k * s.sd_rotation_deg[i]) << what << " rotation axis " << i;
  }
}

// The same problem solved directly (no files): the import must not lose anything.
core::CalibrationResult direct_solve(const core::SyntheticScene& s, const core::CameraModel& nominal, bool free_intrinsics,
                                     double flange_sigma_m = 0.0, double flange_sigma_deg = 0.0) {
  core::CalibrationProblem p = s.problem;
  p.camera = nominal;
  if (flange_sigma_m > 0 || flange_sigma_deg > 0) p.flange_pose_sigma = core::FlangePoseSigma{flange_sigma_m, flange_sigma_deg};
  core::CalibrationOptions o;  // as handeyectl solve: the flags force, the rest is chosen from the data
  if (free_intrinsics) {
    o.intrinsics.principal_point = o.intrinsics.k1 = o.intrinsics.k2 = core::IntrinsicSetting::kEstimate;
  }
  return core::calibrate(p, o);
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

Convention conv(RotationForm r, LengthUnit l, PoseDirection d, AngleUnit a = AngleUnit::kRadians,
                core::EulerConvention e = core::kIntrinsicZYX) {
  Convention c;
  c.rotation = r;
  c.length = l;
  c.direction = d;
  c.angle = a;
  c.euler = e;
  return c;
}

}  // namespace

// OpenCV-style JSON lists with quaternions w x y z in mm, written as flange_T_base: all three
// found; the principal point (5 px off the image centre) and k1 come out of the solve, which
// agrees with solving the same points directly and holds the truth within 4 sigma.
TEST(ImportFormats, OpenCvJsonListsQuaternionOrderUnitsAndDirectionDetected) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 14, 21);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("cvjson_src"), dir = fixtures::fresh_dir("cvjson_out");
  const Convention truth = conv(RotationForm::kQuaternionWxyz, LengthUnit::kMillimetres, PoseDirection::kFlangeTBase);
  fixtures::write_opencv_json(src / "handeye.json", scene, truth, o.image_width_px, o.image_height_px);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "handeye.json", dir, scene.problem.mask);
  a.flange_pose_sigma = std::make_pair(o.flange_translation_noise_m, o.flange_rotation_noise_deg);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  ASSERT_TRUE(r.outcome.chosen);
  EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
  EXPECT_GE(r.outcome.decision->margin, 3.0);
  EXPECT_EQ(r.outcome.views_written, 14);
  EXPECT_TRUE(contains(r.out, "quaternion w x y z, mm, flange_T_base")) << r.out;
  EXPECT_TRUE(contains(r.out, "margin")) << r.out;

  const Solved s = solve(dir, true);
  core::CameraModel nominal = o.camera;
  nominal.principal_point_px = {(o.image_width_px - 1) / 2.0, (o.image_height_px - 1) / 2.0};
  nominal.k1 = nominal.k2 = 0;
  const core::CalibrationResult ref =
      direct_solve(scene, nominal, true, o.flange_translation_noise_m, o.flange_rotation_noise_deg);
  EXPECT_LT(core::translation_error_m(s.flange_T_camera, ref.flange_T_camera), 0.05 * ref.stddev.translation_m.minCoeff());
  EXPECT_LT(core::rotation_error_deg(s.flange_T_camera, ref.flange_T_camera), 0.05 * ref.stddev.rotation_deg.minCoeff());
  expect_within_sigma(s, scene.true_flange_T_camera, 4.0, "opencv json");
  // The residual: at least the pixel noise, at most that and the robot's error seen at the mask
  // (per axis 0.05 mm plus 0.005 deg over the 0.45 m standoff, at f / standoff px per metre).
  const double rms = s.result["reprojection_rms_px"];
  const double robot_px = std::hypot(o.flange_translation_noise_m, o.flange_rotation_noise_deg * M_PI / 180 * o.standoff_m) *
                          o.camera.focal_length_px / o.standoff_m;
  EXPECT_GT(rms, 0.8 * o.pixel_noise_px * std::sqrt(2.0));
  EXPECT_LT(rms, 1.25 * std::hypot(o.pixel_noise_px, robot_px) * std::sqrt(2.0));
  EXPECT_NEAR(rms, ref.reprojection_rms_px, 1e-6);
  const io::Session session = io::load_session(dir);
  EXPECT_TRUE(contains(io::read_file(dir / "session.json"), "\"comment\": \"imported by handeyectl import opencv"));
  EXPECT_FALSE(session.base_T_mask.has_value());
}

// cv::FileStorage YAML (written by OpenCV itself): rotation vectors in degrees as 3 x 1 matrices,
// image points as N x 1 two-channel matrices, the camera matrix in the same file.
TEST(ImportFormats, OpenCvFileStorageRotationVectorsInDegrees) {
  auto o = fixtures::realistic_options(Plan::kTiltedViews, 12, 22);
  o.min_visible_fraction = 1.0;
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("cvfs_src"), dir = fixtures::fresh_dir("cvfs_out");
  const Convention truth = conv(RotationForm::kRotationVector, LengthUnit::kMetres, PoseDirection::kBaseTFlange, AngleUnit::kDegrees);
  fixtures::write_opencv_storage(src / "calib.yml", scene, truth, o.image_width_px, o.image_height_px);
  ASSERT_EQ(io::read_file(src / "calib.yml").rfind("%YAML:1.0", 0), 0u);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "calib.yml", dir, scene.problem.mask);
  a.flange_pose_sigma = std::make_pair(o.flange_translation_noise_m, o.flange_rotation_noise_deg);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
  EXPECT_GE(r.outcome.decision->margin, 3.0);
  EXPECT_TRUE(contains(r.out, "calib.yml: camera_matrix")) << r.out;  // the focal length came from the file
  const Solved s = solve(dir, true);
  expect_within_sigma(s, scene.true_flange_T_camera, 4.0, "opencv storage");
}

// Plain YAML per-view records, x y z + Euler angles (roll, pitch, yaw about fixed X, Y, Z) in
// degrees and millimetres.
TEST(ImportFormats, YamlRecordsWithFixedAxisEulerAnglesInDegreesAndMillimetres) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 12, 23);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("yaml_src"), dir = fixtures::fresh_dir("yaml_out");
  const Convention truth =
      conv(RotationForm::kEuler, LengthUnit::kMillimetres, PoseDirection::kBaseTFlange, AngleUnit::kDegrees, core::kFixedXYZ);
  fixtures::write_opencv_yaml_records(src / "samples.yaml", scene, truth);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "samples.yaml", dir, scene.problem.mask);
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  a.flange_pose_sigma = std::make_pair(o.flange_translation_noise_m, o.flange_rotation_noise_deg);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
  EXPECT_GE(r.outcome.decision->margin, 3.0);
  const Solved s = solve(dir, true);
  expect_within_sigma(s, scene.true_flange_T_camera, 4.0, "yaml records");
}

// Pose-only samples: easy_handeye2 holds the board's pose the tracker estimated. The points are
// reconstructed by projecting the mask, marked so, and the solve (focal length held) lands within
// a few of the directly solved result's standard deviations of the truth.
TEST(ImportFormats, EasyHandeye2SamplesAreReconstructed) {
  auto o = fixtures::realistic_options(Plan::kTiltedViews, 14, 24);
  o.camera.k1 = 0.0;  // the other tool modelled the lens: its poses are unbiased
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("eh2_src"), dir = fixtures::fresh_dir("eh2_out");
  fixtures::write_easy_handeye2(src / "cell.samples", scene, "eye_in_hand");
  cli::ImportArgs a = args_for(cli::SampleFormat::kEasyHandeye2, src / "cell.samples", dir, scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.principal_point_px = scene.true_camera.principal_point_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(r.outcome.views_reconstructed, 14);
  EXPECT_EQ(r.outcome.chosen->rotation, RotationForm::kQuaternionXyzw);
  EXPECT_EQ(r.outcome.chosen->direction, PoseDirection::kBaseTFlange);
  EXPECT_TRUE(contains(r.out, "reconstructed")) << r.out;
  EXPECT_TRUE(contains(io::read_file(dir / "session.json"), "reconstructed: points projected from the recorded target pose"));

  const Solved s = solve(dir, false, true);
  const core::CalibrationResult ref = direct_solve(scene, scene.true_camera, false);
  const double t_err = core::translation_error_m(s.flange_T_camera, scene.true_flange_T_camera);
  const double r_err = core::rotation_error_deg(s.flange_T_camera, scene.true_flange_T_camera);
  std::cout << "reconstructed: " << t_err * 1e3 << " mm, " << r_err << " deg; direct solve sigma "
            << ref.stddev.translation_m.norm() * 1e3 << " mm, " << ref.stddev.rotation_deg.norm() << " deg\n";
  EXPECT_LT(t_err, 4 * ref.stddev.translation_m.norm());
  EXPECT_LT(r_err, 4 * ref.stddev.rotation_deg.norm());
}

// calibration_type empty (as easy_handeye2's own test data): the direction is detected.
TEST(ImportFormats, EasyHandeye2WithoutCalibrationTypeDetectsTheDirection) {
  auto o = fixtures::realistic_options(Plan::kTiltedViews, 12, 25);
  o.camera.k1 = 0.0;  // the other tool modelled the lens: its poses are unbiased
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("eh2e_src"), dir = fixtures::fresh_dir("eh2e_out");
  fixtures::write_easy_handeye2(src / "cell.samples", scene, "");
  cli::ImportArgs a = args_for(cli::SampleFormat::kEasyHandeye2, src / "cell.samples", dir, scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.principal_point_px = scene.true_camera.principal_point_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(r.outcome.chosen->direction, PoseDirection::kBaseTFlange);
  EXPECT_GE(r.outcome.decision->margin, 3.0);
  EXPECT_TRUE(contains(r.out, "calibration_type is empty")) << r.out;
  // This eye-in-hand cell saved as eye_on_base (the camera said to be fixed in the cell) is
  // contradicted by its data and refused naming the set-up that reads it (eye-to-hand files:
  // tests/cli/import_eye_to_hand_test.cpp).
  fixtures::write_easy_handeye2(src / "eob.samples", scene, "eye_on_base");
  a.source = src / "eob.samples";
  a.directory = fixtures::fresh_dir("eh2e_out2");
  const Imported e = run(a);
  EXPECT_EQ(e.outcome.exit_status, cli::kExitDataError);
  EXPECT_TRUE(contains(e.err, "read as eye_to_hand")) << e.err;
  EXPECT_TRUE(contains(e.err, "--setup eye_in_hand")) << e.err;
  EXPECT_FALSE(fs::exists(a.directory / "session.json"));
}

// MoveIt Calibration states everything: one reading, reported with what the others leave; an
// eye-to-hand data set (camera fixed, mask on the flange) contradicts it and is refused.
TEST(ImportFormats, MoveItSamplesEyeInHandImportedEyeToHandRefused) {
  auto o = fixtures::realistic_options(Plan::kTiltedViews, 12, 26);
  o.camera.k1 = 0.0;  // the other tool modelled the lens: its poses are unbiased
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("moveit_src");
  std::vector<core::Pose> eff, obj, eff_eth, obj_eth;
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    eff.push_back(scene.problem.views[k].base_T_flange);
    obj.push_back(fixtures::estimated_camera_T_mask(scene, k));
    // The same motions as an eye-to-hand cell: base_T_flange' = base_T_flange^-1 carries the mask
    // (flange_T_mask = base_T_mask) in front of a camera fixed at base_T_camera = flange_T_camera.
    eff_eth.push_back(scene.problem.views[k].base_T_flange.inverse());
    obj_eth.push_back(obj.back());
  }
  fixtures::write_moveit(src / "samples.yaml", eff, obj);
  fixtures::write_moveit(src / "eth.yaml", eff_eth, obj_eth);
  cli::ImportArgs a = args_for(cli::SampleFormat::kMoveIt, src / "samples.yaml", fixtures::fresh_dir("moveit_out"), scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.principal_point_px = scene.true_camera.principal_point_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported r = run(a);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(r.outcome.decision->runner_up, -1);
  EXPECT_TRUE(contains(r.out, "[stated by the format]")) << r.out;
  EXPECT_TRUE(contains(r.out, "excluded by the format or flags")) << r.out;
  const Solved s = solve(a.directory, false, true);
  EXPECT_LT(core::rotation_error_deg(s.flange_T_camera, scene.true_flange_T_camera), 0.1);

  a.source = src / "eth.yaml";
  a.directory = fixtures::fresh_dir("moveit_eth_out");
  const Imported e = run(a);
  EXPECT_EQ(e.outcome.exit_status, cli::kExitDataError);
  EXPECT_EQ(e.outcome.decision->verdict, DetectionVerdict::kContradicted);
  EXPECT_TRUE(contains(e.err, "eye-to-hand")) << e.err;
  EXPECT_FALSE(fs::exists(a.directory / "session.json"));
}

// ViSP: pose_fPe_N.yaml with rendered image-N.png, detected at import; where only pose_cPo_N.yaml
// is there, the view is reconstructed.
TEST(ImportFormats, VispPosesWithImagesAndWithRecordedCameraPoses) {
  const auto o = fixtures::image_scene_options(10, 27);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("visp_src"), dir = fixtures::fresh_dir("visp_out");
  fixtures::render_views(scene, o.image_width_px, o.image_height_px, src,
                         [](std::size_t k) { return "image-" + std::to_string(k + 1) + ".png"; });
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    fixtures::write_visp_pose(src / ("pose_fPe_" + std::to_string(k + 1) + ".yaml"), scene.problem.views[k].base_T_flange);
  }
  cli::ImportArgs va = args_for(cli::SampleFormat::kVisp, src, dir, scene.problem.mask, "modified_circle_grid");
  va.flange_pose_sigma = std::make_pair(o.flange_translation_noise_m, o.flange_rotation_noise_deg);
  const Imported r = run(va);
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(r.outcome.views_written, 10);
  EXPECT_EQ(r.outcome.chosen->rotation, RotationForm::kRotationVector);
  EXPECT_TRUE(contains(r.out, "points detected at import") || contains(io::read_file(dir / "session.json"), "points detected at import"));
  const Solved s = solve(dir, true);
  expect_within_sigma(s, scene.true_flange_T_camera, 4.0, "visp images");
  // Copied, and the session names the copies.
  const io::Session session = io::load_session(dir);
  ASSERT_TRUE(session.views.front().image);
  EXPECT_EQ(session.views.front().image->parent_path().parent_path(), dir);
  EXPECT_TRUE(fs::exists(*session.views.front().image));

  // Only the recorded camera poses: reconstructed.
  const fs::path src2 = fixtures::fresh_dir("visp_cpo_src");
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    fixtures::write_visp_pose(src2 / ("pose_fPe_" + std::to_string(k + 1) + ".yaml"), scene.problem.views[k].base_T_flange);
    const core::Pose cTo = (scene.true_base_T_flange[k] * scene.true_flange_T_camera).inverse() * scene.true_base_T_mask;
    fixtures::write_visp_pose(src2 / ("pose_cPo_" + std::to_string(k + 1) + ".yaml"), cTo);
  }
  cli::ImportArgs a = args_for(cli::SampleFormat::kVisp, src2, fixtures::fresh_dir("visp_cpo_out"), scene.problem.mask);
  a.focal_length_px = scene.true_camera.focal_length_px;
  a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
  const Imported c = run(a);
  ASSERT_EQ(c.outcome.exit_status, 0) << c.err;
  EXPECT_EQ(c.outcome.views_reconstructed, 10);
}

// A directory of 4 x 4 matrices (mm, flange_T_base) beside numbered images.
TEST(ImportFormats, MatrixFilesBesideImages) {
  const auto o = fixtures::image_scene_options(9, 28);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("mat_src"), dir = fixtures::fresh_dir("mat_out");
  fixtures::render_views(scene, o.image_width_px, o.image_height_px, src,
                         [](std::size_t k) { return "frame_" + std::to_string(k) + ".png"; });
  const Convention truth = conv(RotationForm::kMatrix, LengthUnit::kMillimetres, PoseDirection::kFlangeTBase);
  for (std::size_t k = 0; k < scene.problem.views.size(); ++k) {
    const fixtures::Encoded e = fixtures::encode(scene.problem.views[k].base_T_flange, truth);
    std::ofstream f(src / ("pose_" + std::to_string(k) + ".txt"));
    f.precision(12);
    for (int row = 0; row < 3; ++row) {
      f << e.rotation[3 * row] << " " << e.rotation[3 * row + 1] << " " << e.rotation[3 * row + 2] << " " << e.translation[row] << "\n";
    }
    f << "0 0 0 1\n";
  }
  std::ofstream(src / "K.txt") << "900 0 400\n0 900 300\n0 0 1\n";  // no image numbered like it: ignored
  const Imported r = run(args_for(cli::SampleFormat::kMatrices, src, dir, scene.problem.mask, "modified_circle_grid"));
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
  EXPECT_GE(r.outcome.decision->margin, 3.0);
  EXPECT_TRUE(contains(r.out, "ignored K.txt")) << r.out;
}

// CSV without a header (quaternion order detected) and with one naming the columns (stated).
TEST(ImportFormats, CsvWithAnImageColumn) {
  const auto o = fixtures::image_scene_options(9, 29);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("csv_src");
  const auto images = fixtures::render_views(scene, o.image_width_px, o.image_height_px, src,
                                             [](std::size_t k) { return "shot" + std::to_string(k) + ".png"; });
  const Convention truth = conv(RotationForm::kQuaternionWxyz, LengthUnit::kMetres, PoseDirection::kBaseTFlange);
  std::ofstream bare(src / "poses.csv"), named(src / "named.csv");
  bare.precision(12);
  named.precision(12);
  named << "x,y,z,qx,qy,qz,qw,image\n";
  for (std::size_t k = 0; k < images.size(); ++k) {
    const fixtures::Encoded e = fixtures::encode(scene.problem.views[k].base_T_flange, truth);
    const auto& q = e.rotation;  // w x y z
    bare << e.translation.x() << "," << e.translation.y() << "," << e.translation.z() << "," << q[0] << "," << q[1] << ","
         << q[2] << "," << q[3] << "," << images[k].filename().string() << "\n";
    named << e.translation.x() << "," << e.translation.y() << "," << e.translation.z() << "," << q[1] << "," << q[2] << ","
          << q[3] << "," << q[0] << "," << images[k].filename().string() << "\n";
  }
  bare.close();
  named.close();
  const Imported r = run(args_for(cli::SampleFormat::kCsv, src / "poses.csv", fixtures::fresh_dir("csv_out"), scene.problem.mask,
                                  "modified_circle_grid"));
  ASSERT_EQ(r.outcome.exit_status, 0) << r.err;
  EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
  const Imported n = run(args_for(cli::SampleFormat::kCsv, src / "named.csv", fixtures::fresh_dir("csv_out2"), scene.problem.mask,
                                  "modified_circle_grid"));
  ASSERT_EQ(n.outcome.exit_status, 0) << n.err;
  EXPECT_EQ(n.outcome.chosen->rotation, RotationForm::kQuaternionXyzw);
  EXPECT_TRUE(contains(n.out, "the header names the quaternion columns")) << n.out;
}

// The flange never rotates: refused with both readings' figures and the flag that decides; with
// the flag given the import goes through.
TEST(ImportFormats, PureTranslationsRefusedWithBothFiguresUntilTheFlagDecides) {
  const auto o = fixtures::realistic_options(Plan::kTranslations, 12, 30);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("trans_src"), dir = fixtures::fresh_dir("trans_out");
  fixtures::write_opencv_json(src / "t.json", scene, conv(RotationForm::kQuaternionXyzw, LengthUnit::kMetres, PoseDirection::kBaseTFlange),
                              o.image_width_px, o.image_height_px);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "t.json", dir, scene.problem.mask);
  a.focal_length_px = o.camera.focal_length_px;
  const Imported r = run(a);
  EXPECT_EQ(r.outcome.exit_status, cli::kExitDataError);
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
  EXPECT_TRUE(contains(f.out, "flange_T_camera's translation cannot be checked")) << f.out;
}

TEST(ImportFormats, TwoViewsAreRefusedWithBothFigures) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 2, 31);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("two_src"), dir = fixtures::fresh_dir("two_out");
  fixtures::write_opencv_json(src / "t.json", scene, conv(RotationForm::kQuaternionXyzw, LengthUnit::kMetres, PoseDirection::kBaseTFlange),
                              o.image_width_px, o.image_height_px);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "t.json", dir, scene.problem.mask);
  a.focal_length_px = o.camera.focal_length_px;
  const Imported r = run(a);
  EXPECT_EQ(r.outcome.exit_status, cli::kExitDataError);
  EXPECT_TRUE(contains(r.err, "ambiguous")) << r.err;
  EXPECT_TRUE(contains(r.err, "over 2 views")) << r.err;
}

// Eye-to-hand samples (camera fixed 0.9 m above the table, mask on the flange) fit eye-in-hand
// with the poses inverted just as well; only the sizes tell, and the import refuses them unless
// the direction is given.
TEST(ImportFormats, EyeToHandSamplesAreRefusedByTheirProportions) {
  const core::Pose base_T_camera = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI), Eigen::Vector3d(0.5, 0.0, 0.9));
  const core::Pose flange_T_mask = core::make_pose(core::axis_rotation(core::Axis::kZ, 0.2), Eigen::Vector3d(0.02, -0.01, 0.03));
  core::SyntheticScene scene;
  scene.problem.mask = {core::MaskType::kDotGrid, 10, 10, 0.02};
  scene.problem.camera = core::SyntheticSceneOptions::default_camera();
  std::mt19937_64 rng(45);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  std::normal_distribution<double> gauss(0.0, 0.3);
  const Eigen::Vector3d centre(0.09, 0.09, 0.0);
  for (int k = 0; k < 12; ++k) {
    const Eigen::Matrix3d R = core::axis_rotation(core::Axis::kZ, 0.4 * uni(rng)) * core::axis_rotation(core::Axis::kX, 0.5 * uni(rng)) *
                              core::axis_rotation(core::Axis::kY, 0.5 * uni(rng));
    const Eigen::Vector3d at(0.05 * uni(rng), 0.05 * uni(rng), 0.45 + 0.05 * uni(rng));
    const core::Pose camera_T_mask = core::make_pose(R, at - R * centre);
    core::View v;
    v.base_T_flange = base_T_camera * camera_T_mask * flange_T_mask.inverse();
    for (int row = 0; row < 10; ++row) {
      for (int col = 0; col < 10; ++col) {
        const Eigen::Vector2d px = scene.problem.camera.project(camera_T_mask * scene.problem.mask.point_m(row, col));
        v.points.push_back({row, col, px + Eigen::Vector2d(gauss(rng), gauss(rng))});
      }
    }
    scene.problem.views.push_back(v);
  }
  const fs::path src = fixtures::fresh_dir("eth_src"), dir = fixtures::fresh_dir("eth_out");
  fixtures::write_opencv_json(src / "eth.json", scene, conv(RotationForm::kQuaternionXyzw, LengthUnit::kMetres, PoseDirection::kBaseTFlange),
                              1280, 1024);
  cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "eth.json", dir, scene.problem.mask);
  a.focal_length_px = scene.problem.camera.focal_length_px;
  const Imported r = run(a);
  EXPECT_EQ(r.outcome.exit_status, cli::kExitDataError);
  ASSERT_TRUE(r.outcome.decision);
  EXPECT_EQ(r.outcome.decision->best().conventions.front().direction, PoseDirection::kFlangeTBase);
  EXPECT_TRUE(contains(r.err, "eye-to-hand")) << r.err;
  EXPECT_TRUE(contains(r.err, "--inverse-poses")) << r.err;
  EXPECT_TRUE(fs::is_empty(dir));
  a.forced.direction = PoseDirection::kFlangeTBase;
  const Imported f = run(a);
  EXPECT_EQ(f.outcome.exit_status, 0) << f.err;
  EXPECT_TRUE(contains(f.out, "warning: this reading puts the camera")) << f.out;
}

// What the docs say of reconstructed views: 9 exact projections of one recorded pose carry 6
// numbers, not 18, so a solve taking their coordinates as independent would report stddevs about
// sqrt(3) too small; the solver's per-view flange pose corrections take up exactly such a per-view
// disagreement (its variance estimated from the data), and its stddevs then cover the error. Over
// 20 seeded scenes (tracker poses from 0.3 px of pixel noise, no robot error) the errors in units
// of the reported sigma have an RMS near 1 and cover 2 sigma at about the rate a normal law gives.
// Fewer scenes under HANDEYE_TRIAL_FRACTION (tests/support/trials.hpp): the bounds, stated at 20,
// keep their distance from the normal law's figures in units of its sampling stddev (x sqrt(20 / scenes)).
TEST(ImportFormats, ReconstructedViewsStandardDeviationsCoverTheError) {
  const int scenes = handeye::test::trials(20, 5);
  const double wide = handeye::test::widening(20, scenes);
  double z2 = 0.0;
  int within = 0, n = 0;
  for (std::uint64_t seed = 200; seed < 200 + static_cast<std::uint64_t>(scenes); ++seed) {
    auto o = fixtures::realistic_options(Plan::kTiltedViews, 14, seed);
    o.camera.k1 = 0.0;
    o.flange_translation_noise_m = 0.0;
    o.flange_rotation_noise_deg = 0.0;
    const core::SyntheticScene scene = core::make_synthetic_scene(o);
    const fs::path src = fixtures::fresh_dir("cov_src"), dir = fixtures::fresh_dir("cov_out");
    fixtures::write_easy_handeye2(src / "c.samples", scene, "eye_in_hand");
    cli::ImportArgs a = args_for(cli::SampleFormat::kEasyHandeye2, src / "c.samples", dir, scene.problem.mask);
    a.focal_length_px = scene.true_camera.focal_length_px;
    a.principal_point_px = scene.true_camera.principal_point_px;
    a.image_size_px = std::make_pair(o.image_width_px, o.image_height_px);
    ASSERT_EQ(run(a).outcome.exit_status, 0);
    const Solved s = solve(dir, false, true);
    const Eigen::Vector3d dt = s.flange_T_camera.translation() - scene.true_flange_T_camera.translation();
    const Eigen::Vector3d dr = core::matrix_to_rotation_vector(s.flange_T_camera.linear() *
                                                               scene.true_flange_T_camera.linear().transpose()) * 180.0 / M_PI;
    for (int i = 0; i < 3; ++i) {
      for (const double z : {dt[i] / s.sd_translation_m[i], dr[i] / s.sd_rotation_deg[i]}) {
        z2 += z * z;
        within += std::abs(z) < 2.0;
        ++n;
      }
    }
  }
  const double rms = std::sqrt(z2 / n);
  std::cout << "reconstructed views: RMS error / sigma " << rms << ", within 2 sigma " << within << " of " << n << "\n";
  EXPECT_GT(rms, 1 - 0.25 * wide);
  EXPECT_LT(rms, 1 + 0.35 * wide);
  // A normal law puts 95.4 % within 2 sigma; the full test allows 0.88 of n.
  EXPECT_GE(within, static_cast<int>((0.954 - 0.074 * wide) * n));
}

// Every rotation form through a file: OpenCV JSON lists written in each (rotation vector and the
// 12 Euler orders in radians and degrees, both quaternion orders, both matrix layouts), with the
// units and direction varied, are read back as written. Under HANDEYE_TRIAL_FRACTION
// (tests/support/trials.hpp) a part of the 30 forms, spread over the list, each checked in full.
TEST(ImportFormats, OpenCvJsonInEveryRotationForm) {
  const auto o = fixtures::realistic_options(Plan::kTiltedViews, 10, 32);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const fs::path src = fixtures::fresh_dir("every_src");
  std::vector<Convention> forms;
  for (int arity : {3, 4, 9}) {
    for (const Convention& c : candidate_conventions(arity, false)) {
      if (c.length == LengthUnit::kMetres && c.direction == PoseDirection::kBaseTFlange) forms.push_back(c);
    }
  }
  ASSERT_EQ(forms.size(), 30u);
  std::vector<std::size_t> every(forms.size());
  for (std::size_t i = 0; i < every.size(); ++i) every[i] = i;
  for (const std::size_t i : handeye::test::spread(every, handeye::test::trials(30, 6))) {
    Convention truth = forms[i];
    truth.length = i % 2 ? LengthUnit::kMillimetres : LengthUnit::kMetres;
    truth.direction = i % 3 ? PoseDirection::kBaseTFlange : PoseDirection::kFlangeTBase;
    fixtures::write_opencv_json(src / "p.json", scene, truth, o.image_width_px, o.image_height_px);
    cli::ImportArgs a = args_for(cli::SampleFormat::kOpenCv, src / "p.json", fixtures::fresh_dir("every_out"), scene.problem.mask);
    a.focal_length_px = o.camera.focal_length_px;
    const Imported r = run(a);
    ASSERT_EQ(r.outcome.exit_status, 0) << truth.describe() << ": " << r.err;
    EXPECT_EQ(*r.outcome.chosen, truth) << r.out;
    EXPECT_GE(r.outcome.decision->margin, 3.0) << truth.describe();
    const io::Session s = io::load_session(a.directory);
    for (std::size_t k = 0; k < s.views.size(); ++k) {
      EXPECT_LT(core::rotation_error_deg(s.views[k].base_T_flange, scene.problem.views[k].base_T_flange), 1e-9);
      EXPECT_LT(core::translation_error_m(s.views[k].base_T_flange, scene.problem.views[k].base_T_flange), 1e-12);
    }
  }
}
