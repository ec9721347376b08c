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

Matrix6d scaled_D(const ViewGram& v, double sigma2, const Vector6d& s) {
  return s.asDiagonal() * v.M * s.asDiagonal() / sigma2 + Matrix6d::Identity();
}

// The views' scaled blocks side by side (view k in columns 6k .. 6k + 5), so that the sums over
// views are single products: no per-view copies of A, C or a, no per-view temporaries.
struct Reduction {
  Eigen::MatrixXd Cs;                  // [C_k diag(s) / sigma^2] (p x 6K)
  Eigen::MatrixXd F;                   // [C_k diag(s) D_k^-1 / sigma^2] (p x 6K; D_k damped)
  Eigen::VectorXd bs;                  // [diag(s) b_k / sigma^2] (6K; damped)
  std::vector<Eigen::LLT<Matrix6d>> D;  // D_k (damped)
  Eigen::MatrixXd H;                   // sum_k A_k / sigma^2 (damped) - F Cs^T
  Eigen::VectorXd a_sum;               // sum_k a_k / sigma^2
  Eigen::VectorXd rhs;                 // F bs - a_sum
  double c_scaled = 0.0;               // sum_k c_k / sigma^2
};

// Per view: its columns of Cs, F, bs and its D_k. Returns sum_k A_k (unscaled).
Eigen::MatrixXd reduce_views(const std::vector<ViewGram>& views, double sigma2, const Vector6d& s, double mu,
                             const std::vector<Vector6d>* current, Reduction& r) {
  const int p = static_cast<int>(views.front().A.rows());
  const auto K = static_cast<int>(views.size());
  r.Cs.resize(p, 6 * K);
  r.F.resize(p, 6 * K);
  r.bs.resize(6 * K);
  r.D.resize(views.size());
  Eigen::MatrixXd A_sum = Eigen::MatrixXd::Zero(p, p);
  r.a_sum = Eigen::VectorXd::Zero(p);
  for (int k = 0; k < K; ++k) {
    const ViewGram& v = views[static_cast<std::size_t>(k)];
    A_sum += v.A;
    r.a_sum += v.a;
    r.c_scaled += v.c;
    auto Cs = r.Cs.middleCols<6>(6 * k);
    Cs.noalias() = v.C * s.asDiagonal() / sigma2;
    const Matrix6d D0 = scaled_D(v, sigma2, s);
    Matrix6d D = D0;
    auto b = r.bs.segment<6>(6 * k);
    b = s.cwiseProduct(v.b) / sigma2;
    if (mu > 0) {
      // Damp the step from the current correction: b <- b - mu diag(D) u_current.
      D.diagonal() += mu * D0.diagonal();
      if (current) {
        Vector6d u = Vector6d::Zero();
        for (int j = 0; j < 6; ++j) u[j] = s[j] > 0 ? (*current)[static_cast<std::size_t>(k)][j] / s[j] : 0.0;
        b -= mu * D0.diagonal().cwiseProduct(u);
      }
    }
    Eigen::LLT<Matrix6d>& Dllt = r.D[static_cast<std::size_t>(k)];
    Dllt.compute(D);
    auto Ft = r.F.middleCols<6>(6 * k).transpose();  // D^-1 Cs^T, i.e. F = Cs D^-1 (D symmetric)
    Ft = Cs.transpose();
    Dllt.solveInPlace(Ft);
  }
  return A_sum;
}

void reduce(const std::vector<ViewGram>& views, double sigma2, const Vector6d& s, double mu,
            const std::vector<Vector6d>* current, Reduction& r) {
  const Eigen::MatrixXd A_sum = reduce_views(views, sigma2, s, mu, current, r) / sigma2;
  r.a_sum /= sigma2;
  r.c_scaled /= sigma2;
  r.H = A_sum;
  if (mu > 0) r.H.diagonal() += mu * A_sum.diagonal();
  r.H.noalias() -= r.F * r.Cs.transpose();
  r.rhs = -r.a_sum;
  r.rhs.noalias() += r.F * r.bs;
}

// The pose corrections of the solution and the objective's minimum.
void corrections(const Reduction& r, const Vector6d& s, MixedSolution& out) {
  const auto K = static_cast<int>(r.D.size());
  Eigen::VectorXd w = r.bs;
  w.noalias() += r.Cs.transpose() * out.d_theta;
  out.delta.resize(r.D.size());
  double g_dot_x = 0.0;
  for (int k = 0; k < K; ++k) {
    const Vector6d u = -r.D[static_cast<std::size_t>(k)].solve(w.segment<6>(6 * k));
    out.delta[static_cast<std::size_t>(k)] = s.cwiseProduct(u);
    out.prior_term += u.squaredNorm();
    out.prior_groups[1] += u.head<3>().squaredNorm();
    out.prior_groups[2] += u.tail<3>().squaredNorm();
    g_dot_x += r.bs.segment<6>(6 * k).dot(u);
  }
  g_dot_x += r.a_sum.dot(out.d_theta);
  out.penalised = r.c_scaled + g_dot_x;  // exact minimum when mu = 0
}

// log |H|, log |D_k| and the traces of Cov(u_k) = D_k^-1 + F_k^T H^-1 F_k, the second from
// |L^-1 F|^2 (H = L L^T) for all views in one triangular solve.
void likelihood_statistics(const Reduction& r, const Eigen::LLT<Eigen::MatrixXd>& Hllt, MixedSolution& out) {
  out.log_det_H = 2.0 * Hllt.matrixLLT().diagonal().array().log().sum();
  for (const Eigen::LLT<Matrix6d>& D : r.D) {
    out.log_det_D += 2.0 * D.matrixLLT().diagonal().array().log().sum();
    const Matrix6d Di = D.solve(Matrix6d::Identity());
    out.trace_cov_u[0] += Di.diagonal().head<3>().sum();
    out.trace_cov_u[1] += Di.diagonal().tail<3>().sum();
  }
  Eigen::MatrixXd Z = r.F;
  Hllt.matrixL().solveInPlace(Z);
  const Eigen::RowVectorXd z2 = Z.colwise().squaredNorm();
  for (Eigen::Index j = 0; j < z2.size(); ++j) out.trace_cov_u[j % 6 < 3 ? 0 : 1] += z2[j];
}

// The covariance, its pose part H^-1 (F F^T) H^-1 and the per-view reduced blocks.
void full_statistics(const std::vector<ViewGram>& views, double sigma2, const Reduction& r,
                     const Eigen::LLT<Eigen::MatrixXd>& Hllt, MixedSolution& out) {
  const auto p = r.H.rows();
  out.H = r.H;
  out.covariance = Hllt.solve(Eigen::MatrixXd::Identity(p, p));
  Eigen::MatrixXd pose_info = Eigen::MatrixXd::Zero(p, p);
  pose_info.selfadjointView<Eigen::Lower>().rankUpdate(r.F);  // C D^-2 C^T summed over views
  pose_info.triangularView<Eigen::StrictlyUpper>() = pose_info.transpose();
  out.covariance_pose = out.covariance * pose_info * out.covariance;
  out.view_H.resize(views.size());
  out.view_g.resize(views.size());
  for (std::size_t k = 0; k < views.size(); ++k) {
    const auto c = static_cast<Eigen::Index>(6 * k);
    out.view_H[k] = views[k].A / sigma2;
    out.view_H[k].noalias() -= r.F.middleCols<6>(c) * r.Cs.middleCols<6>(c).transpose();
    out.view_g[k] = views[k].a / sigma2;
    out.view_g[k].noalias() -= r.F.middleCols<6>(c) * r.bs.segment<6>(c);
  }
}

}  // namespace

Eigen::MatrixXd reduced_information(const ViewGram& view, double sigma2, const Vector6d& s) {
  const Eigen::Matrix<double, Eigen::Dynamic, 6> Cs = view.C * s.asDiagonal() / sigma2;
  const Eigen::LLT<Matrix6d> Dllt(scaled_D(view, sigma2, s));
  Eigen::MatrixXd out = view.A / sigma2;
  out.noalias() -= Cs * Dllt.solve(Cs.transpose());
  return out;
}

MixedSolution solve_mixed(const std::vector<ViewGram>& views, double sigma2, const Vector6d& s, double mu,
                          Statistics statistics, const std::vector<Vector6d>* current) {
  MixedSolution out;
  if (views.empty()) return out;
  Reduction r;
  reduce(views, sigma2, s, mu, current, r);
  const Eigen::LLT<Eigen::MatrixXd> Hllt(r.H);
  if (Hllt.info() != Eigen::Success || !r.H.allFinite()) return out;
  out.d_theta = Hllt.solve(r.rhs);
  if (!out.d_theta.allFinite()) return out;
  out.ok = true;
  corrections(r, s, out);
  if (statistics == Statistics::kNone) return out;
  likelihood_statistics(r, Hllt, out);
  if (statistics == Statistics::kFull) full_statistics(views, sigma2, r, Hllt, out);
  return out;
}

}  // namespace handeye::core::detail
