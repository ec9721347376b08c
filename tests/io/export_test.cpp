// The exports read back by each ecosystem's own reader: OpenCV's cv::FileStorage (and its
// projectPoints with the exported intrinsics), yaml-cpp for the ROS file, tinyxml2 for URDF. The
// expected values come from the result itself (pose, stddevs, covariance) and from core's camera
// model, never from the export code.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <tinyxml2.h>
#include <yaml-cpp/yaml.h>

#include <random>
#include <sstream>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/export.hpp"
#include "handeye/io/session.hpp"

using namespace handeye;

namespace {

constexpr double kDeg = M_PI / 180.0;

// A real solve of a synthetic scene whose camera has non-square pixels (fx != fy), principal
// point and distortion estimated, written as handeye-result/1 with its image size.
std::string solved_result_json() {
  core::SyntheticSceneOptions o;
  o.num_views = 10;
  o.seed = 7;
  o.camera.pixel_size_m = Eigen::Vector2d(5.0e-6, 5.3e-6);
  const core::SyntheticScene s = core::make_synthetic_scene(o);
  core::CalibrationOptions opt;
  opt.intrinsics.principal_point = core::IntrinsicSetting::kEstimate;
  opt.intrinsics.k1 = opt.intrinsics.k2 = core::IntrinsicSetting::kEstimate;
  const core::CalibrationResult r = core::calibrate(s.problem, opt);
  io::ResultContext ctx;
  ctx.image_width_px = o.image_width_px;
  ctx.image_height_px = o.image_height_px;
  return io::result_to_json(r, ctx);
}

io::ExportFrames cell_frames() {
  io::ExportFrames f;
  f.base = "ur_base_link";
  f.flange = "tool0";
  f.camera = "wrist_camera_optical_frame";
  f.mask = "calib_board";
  return f;
}

// Independent of core::rotation: R = Rz(yaw) Ry(pitch) Rx(roll), as URDF defines rpy.
Eigen::Matrix3d urdf_rpy(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

std::vector<double> numbers(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> v;
  for (double x; in >> x;) v.push_back(x);
  return v;
}

}  // namespace

TEST(Exports, OpenCvFileStorageReadsThePoseTheIntrinsicsAndTheCovariance) {
  const std::string text = solved_result_json();
  io::StoredResult r = io::parse_result(text, "result.json");
  r.camera.k1 = -0.21;  // a real lens's barrel distortion, to check the mapping onto OpenCV's model
  r.camera.k2 = 0.07;
  ASSERT_TRUE(r.camera.pixel_size_m.has_value());
  ASSERT_TRUE(r.flange_T_camera_covariance.has_value());
  const std::string yaml = io::to_opencv_yaml(r, cell_frames());

  cv::FileStorage fs(yaml, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  ASSERT_TRUE(fs.isOpened()) << yaml;
  cv::Mat T, K, dist, cov, sdt, sdr;
  fs["flange_T_camera"] >> T;
  fs["camera_matrix"] >> K;
  fs["dist_coeffs"] >> dist;
  fs["flange_T_camera_covariance"] >> cov;
  fs["stddev_translation_m"] >> sdt;
  fs["stddev_rotation_deg"] >> sdr;
  ASSERT_EQ(T.rows, 4);
  ASSERT_EQ(K.rows, 3);
  ASSERT_EQ(dist.total(), 5u);
  ASSERT_EQ(cov.rows, 6);
  ASSERT_EQ(cov.cols, 6);
  EXPECT_EQ(static_cast<int>(fs["image_width"]), 1280);
  EXPECT_EQ(static_cast<int>(fs["image_height"]), 1024);
  EXPECT_EQ(static_cast<std::string>(fs["flange_frame"]), "tool0");
  EXPECT_EQ(static_cast<std::string>(fs["camera_frame"]), "wrist_camera_optical_frame");
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(T.at<double>(i, j), r.flange_T_camera.matrix()(i, j), 1e-12);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(cov.at<double>(i, j), (*r.flange_T_camera_covariance)(i, j), 1e-15 + 1e-12 * std::abs(cov.at<double>(i, j)));
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(sdt.at<double>(a), r.stddev.translation_m[a], 1e-15);
    EXPECT_NEAR(sdr.at<double>(a), r.stddev.rotation_deg[a], 1e-12);
    // The covariance's diagonal is the stddevs squared (translation first, rotation in rad).
    EXPECT_NEAR(std::sqrt(cov.at<double>(a, a)), r.stddev.translation_m[a], 1e-9 * r.stddev.translation_m[a]);
    EXPECT_NEAR(std::sqrt(cov.at<double>(a + 3, a + 3)), r.stddev.rotation_deg[a] * kDeg, 1e-9 * r.stddev.rotation_deg[a]);
  }
  EXPECT_NE(K.at<double>(0, 0), K.at<double>(1, 1));  // non-square pixels reach fx
  // OpenCV projects with the exported intrinsics exactly as core's camera model does.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.35, 0.35), z(0.3, 1.2);
  std::vector<cv::Point3d> pts;
  std::vector<Eigen::Vector2d> expected;
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d p(u(rng) * 0.8, u(rng) * 0.6, 1.0);
    const Eigen::Vector3d pc = p * z(rng);
    pts.emplace_back(pc.x(), pc.y(), pc.z());
    expected.push_back(r.camera.project(pc));
  }
  std::vector<cv::Point2d> projected;
  cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, dist, projected);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR(projected[i].x, expected[i].x(), 1e-6) << i;
    EXPECT_NEAR(projected[i].y, expected[i].y(), 1e-6) << i;
  }
}

TEST(Exports, RosYamlReadByYamlCppHasThePoseFrameNamesAndACovarianceBlock) {
  const io::StoredResult r = io::parse_result(solved_result_json(), "result.json");
  const YAML::Node y = YAML::Load(io::to_ros_yaml(r, cell_frames()));
  EXPECT_TRUE(y["parameters"]["eye_on_hand"].as<bool>());
  EXPECT_EQ(y["parameters"]["robot_base_frame"].as<std::string>(), "ur_base_link");
  EXPECT_EQ(y["parameters"]["robot_effector_frame"].as<std::string>(), "tool0");
  EXPECT_EQ(y["parameters"]["tracking_base_frame"].as<std::string>(), "wrist_camera_optical_frame");
  EXPECT_EQ(y["parameters"]["tracking_marker_frame"].as<std::string>(), "calib_board");
  const YAML::Node t = y["transformation"];
  const Eigen::Quaterniond q(t["qw"].as<double>(), t["qx"].as<double>(), t["qy"].as<double>(), t["qz"].as<double>());
  EXPECT_NEAR(q.norm(), 1.0, 1e-12);
  EXPECT_LT(core::rotation_angle_between(q.toRotationMatrix(), r.flange_T_camera.linear()), 1e-12);
  EXPECT_NEAR(t["x"].as<double>(), r.flange_T_camera.translation().x(), 1e-14);
  EXPECT_NEAR(t["y"].as<double>(), r.flange_T_camera.translation().y(), 1e-14);
  EXPECT_NEAR(t["z"].as<double>(), r.flange_T_camera.translation().z(), 1e-14);
  const auto cov = y["covariance"].as<std::vector<double>>();
  ASSERT_EQ(cov.size(), 36u);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      EXPECT_NEAR(cov[static_cast<std::size_t>(6 * i + j)], (*r.flange_T_camera_covariance)(i, j),
                  1e-12 * std::abs((*r.flange_T_camera_covariance)(i, j)) + 1e-20);
    }
  // Correlations exist: the full covariance is carried, not a diagonal made from the stddevs.
  double off = 0;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) off += i == j ? 0 : std::abs(cov[static_cast<std::size_t>(6 * i + j)]);
  EXPECT_GT(off, 0.0);
  const auto sdt = y["stddev"]["translation_m"].as<std::vector<double>>();
  ASSERT_EQ(sdt.size(), 3u);
  EXPECT_NEAR(sdt[2], r.stddev.translation_m.z(), 1e-15);
}

TEST(Exports, WithoutACovarianceTheRosBlockIsTheDiagonalOfTheStddevsAndSaysSo) {
  nlohmann::json older = nlohmann::json::parse(solved_result_json());  // a result file written before covariance was
  older.erase("covariance");
  const io::StoredResult r = io::parse_result(older.dump(), "result.json");
  ASSERT_FALSE(r.flange_T_camera_covariance.has_value());
  const std::string text = io::to_ros_yaml(r);
  EXPECT_NE(text.find("diagonal only"), std::string::npos) << text;
  const auto cov = YAML::Load(text)["covariance"].as<std::vector<double>>();
  ASSERT_EQ(cov.size(), 36u);
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) {
      const double expected = i != j ? 0.0 : i < 3 ? std::pow(r.stddev.translation_m[i], 2) : std::pow(r.stddev.rotation_deg[i - 3] * kDeg, 2);
      EXPECT_NEAR(cov[static_cast<std::size_t>(6 * i + j)], expected, 1e-13 * expected) << i << "," << j;  // 15 digits written
    }
  }
}

TEST(Exports, UrdfReadByAnXmlParserHasTheJointBetweenTheConfiguredLinks) {
  const io::StoredResult r = io::parse_result(solved_result_json(), "result.json");
  const std::string urdf = io::to_urdf(r, cell_frames());
  tinyxml2::XMLDocument doc;
  ASSERT_EQ(doc.Parse(urdf.c_str()), tinyxml2::XML_SUCCESS) << urdf;
  const tinyxml2::XMLElement* robot = doc.FirstChildElement("robot");
  ASSERT_NE(robot, nullptr);
  std::vector<std::string> links;
  for (auto* l = robot->FirstChildElement("link"); l; l = l->NextSiblingElement("link")) links.push_back(l->Attribute("name"));
  EXPECT_EQ(links, (std::vector<std::string>{"tool0", "wrist_camera_optical_frame"}));
  const tinyxml2::XMLElement* joint = robot->FirstChildElement("joint");
  ASSERT_NE(joint, nullptr);
  EXPECT_STREQ(joint->Attribute("type"), "fixed");
  EXPECT_STREQ(joint->FirstChildElement("parent")->Attribute("link"), "tool0");
  EXPECT_STREQ(joint->FirstChildElement("child")->Attribute("link"), "wrist_camera_optical_frame");
  const auto xyz = numbers(joint->FirstChildElement("origin")->Attribute("xyz"));
  const auto rpy = numbers(joint->FirstChildElement("origin")->Attribute("rpy"));
  ASSERT_EQ(xyz.size(), 3u);
  ASSERT_EQ(rpy.size(), 3u);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(xyz[static_cast<std::size_t>(a)], r.flange_T_camera.translation()[a], 1e-15);
  EXPECT_LT(core::rotation_angle_between(urdf_rpy(rpy[0], rpy[1], rpy[2]), r.flange_T_camera.linear()), 1e-12);
  // URDF has no place for the uncertainty: a comment carries the stddevs, in mm and deg.
  bool found = false;
  for (const tinyxml2::XMLNode* n = doc.FirstChild(); n; n = n->NextSibling()) {
    if (n->ToComment() && std::string(n->Value()).find("standard deviations") != std::string::npos) {
      const std::string c = n->Value();
      char mm[32];
      std::snprintf(mm, sizeof mm, "%.4f", r.stddev.translation_m.x() * 1e3);
      EXPECT_NE(c.find(mm), std::string::npos) << c;
      found = true;
    }
  }
  EXPECT_TRUE(found) << urdf;
}

TEST(Exports, FrameNamesOutsideTheCommonSetAreRefusedWithTheReason) {
  EXPECT_EQ(io::frame_name_problem("tool0"), "");
  EXPECT_EQ(io::frame_name_problem("ns/camera_optical.frame-1"), "");
  EXPECT_NE(io::frame_name_problem(""), "");
  EXPECT_NE(io::frame_name_problem("/tool0").find("'/'"), std::string::npos);
  EXPECT_NE(io::frame_name_problem("tool 0").find("letters"), std::string::npos);
  EXPECT_NE(io::frame_name_problem("a\"b"), "");
  EXPECT_NE(io::frame_name_problem(std::string(101, 'a')), "");
}

TEST(Exports, JsonIsTheStoredTextAndAMalformedResultNamesTheFile) {
  const std::string text = solved_result_json();
  EXPECT_EQ(io::export_result(text, "state/result.json", io::ExportFormat::kJson), text);
  try {
    (void)io::export_result("{\"format\": \"handeye-result/1\"}", "state/result.json", io::ExportFormat::kRos);
    FAIL() << "a result without flange_T_camera was exported";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("state/result.json: flange_T_camera"), std::string::npos) << e.what();
  }
  EXPECT_EQ(io::default_export_name(io::ExportFormat::kRos), "flange_T_camera.yaml");
  EXPECT_NE(io::default_export_name(io::ExportFormat::kOpenCv), io::default_export_name(io::ExportFormat::kRos));
}

// Eye-to-hand (issue 13): the camera hangs from the base. Every export carries base_T_camera with
// the base frame as its parent, and the ROS file says eye_on_hand: false.
namespace {

io::StoredResult eye_to_hand_result() {
  nlohmann::json j = nlohmann::json::parse(solved_result_json());
  // The same numbers under the eye_to_hand names: base_T_camera is a pose a metre from the base.
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();
  base_T_camera.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, -1.0, 0.4).normalized()).toRotationMatrix();
  base_T_camera.translation() = Eigen::Vector3d(0.9, -0.25, 1.1);
  const Eigen::Quaterniond q(base_T_camera.linear());
  j["setup"] = "eye_to_hand";
  j["base_T_camera"] = {{"translation_m", {0.9, -0.25, 1.1}}, {"quaternion_xyzw", {q.x(), q.y(), q.z(), q.w()}}};
  j.erase("flange_T_camera");
  j["flange_T_mask"] = j["base_T_mask"];
  j.erase("base_T_mask");
  j["covariance"]["base_T_camera"] = j["covariance"]["flange_T_camera"];
  j["covariance"].erase("flange_T_camera");
  j["stages"]["linear"]["base_T_camera"] = j["stages"]["linear"]["flange_T_camera"];
  j["stages"]["linear"]["flange_T_mask"] = j["stages"]["linear"]["base_T_mask"];
  j["stages"]["linear"].erase("flange_T_camera");
  j["stages"]["linear"].erase("base_T_mask");
  io::StoredResult r = io::parse_result(j.dump(), "result.json");
  EXPECT_EQ(r.setup, core::Setup::kEyeToHand);
  EXPECT_LT((r.flange_T_camera.matrix() - base_T_camera.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  return r;
}

}  // namespace

TEST(ExportsEyeToHand, RosSaysEyeOnBaseAndCarriesBaseTCameraFromTheBaseFrame) {
  const io::StoredResult r = eye_to_hand_result();
  const YAML::Node y = YAML::Load(io::to_ros_yaml(r, cell_frames()));
  EXPECT_FALSE(y["parameters"]["eye_on_hand"].as<bool>());
  EXPECT_EQ(y["parameters"]["robot_base_frame"].as<std::string>(), "ur_base_link");
  EXPECT_EQ(y["parameters"]["robot_effector_frame"].as<std::string>(), "tool0");
  EXPECT_EQ(y["parameters"]["tracking_base_frame"].as<std::string>(), "wrist_camera_optical_frame");
  EXPECT_EQ(y["parameters"]["tracking_marker_frame"].as<std::string>(), "calib_board");
  const YAML::Node t = y["transformation"];
  const Eigen::Quaterniond q(t["qw"].as<double>(), t["qx"].as<double>(), t["qy"].as<double>(), t["qz"].as<double>());
  EXPECT_LT(core::rotation_angle_between(q.toRotationMatrix(), r.flange_T_camera.linear()), 1e-12);
  EXPECT_NEAR(t["x"].as<double>(), 0.9, 1e-14);
  EXPECT_NEAR(t["y"].as<double>(), -0.25, 1e-14);
  EXPECT_NEAR(t["z"].as<double>(), 1.1, 1e-14);
  ASSERT_EQ(y["covariance"].as<std::vector<double>>().size(), 36u);
  EXPECT_NEAR(y["covariance"].as<std::vector<double>>()[0], (*r.flange_T_camera_covariance)(0, 0), 1e-12 * (*r.flange_T_camera_covariance)(0, 0));
}

TEST(ExportsEyeToHand, UrdfJoinsTheCameraToTheBaseLink) {
  const io::StoredResult r = eye_to_hand_result();
  const std::string urdf = io::to_urdf(r, cell_frames());
  tinyxml2::XMLDocument doc;
  ASSERT_EQ(doc.Parse(urdf.c_str()), tinyxml2::XML_SUCCESS) << urdf;
  const tinyxml2::XMLElement* robot = doc.FirstChildElement("robot");
  ASSERT_NE(robot, nullptr);
  std::vector<std::string> links;
  for (auto* l = robot->FirstChildElement("link"); l; l = l->NextSiblingElement("link")) links.push_back(l->Attribute("name"));
  EXPECT_EQ(links, (std::vector<std::string>{"ur_base_link", "wrist_camera_optical_frame"}));
  const tinyxml2::XMLElement* joint = robot->FirstChildElement("joint");
  ASSERT_NE(joint, nullptr);
  EXPECT_STREQ(joint->FirstChildElement("parent")->Attribute("link"), "ur_base_link");
  EXPECT_STREQ(joint->FirstChildElement("child")->Attribute("link"), "wrist_camera_optical_frame");
  const auto xyz = numbers(joint->FirstChildElement("origin")->Attribute("xyz"));
  const auto rpy = numbers(joint->FirstChildElement("origin")->Attribute("rpy"));
  ASSERT_EQ(xyz.size(), 3u);
  ASSERT_EQ(rpy.size(), 3u);
  EXPECT_NEAR(xyz[0], 0.9, 1e-15);
  EXPECT_NEAR(xyz[2], 1.1, 1e-15);
  EXPECT_LT(core::rotation_angle_between(urdf_rpy(rpy[0], rpy[1], rpy[2]), r.flange_T_camera.linear()), 1e-12);
  EXPECT_NE(urdf.find("base_T_camera from handeye"), std::string::npos) << urdf;
}

TEST(ExportsEyeToHand, OpenCvCarriesBaseTCameraAndTheBaseFrame) {
  const io::StoredResult r = eye_to_hand_result();
  const std::string yaml = io::to_opencv_yaml(r, cell_frames());
  cv::FileStorage fs(yaml, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  ASSERT_TRUE(fs.isOpened()) << yaml;
  EXPECT_EQ(static_cast<std::string>(fs["setup"]), "eye_to_hand");
  EXPECT_EQ(static_cast<std::string>(fs["base_frame"]), "ur_base_link");
  EXPECT_TRUE(fs["flange_T_camera"].empty());
  EXPECT_TRUE(fs["flange_frame"].empty());
  cv::Mat T, cov;
  fs["base_T_camera"] >> T;
  fs["base_T_camera_covariance"] >> cov;
  ASSERT_EQ(T.rows, 4);
  ASSERT_EQ(cov.rows, 6);
  EXPECT_NEAR(T.at<double>(0, 3), 0.9, 1e-15);
  EXPECT_NEAR(T.at<double>(2, 3), 1.1, 1e-15);
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(T.at<double>(i, k), r.flange_T_camera.linear()(i, k), 1e-12);
  EXPECT_EQ(io::default_export_name(io::ExportFormat::kOpenCv, core::Setup::kEyeToHand), "base_T_camera_opencv.yaml");
  EXPECT_EQ(io::default_export_name(io::ExportFormat::kRos, core::Setup::kEyeToHand), "base_T_camera.yaml");
}
