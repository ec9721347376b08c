// Detection of the real data set tests/data/rct_10x10: 15 views of a 10 x 10 modified circle grid
// on a robot's wrist camera. The mask did not move, so the views must agree with the robot.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "handeye/core/pose.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/overlay.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace hv = handeye::vision;
namespace fs = std::filesystem;

namespace {

const fs::path kDataDir = fs::path(HANDEYE_TESTDATA_DIR) / "rct_10x10";

struct View {
  std::string image;
  handeye::core::Pose base_T_flange;
};

std::vector<View> load_views() {
  std::ifstream in(kDataDir / "session.json");
  const auto j = nlohmann::json::parse(in);
  std::vector<View> views;
  for (const auto& v : j.at("views")) {
    const auto t = v.at("base_T_flange").at("translation_m").get<std::vector<double>>();
    const auto q = v.at("base_T_flange").at("quaternion_xyzw").get<std::vector<double>>();
    views.push_back(
        {v.at("image").get<std::string>(),
         handeye::core::pose_from_translation_quaternion(Eigen::Vector3d(t[0], t[1], t[2]),
                                                         Eigen::Vector4d(q[0], q[1], q[2], q[3]))});
  }
  return views;
}

hv::MaskSpec rct_mask() {
  hv::MaskSpec m;
  m.type = hv::MaskType::kModifiedCircleGrid;
  m.rows = 10;
  m.cols = 10;
  m.pitch_m = 0.0254;
  return m;
}

// The source's calibrated intrinsics (README.md of the data set).
hv::PinholeIntrinsics rct_intrinsics() { return {542.324, 543.515, 320.474, 226.039, 0.0, 0.0}; }

/// > 0 when the labelled grid is right-handed seen from the camera (x to y clockwise on screen).
double image_handedness(const hv::Detection& d) {
  const auto& o = d.at(0, 0);
  const auto& x = d.at(0, d.mask.cols - 1);
  const auto& y = d.at(d.mask.rows - 1, 0);
  return (x.u_px - o.u_px) * (y.v_px - o.v_px) - (x.v_px - o.v_px) * (y.u_px - o.u_px);
}

class RealData : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    views_ = load_views();
    for (const auto& v : views_) {
      const hv::Image image = hv::load_image(kDataDir / v.image);
      hv::DetectorOptions options;
      options.image_name = v.image;
      detections_.push_back(hv::detect(image, rct_mask(), options));
    }
  }
  static std::vector<View> views_;
  static std::vector<hv::Detection> detections_;
};
std::vector<View> RealData::views_;
std::vector<hv::Detection> RealData::detections_;

TEST_F(RealData, AllFifteenViewsDetectedWithAHomographyFitWellUnderOnePixel) {
  ASSERT_EQ(views_.size(), 15u);
  for (std::size_t i = 0; i < views_.size(); ++i) {
    const auto& d = detections_[i];
    ASSERT_TRUE(d.ok()) << d.reason;
    ASSERT_EQ(d.points.size(), 100u) << views_[i].image;
    const double rms = hv::homography_rms_px(d);
    std::printf("%-14s homography RMS %.3f px\n", views_[i].image.c_str(), rms);
    EXPECT_LT(rms, 0.75) << views_[i].image;
    EXPECT_GT(rms, 0.0) << views_[i].image;
    EXPECT_FALSE(d.ambiguous_orientation) << views_[i].image;
  }
}

TEST_F(RealData, TheLargerDotIsTheOriginInEveryView) {
  for (std::size_t i = 0; i < views_.size(); ++i) {
    const auto& d = detections_[i];
    ASSERT_TRUE(d.ok()) << d.reason;
    // Against its neighbours (same distance from the camera) and against every other dot.
    const double origin = d.at(0, 0).diameter_px;
    for (const auto& [r, c] : {std::pair{0, 1}, std::pair{1, 0}, std::pair{1, 1}}) {
      EXPECT_GT(origin, 1.5 * d.at(r, c).diameter_px) << views_[i].image;
    }
    for (const auto& p : d.points) {
      if (p.row == 0 && p.col == 0) continue;
      EXPECT_GT(origin, 1.3 * p.diameter_px)
          << views_[i].image << ": dot (" << p.row << ", " << p.col << ")";
    }
  }
}

TEST_F(RealData, LabellingIsRightHandedWithZAwayFromTheCamera) {
  for (std::size_t i = 0; i < views_.size(); ++i) {
    const auto& d = detections_[i];
    ASSERT_TRUE(d.ok()) << d.reason;
    EXPECT_GT(image_handedness(d), 0.0) << views_[i].image;
    const auto fit = hv::fit_mask_pose(d, rct_intrinsics());
    const Eigen::Matrix3d R = fit.camera_T_mask.linear();
    EXPECT_GT(fit.camera_T_mask.translation().z(), 0.2) << views_[i].image;
    // The mask's z axis points along the viewing direction (away from the camera).
    EXPECT_GT(R(2, 2), 0.5) << views_[i].image;
    EXPECT_LT(fit.rms_px, 1.0) << views_[i].image;
  }
}

// The mask did not move: for every pair of views the camera's rotation between them (from the
// detections) has the same angle as the flange's (from the robot), whatever flange_T_camera is.
// A view labelled a quarter turn off would disagree by up to 90 degrees. The tolerance allows for
// the data: single-view PnP with intrinsics from another calibration and the robot's own error
// (pure robot translations show up to 6 degrees of camera rotation here).
TEST_F(RealData, CameraMotionAgreesWithRobotMotion) {
  std::vector<handeye::core::Pose> camera_T_mask;
  for (const auto& d : detections_) {
    ASSERT_TRUE(d.ok()) << d.reason;
    camera_T_mask.push_back(hv::fit_mask_pose(d, rct_intrinsics()).camera_T_mask);
  }
  double worst = 0.0;
  for (std::size_t i = 0; i < views_.size(); ++i) {
    for (std::size_t j = i + 1; j < views_.size(); ++j) {
      const Eigen::Matrix3d a = camera_T_mask[i].linear() * camera_T_mask[j].linear().transpose();
      const Eigen::Matrix3d b =
          views_[i].base_T_flange.linear().transpose() * views_[j].base_T_flange.linear();
      const double angle_a = Eigen::AngleAxisd(a).angle() * 180.0 / M_PI;
      const double angle_b = Eigen::AngleAxisd(b).angle() * 180.0 / M_PI;
      worst = std::max(worst, std::abs(angle_a - angle_b));
      EXPECT_NEAR(angle_a, angle_b, 10.0) << views_[i].image << " vs " << views_[j].image;
    }
  }
  std::printf("worst pairwise rotation-angle disagreement camera vs robot: %.3f deg\n", worst);
}

TEST_F(RealData, OverlayIsWritten) {
  const fs::path out = fs::path(HANDEYE_BINARY_DIR) / "tests" / "vision" / "overlay_rct_0.png";
  fs::create_directories(out.parent_path());
  const hv::Image image = hv::load_image(kDataDir / views_[0].image);
  hv::write_overlay(image, detections_[0], out);
  const hv::Image back = hv::load_image(out);
  EXPECT_EQ(back.width, 2 * image.width);
  EXPECT_EQ(back.format, hv::PixelFormat::kRgb8);
  // A blue cross marks every point: at twice the size, the pixel on point (9, 9) (away from the
  // axes, which start at (0, 0)) is blue.
  const auto& o = detections_[0].at(9, 9);
  const int u = static_cast<int>(std::lround((o.u_px + 0.5) * 2 - 0.5));
  const int v = static_cast<int>(std::lround((o.v_px + 0.5) * 2 - 0.5));
  const std::size_t k = (static_cast<std::size_t>(v) * back.width + u) * 3;
  EXPECT_GT(back.pixels[k + 2], 200) << "blue";
  EXPECT_LT(back.pixels[k + 0], 50) << "red";
}

}  // namespace
