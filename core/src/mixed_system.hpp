// The linearised calibration with per-view flange pose corrections, reduced by the Schur
// complement (private to core/).
//
// Linearised at a point, view k's weighted pixel residuals are
//   e_k(d_theta, delta_k) = e_k + J_k d_theta + B_k delta_k,
// where e_k is the residual at the reported flange pose (delta_k = 0), J_k the derivative with
// respect to the global unknowns and B_k with respect to the view's pose correction. With pixel
// noise sigma^2 / w_i and the prior delta_k ~ N(0, S), S = diag(s^2), the estimate minimises
//   sum_k |e_k + J_k d_theta + B_k delta_k|^2_W / sigma^2 + delta_k^T S^-1 delta_k.
// The corrections are written delta_k = s .* u_k (u_k ~ N(0, I)), so a component with s = 0 is
// simply held at zero. Per view only the Gram blocks of [J_k B_k e_k] are needed (ViewGram); the
// 6 x 6 blocks of the corrections are eliminated view by view:
//   H = sum_k (A_k - C_k D_k^-1 C_k^T),  D_k = S^1/2 M_k S^1/2 / sigma^2 + I,
// and H^-1 is the covariance of the global unknowns, pixel noise and pose error together (it is
// the generalised least squares information sum_k J_k^T (sigma^2 W^-1 + B_k S B_k^T)^-1 J_k).
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <vector>

namespace handeye::core::detail {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

/// Gram blocks of one view's weighted [J B e] (e: residual at delta = 0), unscaled by sigma.
struct ViewGram {
  Eigen::MatrixXd A;                       ///< J^T W J (p x p)
  Eigen::Matrix<double, Eigen::Dynamic, 6> C;  ///< J^T W B (p x 6)
  Matrix6d M = Matrix6d::Zero();           ///< B^T W B
  Eigen::VectorXd a;                       ///< J^T W e
  Vector6d b = Vector6d::Zero();           ///< B^T W e
  double c = 0.0;                          ///< e^T W e
  int residuals = 0;                       ///< 2 x points
};

/// Builds a ViewGram from the stacked weighted matrix [J B e] (rows: residuals).
ViewGram gram_of(const Eigen::MatrixXd& stacked, int num_params);

/// One view's reduced information A - C D^-1 C^T (scaled by sigma2 and s as solve_mixed scales
/// it): its pixel information with its pose correction eliminated. Needs no other view.
Eigen::MatrixXd reduced_information(const ViewGram& view, double sigma2, const Vector6d& s);

/// What a solve of the reduced system returns.
struct MixedSolution {
  Eigen::VectorXd d_theta;               ///< increment of the global unknowns
  std::vector<Vector6d> delta;           ///< total pose correction per view
  double penalised = 0.0;                ///< min of the objective: |e|^2_W / sigma^2 + sum |u|^2
  double prior_term = 0.0;               ///< sum |u_k|^2 of the solution
  Eigen::Vector3d prior_groups = Eigen::Vector3d::Zero();  ///< |u|^2 of: (unused), rotation, translation
  bool ok = false;                       ///< H positive definite
  // With statistics requested:
  Eigen::MatrixXd H;                     ///< reduced information (covariance = H^-1)
  Eigen::MatrixXd covariance;            ///< H^-1
  Eigen::MatrixXd covariance_pose;       ///< the part of H^-1 due to the pose error
  double log_det_H = 0.0;
  double log_det_D = 0.0;                ///< sum over views of log |D_k|
  /// sum over views of the trace of the posterior covariance of u_k, per group (rotation,
  /// translation): the redundancy of a group is 3K minus this.
  Eigen::Vector2d trace_cov_u = Eigen::Vector2d::Zero();
  std::vector<Eigen::MatrixXd> view_H;   ///< each view's reduced information A_k - C_k D_k^-1 C_k^T
  std::vector<Eigen::VectorXd> view_g;   ///< each view's reduced gradient a_k - C_k D_k^-1 b_k
};

/// What a solve computes beyond the step: nothing, what the likelihood needs (log-determinants,
/// traces), or everything (also the covariance, its pose part and the per-view blocks).
enum class Statistics { kNone, kLikelihood, kFull };

/// Solves the reduced system for pixel variance sigma2 and per-component pose sigmas s (rotation
/// rad x3, translation m x3), Levenberg-Marquardt damping mu (0: none) of the steps from the
/// current corrections `current` (one per view; null: zero).
MixedSolution solve_mixed(const std::vector<ViewGram>& views, double sigma2, const Vector6d& s, double mu,
                          Statistics statistics, const std::vector<Vector6d>* current = nullptr);

}  // namespace handeye::core::detail
