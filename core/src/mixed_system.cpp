#include "mixed_system.hpp"

#include <cmath>

namespace handeye::core::detail {

ViewGram gram_of(const Eigen::MatrixXd& stacked, int p) {
  const int n = static_cast<int>(stacked.cols());
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(n, n);
  G.selfadjointView<Eigen::Lower>().rankUpdate(stacked.transpose());
  G.triangularView<Eigen::StrictlyUpper>() = G.transpose();
  ViewGram g;
  g.A = G.topLeftCorner(p, p);
  g.C = G.block(0, p, p, 6);
  g.M = G.block<6, 6>(p, p);
  g.a = G.block(0, p + 6, p, 1);
  g.b = G.block<6, 1>(p, p + 6);
  g.c = G(p + 6, p + 6);
  g.residuals = static_cast<int>(stacked.rows());
  return g;
}

namespace {

struct ScaledView {
  Eigen::MatrixXd A;                           // A / sigma^2
  Eigen::Matrix<double, Eigen::Dynamic, 6> C;  // C diag(s) / sigma^2
  Matrix6d D;                                  // diag(s) M diag(s) / sigma^2 + I
  Eigen::VectorXd a;
  Vector6d b;
};

ScaledView scaled(const ViewGram& v, double sigma2, const Vector6d& s) {
  ScaledView out;
  out.A = v.A / sigma2;
  out.C = v.C * s.asDiagonal() / sigma2;
  out.D = s.asDiagonal() * v.M * s.asDiagonal() / sigma2 + Matrix6d::Identity();
  out.a = v.a / sigma2;
  out.b = s.cwiseProduct(v.b) / sigma2;
  return out;
}

}  // namespace

Eigen::MatrixXd reduced_information(const ViewGram& view, double sigma2, const Vector6d& s) {
  const ScaledView v = scaled(view, sigma2, s);
  const Eigen::LLT<Matrix6d> Dllt(v.D);
  return v.A - v.C * Dllt.solve(v.C.transpose());
}

MixedSolution solve_mixed(const std::vector<ViewGram>& views, double sigma2, const Vector6d& s, double mu,
                          Statistics statistics, const std::vector<Vector6d>* current) {
  MixedSolution out;
  if (views.empty()) return out;
  const int p = static_cast<int>(views.front().A.rows());
  std::vector<ScaledView> sv;
  sv.reserve(views.size());
  Eigen::MatrixXd A_sum = Eigen::MatrixXd::Zero(p, p);
  for (const ViewGram& v : views) {
    sv.push_back(scaled(v, sigma2, s));
    A_sum += sv.back().A;
  }
  Eigen::MatrixXd H = A_sum;
  if (mu > 0) H.diagonal() += mu * A_sum.diagonal();
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(p);
  std::vector<Eigen::LLT<Matrix6d>> Dinv(views.size());
  std::vector<Eigen::Matrix<double, Eigen::Dynamic, 6>> F(views.size());
  double c_scaled = 0.0;
  for (std::size_t k = 0; k < views.size(); ++k) {
    Matrix6d D = sv[k].D;
    if (mu > 0) {
      // Damp the step from the current correction: b <- b - mu diag(D) u_current.
      D.diagonal() += mu * sv[k].D.diagonal();
      if (current) {
        Vector6d u = Vector6d::Zero();
        for (int j = 0; j < 6; ++j) u[j] = s[j] > 0 ? (*current)[k][j] / s[j] : 0.0;
        sv[k].b -= mu * sv[k].D.diagonal().cwiseProduct(u);
      }
    }
    Dinv[k].compute(D);
    F[k] = Dinv[k].solve(sv[k].C.transpose()).transpose();  // C D^-1 (D symmetric)
    H.noalias() -= F[k] * sv[k].C.transpose();
    rhs.noalias() += F[k] * sv[k].b - sv[k].a;
    c_scaled += views[k].c / sigma2;
  }
  const Eigen::LLT<Eigen::MatrixXd> Hllt(H);
  if (Hllt.info() != Eigen::Success || !H.allFinite()) return out;
  out.d_theta = Hllt.solve(rhs);
  if (!out.d_theta.allFinite()) return out;
  out.ok = true;
  out.delta.resize(views.size());
  double g_dot_x = 0.0;
  Eigen::VectorXd a_sum = Eigen::VectorXd::Zero(p);
  for (std::size_t k = 0; k < views.size(); ++k) {
    const Vector6d u = -Dinv[k].solve(sv[k].b + sv[k].C.transpose() * out.d_theta);
    out.delta[k] = s.cwiseProduct(u);
    out.prior_term += u.squaredNorm();
    out.prior_groups[1] += u.head<3>().squaredNorm();
    out.prior_groups[2] += u.tail<3>().squaredNorm();
    g_dot_x += sv[k].b.dot(u);
    a_sum += sv[k].a;
  }
  g_dot_x += a_sum.dot(out.d_theta);
  out.penalised = c_scaled + g_dot_x;  // exact minimum when mu = 0
  if (statistics == Statistics::kNone) return out;

  out.log_det_H = 2.0 * Hllt.matrixLLT().diagonal().array().log().sum();
  const bool full = statistics == Statistics::kFull;
  if (full) {
    out.H = H;
    out.covariance = Hllt.solve(Eigen::MatrixXd::Identity(p, p));
    out.view_H.resize(views.size());
    out.view_g.resize(views.size());
  }
  Eigen::MatrixXd pose_info = full ? Eigen::MatrixXd::Zero(p, p) : Eigen::MatrixXd();
  for (std::size_t k = 0; k < views.size(); ++k) {
    out.log_det_D += 2.0 * Dinv[k].matrixLLT().diagonal().array().log().sum();
    const Matrix6d Di = Dinv[k].solve(Matrix6d::Identity());
    const Eigen::Matrix<double, Eigen::Dynamic, 6> Y = Hllt.solve(F[k]);  // H^-1 C D^-1
    for (int j = 0; j < 6; ++j) out.trace_cov_u[j < 3 ? 0 : 1] += Di(j, j) + F[k].col(j).dot(Y.col(j));
    if (!full) continue;
    pose_info.noalias() += F[k] * F[k].transpose();  // C D^-2 C^T
    out.view_H[k] = sv[k].A - F[k] * sv[k].C.transpose();
    out.view_g[k] = sv[k].a - F[k] * sv[k].b;
  }
  if (full) out.covariance_pose = out.covariance * pose_info * out.covariance;
  return out;
}

}  // namespace handeye::core::detail
