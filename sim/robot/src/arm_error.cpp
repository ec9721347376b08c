#include "handeye/sim/arm_error.hpp"

#include <Eigen/Dense>
#include <cmath>

#include "handeye/core/rotation.hpp"

namespace handeye::sim {

namespace {

constexpr double kDeg = M_PI / 180.0;

// UR10's published Denavit-Hartenberg parameters.
std::array<SixAxisArm::Joint, 6> ur10_like() {
  return {{{0.1273, 0.0, M_PI / 2},
           {0.0, -0.612, 0.0},
           {0.0, -0.5723, 0.0},
           {0.163941, 0.0, M_PI / 2},
           {0.1157, 0.0, -M_PI / 2},
           {0.0922, 0.0, 0.0}}};
}

// The pose error from a to b as (rotation vector, translation), in the base frame.
Eigen::Matrix<double, 6, 1> pose_difference(const core::Pose& from, const core::Pose& to) {
  Eigen::Matrix<double, 6, 1> e;
  e.head<3>() = core::matrix_to_rotation_vector(to.linear() * from.linear().transpose());
  e.tail<3>() = to.translation() - from.translation();
  return e;
}

}  // namespace

SixAxisArm::SixAxisArm() : joints_(ur10_like()) {}
SixAxisArm::SixAxisArm(const std::array<Joint, 6>& joints) : joints_(joints) {}

SixAxisArm::Angles SixAxisArm::home() {
  Angles q;
  q << 0.0, -M_PI / 2, M_PI / 2, -M_PI / 2, -M_PI / 2, 0.0;
  return q;
}

core::Pose SixAxisArm::forward(const Angles& q) const {
  core::Pose T = core::Pose::Identity();
  for (int i = 0; i < 6; ++i) {
    const Joint& j = joints_[static_cast<std::size_t>(i)];
    core::Pose link = core::Pose::Identity();
    link.rotate(Eigen::AngleAxisd(q[i], Eigen::Vector3d::UnitZ()));
    link.translate(Eigen::Vector3d(0.0, 0.0, j.d_m));
    link.translate(Eigen::Vector3d(j.a_m, 0.0, 0.0));
    link.rotate(Eigen::AngleAxisd(j.alpha_rad, Eigen::Vector3d::UnitX()));
    T = T * link;
  }
  return T;
}

std::optional<SixAxisArm::Angles> SixAxisArm::inverse(const core::Pose& target, const Angles& seed) const {
  Angles q = seed;
  double lambda = 1e-3;
  for (int step = 0; step < 100; ++step) {
    const core::Pose at = forward(q);
    const Eigen::Matrix<double, 6, 1> e = pose_difference(at, target);
    if (e.head<3>().norm() < 1e-10 && e.tail<3>().norm() < 1e-10) return q;
    Eigen::Matrix<double, 6, 6> J;
    for (int i = 0; i < 6; ++i) {
      Angles dq = q;
      dq[i] += 1e-7;
      J.col(i) = pose_difference(at, forward(dq)) / 1e-7;
    }
    const Eigen::Matrix<double, 6, 6> H = J.transpose() * J + lambda * Eigen::Matrix<double, 6, 6>::Identity();
    const Angles next = q + H.ldlt().solve(J.transpose() * e);
    const Eigen::Matrix<double, 6, 1> e_next = pose_difference(forward(next), target);
    if (e_next.norm() < e.norm()) {
      q = next;
      lambda = std::max(lambda * 0.1, 1e-12);
    } else {
      lambda *= 10.0;
      if (lambda > 1e6) return std::nullopt;
    }
  }
  return std::nullopt;
}

ArmError::ArmError(ArmErrorConfig config) : cfg_(config), rng_(config.seed) {}

bool ArmError::has_joint_offsets() const {
  for (double o : cfg_.joint_offset_deg) {
    if (o != 0.0) return true;
  }
  return false;
}

bool ArmError::enabled() const {
  return has_joint_offsets() || cfg_.repeatability_m > 0 || cfg_.repeatability_deg > 0;
}

void ArmError::on_move() {
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int i = 0; i < 3; ++i) {
    move_error_[i] = cfg_.repeatability_deg * kDeg * n01(rng_);
    move_error_[3 + i] = cfg_.repeatability_m * n01(rng_);
  }
}

core::Pose ArmError::believed(const core::Pose& true_base_T_flange) {
  core::Pose p = true_base_T_flange;
  if (has_joint_offsets() && last_truth_ && last_truth_->isApprox(true_base_T_flange, 0.0)) {
    p = last_kinematic_;
  } else if (has_joint_offsets()) {
    // The flange is at FK(q + dq); the controller reads q and reports FK(q).
    std::optional<SixAxisArm::Angles> truth = arm_.inverse(true_base_T_flange, last_q_);
    if (!truth) truth = arm_.inverse(true_base_T_flange, SixAxisArm::home());
    if (truth) {
      last_q_ = *truth;
      SixAxisArm::Angles read = *truth;
      for (int i = 0; i < 6; ++i) read[i] -= cfg_.joint_offset_deg[static_cast<std::size_t>(i)] * kDeg;
      p = arm_.forward(read);
    }
    last_truth_ = true_base_T_flange;
    last_kinematic_ = p;
  }
  return core::perturb_left(p, move_error_);
}

std::array<double, 6> ArmError::draw_joint_offsets_deg(double sigma_deg, std::uint64_t seed) {
  std::mt19937_64 rng(seed ^ 0x6a6f696e74ULL);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::array<double, 6> out{};
  for (double& o : out) o = sigma_deg * n01(rng);
  return out;
}

}  // namespace handeye::sim
