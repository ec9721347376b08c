// Robot interface helpers: the motion limits the driver enforces, and the TCP offset.
#include <gtest/gtest.h>

#include "handeye/core/rotation.hpp"
#include "handeye/robot/robot.hpp"

using namespace handeye;
using namespace handeye::robot;

TEST(MotionLimits, InsideTheBoxIsAccepted) {
  MotionLimits lim;
  MoveRequest r;
  r.base_T_flange.translation() = Eigen::Vector3d(0.4, 0.1, 0.3);
  r.speed_m_s = 0.1;
  EXPECT_TRUE(check_move(r, lim).ok());
}

TEST(MotionLimits, EachAxisAndTheSpeedAreChecked) {
  MotionLimits lim;
  lim.workspace_min_m = {0.2, -0.3, 0.1};
  lim.workspace_max_m = {0.6, 0.3, 0.5};
  lim.max_speed_m_s = 0.2;
  MoveRequest r;
  r.speed_m_s = 0.1;
  r.base_T_flange.translation() = Eigen::Vector3d(0.4, 0.0, 0.3);
  ASSERT_TRUE(check_move(r, lim).ok());
  const std::vector<std::pair<Eigen::Vector3d, std::string>> outside = {
      {{0.7, 0.0, 0.3}, "target x = 0.7 m outside the workspace box [0.2, 0.6] m"},
      {{0.4, -0.31, 0.3}, "target y = -0.31 m"},
      {{0.4, 0.0, 0.05}, "target z = 0.05 m"},
  };
  for (const auto& [t, msg] : outside) {
    MoveRequest o = r;
    o.base_T_flange.translation() = t;
    const Error e = check_move(o, lim);
    EXPECT_EQ(e.code, ErrorCode::kOutOfLimits);
    EXPECT_NE(e.message.find(msg), std::string::npos) << e.message;
  }
  MoveRequest fast = r;
  fast.speed_m_s = 0.25;
  const Error e = check_move(fast, lim);
  EXPECT_EQ(e.code, ErrorCode::kOutOfLimits);
  EXPECT_NE(e.message.find("speed 0.25 m/s exceeds the limit 0.2 m/s"), std::string::npos) << e.message;
  MoveRequest zero = r;
  zero.speed_m_s = 0.0;
  EXPECT_EQ(check_move(zero, lim).code, ErrorCode::kOutOfLimits);
  MoveRequest nan = r;
  nan.base_T_flange.translation().x() = std::nan("");
  EXPECT_EQ(check_move(nan, lim).code, ErrorCode::kOutOfLimits);
}

TEST(ToolOffset, ConvertsTcpToFlangeAndBack) {
  ToolOffset off;
  off.controller_uses_tcp = true;
  off.flange_T_tcp = core::pose_from_translation_rotvec({0.0, 0.0, 0.15}, {0.0, 0.0, M_PI / 2});
  const core::Pose base_T_flange = core::pose_from_translation_rotvec({0.4, 0.1, 0.5}, {M_PI, 0.0, 0.0});
  const core::Pose reported = off.reported_from_flange(base_T_flange);
  // Flange pointing down (rotated pi about x): the TCP is 0.15 m below the flange.
  EXPECT_NEAR(reported.translation().z(), 0.5 - 0.15, 1e-12);
  const core::Pose back = off.flange_from_reported(reported);
  EXPECT_LT(core::translation_error_m(back, base_T_flange), 1e-12);
  EXPECT_LT(core::rotation_error_deg(back, base_T_flange), 1e-10);
  ToolOffset none;
  EXPECT_TRUE(none.flange_from_reported(reported).isApprox(reported));
}

// Issue 12, class 9: a speed below the link's step would be commanded as 0.
TEST(SpeedResolution, ASpeedBelowTheStepIsRefusedWithTheStepAndItsSource) {
  const SpeedResolution mm_s{0.001, "target.speed (holding register 136, uint16 ABCD, 1 mm/s)"};
  const Error e = check_speed_resolution(0.0005, mm_s);
  EXPECT_EQ(e.code, ErrorCode::kOutOfLimits);
  EXPECT_NE(e.message.find("speed 0.0005 m/s"), std::string::npos) << e.message;
  EXPECT_NE(e.message.find("0.001 m/s"), std::string::npos) << e.message;
  EXPECT_NE(e.message.find("holding register 136"), std::string::npos) << e.message;
  EXPECT_NE(e.message.find("commanded as 0"), std::string::npos) << e.message;
  // The step itself (written in decimal: 0.001 is not exactly representable) and above pass.
  EXPECT_TRUE(check_speed_resolution(0.001, mm_s).ok());
  EXPECT_TRUE(check_speed_resolution(0.0015, mm_s).ok());
  EXPECT_FALSE(check_speed_resolution(0.000999, mm_s).ok());
  // A continuous link (float register, or no speed register) refuses nothing here.
  EXPECT_TRUE(check_speed_resolution(1e-9, SpeedResolution{}).ok());
}
