// The simulated arm's own error (sim/robot arm_error.hpp): the six-axis kinematics it is built on,
// the repeatability error drawn per move, and the pose-dependent error of encoder offsets.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "handeye/core/rotation.hpp"
#include "handeye/sim/arm_error.hpp"

namespace handeye::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Flange poses of the simulated cell's kind: around (0.5, 0.05, 0.43), pointing down, tilted up
// to 30 degrees.
core::Pose cell_pose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Vector3d t(0.5 + 0.15 * u(rng), 0.05 + 0.15 * u(rng), 0.43 + 0.1 * u(rng));
  const Eigen::Vector3d w(30 * kDeg * u(rng) / std::sqrt(3.0), 30 * kDeg * u(rng) / std::sqrt(3.0), 60 * kDeg * u(rng));
  return core::make_pose(core::rotation_vector_to_matrix(w) * core::axis_rotation(core::Axis::kX, M_PI), t);
}

TEST(SixAxisArm, InverseKinematicsReachesEveryCellPose) {
  const SixAxisArm arm;
  std::mt19937_64 rng(7);
  int reached = 0;
  for (int i = 0; i < 200; ++i) {
    const core::Pose target = cell_pose(rng);
    const auto q = arm.inverse(target, SixAxisArm::home());
    if (!q) continue;
    ++reached;
    const core::Pose at = arm.forward(*q);
    EXPECT_LT(core::translation_error_m(at, target), 1e-9);
    EXPECT_LT(core::rotation_error_deg(at, target), 1e-7);
  }
  EXPECT_EQ(reached, 200) << "the cell's poses lie well inside a 1.3 m arm's reach";
}

TEST(SixAxisArm, OutOfReachIsRefused) {
  const SixAxisArm arm;
  const core::Pose far = core::make_pose(Eigen::Matrix3d::Identity(), {3.0, 0.0, 0.5});
  EXPECT_FALSE(arm.inverse(far, SixAxisArm::home()).has_value());
}

TEST(ArmError, NoneConfiguredIsTheIdentity) {
  ArmError e;
  EXPECT_FALSE(e.enabled());
  std::mt19937_64 rng(3);
  const core::Pose p = cell_pose(rng);
  e.on_move();
  EXPECT_TRUE(e.believed(p).isApprox(p, 1e-15));
}

TEST(ArmError, RepeatabilityIsDrawnPerMoveAndHeldAtRest) {
  ArmErrorConfig c;
  c.repeatability_m = 1e-4;
  c.repeatability_deg = 0.01;
  c.seed = 11;
  ArmError e(c);
  ASSERT_TRUE(e.enabled());
  std::mt19937_64 rng(5);
  const core::Pose p = cell_pose(rng);
  const int moves = 4000;
  Eigen::Vector3d sum_t2 = Eigen::Vector3d::Zero(), sum_r2 = Eigen::Vector3d::Zero();
  for (int k = 0; k < moves; ++k) {
    e.on_move();
    const core::Pose b = e.believed(p);
    EXPECT_TRUE(e.believed(p).isApprox(b, 0.0)) << "the error stays while the arm rests";
    const Eigen::Vector3d dt = b.translation() - p.translation();
    const Eigen::Vector3d dr = core::matrix_to_rotation_vector(b.linear() * p.linear().transpose());
    sum_t2 += dt.cwiseAbs2();
    sum_r2 += dr.cwiseAbs2();
  }
  // The sample sigma of 4000 draws lies within +-5 % of the true one (about 4.5 standard errors).
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(std::sqrt(sum_t2[i] / moves), 1e-4, 5e-6) << "axis " << i;
    EXPECT_NEAR(std::sqrt(sum_r2[i] / moves), 0.01 * kDeg, 0.05 * 0.01 * kDeg) << "axis " << i;
  }
}

TEST(ArmError, JointOffsetsGiveASmoothPoseDependentError) {
  ArmErrorConfig c;
  c.joint_offset_deg = {0.02, -0.015, 0.01, 0.02, -0.01, 0.015};
  ArmError e(c);
  ASSERT_TRUE(e.enabled());
  std::mt19937_64 rng(9);
  double largest = 0.0, smallest = 1.0;
  for (int i = 0; i < 50; ++i) {
    const core::Pose p = cell_pose(rng);
    const core::Pose b = e.believed(p);
    const double err = core::translation_error_m(b, p);
    largest = std::max(largest, err);
    smallest = std::min(smallest, err);
    // Offsets of 0.01-0.02 deg on a 1.3 m arm move the flange by tenths of a millimetre.
    EXPECT_GT(err, 1e-5);
    EXPECT_LT(err, 1.5e-3);
    // A pose 1 mm away carries nearly the same error: the error is a smooth function of the pose.
    const core::Pose near = core::make_pose(p.linear(), p.translation() + Eigen::Vector3d(1e-3, 0, 0));
    const core::Pose bn = e.believed(near);
    const Eigen::Vector3d d1 = b.translation() - p.translation(), d2 = bn.translation() - near.translation();
    EXPECT_LT((d1 - d2).norm(), 0.02 * d1.norm() + 1e-7);
  }
  EXPECT_GT(largest, 1.2 * smallest) << "the error depends on the pose";
}

TEST(ArmError, DrawnOffsetsAreReproducible) {
  EXPECT_EQ(ArmError::draw_joint_offsets_deg(0.02, 4), ArmError::draw_joint_offsets_deg(0.02, 4));
  EXPECT_NE(ArmError::draw_joint_offsets_deg(0.02, 4), ArmError::draw_joint_offsets_deg(0.02, 5));
  for (double o : ArmError::draw_joint_offsets_deg(0.0, 4)) EXPECT_EQ(o, 0.0);
}

}  // namespace
}  // namespace handeye::sim
