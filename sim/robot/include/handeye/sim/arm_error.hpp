// What a real arm's reported flange pose gets wrong, for the simulated controllers.
//
// A controller reports the pose its kinematic model computes from the joint encoders; the flange
// is elsewhere, by two kinds of error nobody declares:
//  - repeatability: each move comes to rest a little off, differently every move (random per move,
//    constant while the arm rests there);
//  - kinematic error: the controller's model of the arm is not the arm. Modelled as encoder zero
//    offsets of a six-axis arm: the flange truly sits at FK(q + dq) while the controller reads q and
//    reports FK(q). The error depends on the pose, smoothly: neighbouring poses share most of it.
//
// ArmError maps the true flange pose to the pose the controller believes in. The simulated robots
// apply it before their per-read noise, bias and the link's quantisation.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <random>

#include <Eigen/Core>

#include "handeye/core/pose.hpp"

namespace handeye::sim {

/// A six-axis arm in standard Denavit-Hartenberg form: joint i is Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
/// The default is a UR10-like arm (1.3 m reach) standing at the base frame's origin.
class SixAxisArm {
 public:
  struct Joint {
    double d_m = 0.0;
    double a_m = 0.0;
    double alpha_rad = 0.0;
  };
  using Angles = Eigen::Matrix<double, 6, 1>;

  SixAxisArm();
  explicit SixAxisArm(const std::array<Joint, 6>& joints);

  /// base_T_flange for the joint angles q (rad).
  [[nodiscard]] core::Pose forward(const Angles& q) const;
  /// Joint angles that put the flange at base_T_flange, by damped Newton steps from `seed`
  /// (bounded: 100 steps). nullopt when the pose is out of reach or the steps do not converge to
  /// 1e-10 m / rad.
  [[nodiscard]] std::optional<Angles> inverse(const core::Pose& base_T_flange, const Angles& seed) const;
  /// A configuration of the arm with the flange pointing down in front of it (elbow up).
  [[nodiscard]] static Angles home();

 private:
  std::array<Joint, 6> joints_;
};

struct ArmErrorConfig {
  double repeatability_m = 0.0;    ///< per move: position error, sigma per base axis
  double repeatability_deg = 0.0;  ///< per move: orientation error, sigma per rotation-vector axis
  /// Encoder zero offsets (kinematic error); zero: none.
  std::array<double, 6> joint_offset_deg{};
  std::uint64_t seed = 1;
};

class ArmError {
 public:
  explicit ArmError(ArmErrorConfig config = {});

  /// Whether any error is configured (otherwise believed() is the identity).
  [[nodiscard]] bool enabled() const;
  /// A move has been commanded: the arm will come to rest off by a new repeatability error.
  void on_move();
  /// The pose the controller reports while the flange truly is at true_base_T_flange. Rotation
  /// errors turn about the flange origin (the position is unaffected by them). When the kinematic
  /// model cannot reach the pose, only the repeatability error applies.
  [[nodiscard]] core::Pose believed(const core::Pose& true_base_T_flange);

  /// Offsets drawn from a sigma (deg) for each of the six joints, reproducibly from seed.
  static std::array<double, 6> draw_joint_offsets_deg(double sigma_deg, std::uint64_t seed);

 private:
  [[nodiscard]] bool has_joint_offsets() const;

  ArmErrorConfig cfg_;
  SixAxisArm arm_;
  std::mt19937_64 rng_;
  Eigen::Matrix<double, 6, 1> move_error_ = Eigen::Matrix<double, 6, 1>::Zero();  ///< rotation (rad), translation (m)
  SixAxisArm::Angles last_q_ = SixAxisArm::home();
  std::optional<core::Pose> last_truth_;  ///< the kinematic error of the last pose asked (an arm at rest is asked often)
  core::Pose last_kinematic_ = core::Pose::Identity();
};

}  // namespace handeye::sim
