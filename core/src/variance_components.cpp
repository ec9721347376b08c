#include "variance_components.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace handeye::core::detail {

Vector6d pose_sigmas(double rotation_variance, double translation_variance) {
  Vector6d s;
  s << Eigen::Vector3d::Constant(std::sqrt(std::max(0.0, rotation_variance))),
      Eigen::Vector3d::Constant(std::sqrt(std::max(0.0, translation_variance)));
  return s;
}

namespace {

constexpr double kMinPixelVariance = 1e-12;  // sigma_px 1e-6 px: exact data stays well conditioned
// A pose variance whose effect on a view's pixels (s^2 |B|^2) is below this fraction of the pixel
// variance is unresolved.
constexpr double kUnresolvedFraction = 1e-6;

struct Evaluation {
  bool ok = false;
  double l = -INFINITY;
  Eigen::Vector3d score = Eigen::Vector3d::Zero();
  Eigen::Vector3d observed = Eigen::Vector3d::Zero();  // the Foerstner numerators (prior included)
  Eigen::Vector3d redundancy = Eigen::Vector3d::Zero();
};

class Reml {
 public:
  Reml(const std::vector<ViewGram>& views, const RemlSettings& settings) : views_(views), settings_(settings) {
    for (const ViewGram& v : views) {
      N_ += v.residuals;
      for (int g = 0; g < 2; ++g) m_[g] = std::max(m_[g], v.M.block<3, 3>(3 * g, 3 * g).trace() / 3.0);
    }
    p_ = views.empty() ? 0 : static_cast<int>(views.front().A.rows());
  }

  [[nodiscard]] double lower(int g, const Eigen::Vector3d& eta) const {
    if (g == 0) return std::log(kMinPixelVariance);
    const double m = m_[g - 1];
    return m > 0 ? std::log(kUnresolvedFraction * std::exp(eta[0]) / m) : std::log(1e-30);
  }

  [[nodiscard]] double upper(int g) const { return std::log(settings_.max_variance[static_cast<std::size_t>(g)]); }

  [[nodiscard]] Eigen::Vector3d clamp(Eigen::Vector3d eta) const {
    for (int g = 0; g < 3; ++g) eta[g] = std::clamp(eta[g], lower(g, eta), upper(g));
    return eta;
  }

  [[nodiscard]] Evaluation evaluate(const Eigen::Vector3d& eta) const {
    Evaluation e;
    const double s2 = std::exp(eta[0]);
    const MixedSolution sol = solve_mixed(views_, s2, pose_sigmas(std::exp(eta[1]), std::exp(eta[2])), 0.0, Statistics::kLikelihood);
    if (!sol.ok) return e;
    const double K3 = 3.0 * static_cast<double>(views_.size());
    e.redundancy[1] = K3 - sol.trace_cov_u[0];
    e.redundancy[2] = K3 - sol.trace_cov_u[1];
    e.redundancy[0] = N_ - p_ - e.redundancy[1] - e.redundancy[2];
    e.observed[0] = sol.penalised - sol.prior_term;
    e.observed[1] = sol.prior_groups[1];
    e.observed[2] = sol.prior_groups[2];
    e.l = -0.5 * (N_ * eta[0] + sol.log_det_D + sol.log_det_H + sol.penalised);
    e.score = 0.5 * (e.observed - e.redundancy);
    const double nu = settings_.prior_pseudo_observations;
    for (int g = 1; g < 3; ++g) {
      if (!settings_.prior_variance[g] || nu <= 0) continue;
      const double b = *settings_.prior_variance[g] * std::exp(-eta[g]);
      e.l += 0.5 * nu * (-eta[g] - b);
      e.score[g] += 0.5 * nu * (b - 1.0);
      e.observed[g] += nu * b;
      e.redundancy[g] += nu;
    }
    if (settings_.ratio_lever_m > 0 && settings_.free[1] && settings_.free[2] && !settings_.prior_variance[1]) {
      const double tau = std::log(settings_.ratio_spread);
      const double x = 0.5 * (eta[2] - eta[1]) - std::log(settings_.ratio_lever_m);
      e.l -= 0.5 * x * x / (tau * tau);
      e.score[2] -= 0.5 * x / (tau * tau);
      e.score[1] += 0.5 * x / (tau * tau);
    }
    e.ok = std::isfinite(e.l);
    return e;
  }

  // Free components not held at a bound by a score pointing beyond it. (A component pinned at
  // its upper bound left in the Newton step makes the step of the others wrong: they then
  // converge linearly, and the score test never passes.)
  [[nodiscard]] std::vector<int> active(const Eigen::Vector3d& eta, const Evaluation& e) const {
    std::vector<int> out;
    for (int g = 0; g < 3; ++g) {
      if (!settings_.free[g]) continue;
      if (eta[g] <= lower(g, eta) + 1e-9 && e.score[g] <= 0) continue;
      if (eta[g] >= upper(g) - 1e-9 && e.score[g] >= 0) continue;
      out.push_back(g);
    }
    return out;
  }

  // Newton step on the active components (forward-difference Hessian of the analytic score: one
  // evaluation per component; the step needs its direction, not its last digits).
  [[nodiscard]] Eigen::Vector3d newton_step(const Eigen::Vector3d& eta, const Evaluation& e,
                                            const std::vector<int>& act) const {
    const int n = static_cast<int>(act.size());
    Eigen::MatrixXd Hs(n, n);
    const double h = 1e-4;
    for (int j = 0; j < n; ++j) {
      Eigen::Vector3d ep = eta;
      ep[act[j]] += h;
      const Evaluation a = evaluate(ep);
      for (int i = 0; i < n; ++i) Hs(i, j) = a.ok ? (a.score[act[i]] - e.score[act[i]]) / h : 0.0;
    }
    Eigen::MatrixXd negH = -0.5 * (Hs + Hs.transpose());
    Eigen::VectorXd g(n);
    for (int i = 0; i < n; ++i) g[i] = e.score[act[i]];
    // Levenberg: make the negative Hessian positive definite.
    double lambda = 0.0;
    for (int tries = 0; tries < 20; ++tries) {
      Eigen::MatrixXd Mt = negH;
      Mt.diagonal().array() += lambda;
      const Eigen::LLT<Eigen::MatrixXd> llt(Mt);
      if (llt.info() == Eigen::Success) {
        const Eigen::VectorXd d = llt.solve(g);
        Eigen::Vector3d step = Eigen::Vector3d::Zero();
        for (int i = 0; i < n; ++i) step[act[i]] = std::clamp(d[i], -3.0, 3.0);
        return step;
      }
      lambda = lambda == 0 ? 1e-3 * (1.0 + negH.diagonal().cwiseAbs().maxCoeff()) : 10 * lambda;
    }
    return Eigen::Vector3d::Zero();
  }

  // Foerstner step: each active variance <- its observed / redundancy.
  [[nodiscard]] static Eigen::Vector3d foerstner_step(const Evaluation& e, const std::vector<int>& act) {
    Eigen::Vector3d step = Eigen::Vector3d::Zero();
    for (int g : act) {
      if (e.redundancy[g] > 1e-12 && e.observed[g] > 0) step[g] = std::clamp(std::log(e.observed[g] / e.redundancy[g]), -3.0, 3.0);
      else step[g] = -3.0;
    }
    return step;
  }

 private:
  const std::vector<ViewGram>& views_;
  const RemlSettings& settings_;
  double N_ = 0.0;
  int p_ = 0;
  double m_[2] = {0.0, 0.0};
};

}  // namespace

RemlResult estimate_variances(const std::vector<ViewGram>& views, std::array<double, 3> start,
                              const RemlSettings& settings) {
  RemlResult out;
  out.variance = start;
  if (views.empty()) return out;
  const Reml reml(views, settings);
  Eigen::Vector3d eta;
  for (int g = 0; g < 3; ++g) eta[g] = std::log(std::max(start[g], 1e-300));
  eta = reml.clamp(eta);
  Evaluation e = reml.evaluate(eta);
  if (!e.ok) return out;
  for (int it = 0; it < settings.max_iterations; ++it) {
    out.iterations = it + 1;
    const std::vector<int> act = reml.active(eta, e);
    double worst = 0.0;
    for (int g : act) worst = std::max(worst, std::abs(e.score[g]));
    if (act.empty() || worst < 1e-4) break;  // the score counts pseudo-observations: 1e-4 is nothing
    bool moved = false;
    for (const Eigen::Vector3d& step : {reml.newton_step(eta, e, act), Reml::foerstner_step(e, act)}) {
      Eigen::Vector3d trial = reml.clamp(eta + step);
      for (int half = 0; half < 8 && !moved; ++half) {
        const Evaluation t = reml.evaluate(trial);
        if (t.ok && t.l >= e.l - 1e-12 * std::abs(e.l)) {
          moved = (trial - eta).cwiseAbs().maxCoeff() > 1e-12;
          eta = trial;
          e = t;
          break;
        }
        trial = reml.clamp(eta + (trial - eta) * 0.5);
      }
      if (moved) break;
    }
    if (!moved) break;
  }
  for (int g = 0; g < 3; ++g) {
    out.variance[g] = std::exp(eta[g]);
    const bool prior = g > 0 && settings.prior_variance[g] && settings.prior_pseudo_observations > 0;
    out.redundancy[g] = e.redundancy[g] - (prior ? settings.prior_pseudo_observations : 0.0);
    out.at_lower_bound[g] = settings.free[g] && eta[g] <= reml.lower(g, eta) + 1e-6;
    out.at_upper_bound[g] = settings.free[g] && eta[g] >= reml.upper(g) - 1e-6;
  }
  out.ok = true;
  return out;
}

}  // namespace handeye::core::detail
