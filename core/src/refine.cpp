#include "handeye/core/refine.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "handeye/core/rotation.hpp"
#include "mixed_system.hpp"
#include "variance_components.hpp"

namespace handeye::core {

using detail::Matrix6d;
using detail::Vector6d;
using detail::ViewGram;

int CameraModelSpec::count() const {
  return (focal_length ? 1 : 0) + (principal_point ? 2 : 0) + (aspect ? 1 : 0) + (k1 ? 1 : 0) + (k2 ? 1 : 0);
}

std::string CameraModelSpec::describe() const {
  std::string s;
  auto add = [&](bool on, const char* name) {
    if (!on) return;
    if (!s.empty()) s += ", ";
    s += name;
  };
  add(focal_length, "f");
  add(principal_point, "cx cy");
  add(aspect, "S_x");
  add(k1, "k1");
  add(k2, "k2");
  return s.empty() ? "none" : s;
}

std::string to_string(VarianceOrigin origin) {
  switch (origin) {
    case VarianceOrigin::kEstimated: return "estimated";
    case VarianceOrigin::kEstimatedWithPrior: return "estimated_with_prior";
    case VarianceOrigin::kDeclared: return "declared";
    case VarianceOrigin::kDefault: return "default";
    case VarianceOrigin::kFixed: return "fixed";
  }
  return "unknown";
}

namespace {

constexpr double kDeg = M_PI / 180.0;

// Left Jacobian of SO(3): exp(w + dw) ~ exp(Jl(w) dw) exp(w).
Eigen::Matrix3d left_jacobian(const Eigen::Vector3d& w) {
  const double t = w.norm();
  const Eigen::Matrix3d K = skew(w);
  if (t < 1e-8) return Eigen::Matrix3d::Identity() + 0.5 * K;
  return Eigen::Matrix3d::Identity() + (1 - std::cos(t)) / (t * t) * K + (t - std::sin(t)) / (t * t * t) * K * K;
}

}  // namespace

ReprojectionModel::ReprojectionModel(const CalibrationProblem& problem, const RefineOptions& options)
    : problem_(problem), options_(options) {
  const std::string camera_mount = camera_mount_name(problem.setup), mask_mount = mask_mount_name(problem.setup);
  for (const char* n : {"rx", "ry", "rz", "tx", "ty", "tz"}) names_.push_back(camera_mount + "." + n);
  auto next = [&] { return static_cast<int>(names_.size()); };
  const CameraModelSpec& m = options_.intrinsics;
  if (m.focal_length) {
    i_f_ = next();
    names_.push_back("focal_length_px");
  }
  if (options_.estimate_mask_pose) {
    i_mask_ = next();
    for (const char* n : {"rx", "ry", "rz", "tx", "ty", "tz"}) names_.push_back(mask_mount + "." + n);
  }
  if (m.principal_point) {
    i_pp_ = next();
    names_.push_back("principal_point_px.x");
    names_.push_back("principal_point_px.y");
  }
  if (m.k1) {
    i_k1_ = next();
    names_.push_back("k1");
  }
  if (m.k2) {
    i_k2_ = next();
    names_.push_back("k2");
  }
  if (m.aspect) {
    i_sx_ = next();
    names_.push_back("scale_factor_x");
  }
  // The held translation is the flange-mounted transform's: the camera's (eye_in_hand) or the mask's.
  // (In eye_to_hand with the mask taught there is nothing to hold.)
  const int held_at = problem.setup != Setup::kEyeToHand ? 3 : i_mask_ >= 0 ? i_mask_ + 3 : -1;
  for (int i = 0; i < next(); ++i) {
    const bool in_block = held_at >= 0 && i >= held_at && i < held_at + 3;
    if (!in_block || !options_.hold_flange_translation[static_cast<std::size_t>(i - held_at)]) free_.push_back(i);
  }
}

ModelParameters ReprojectionModel::plus(const ModelParameters& base, const Eigen::VectorXd& x) const {
  ModelParameters p = base;
  p.flange_T_camera = perturb_left(base.flange_T_camera, x.segment<6>(0));
  if (i_f_ >= 0) p.camera.focal_length_px += x[i_f_];
  if (i_mask_ >= 0) p.base_T_mask = perturb_left(base.base_T_mask, x.segment<6>(i_mask_));
  if (i_pp_ >= 0) p.camera.principal_point_px += x.segment<2>(i_pp_);
  if (i_k1_ >= 0) p.camera.k1 += x[i_k1_];
  if (i_k2_ >= 0) p.camera.k2 += x[i_k2_];
  if (i_sx_ >= 0) p.camera.scale_factor_x += x[i_sx_];
  return p;
}

namespace {

/// d(pixel) / d(pc) of a point at pc (in front of the camera) with its normalised position and
/// distortion factor, weighted by sw.
struct ProjectionDerivative {
  double xn = 0, yn = 0, r2 = 0, d = 1;
  Eigen::Matrix<double, 2, 3> Dpix;
};

using Matrix23d = Eigen::Matrix<double, 2, 3>;

/// a b for a 2x3 a and a 3x3 b, written out (the products' sums in their order; Eigen's small
/// fixed-size product is an out-of-line call per use under the sanitizers).
Matrix23d times(const Matrix23d& a, const Eigen::Matrix3d& b) {
  Matrix23d out;
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = a(r, 0) * b(0, c) + a(r, 1) * b(1, c) + a(r, 2) * b(2, c);
  }
  return out;
}

ProjectionDerivative projection_derivative(const CameraModel& cam, double aspect, const Eigen::Vector3d& pc, double sw) {
  ProjectionDerivative out;
  const double iz = 1.0 / pc.z();
  const double xn = pc.x() * iz, yn = pc.y() * iz;
  const double r2 = xn * xn + yn * yn;
  const double d = 1.0 + cam.k1 * r2 + cam.k2 * r2 * r2;
  const double dd_dr2 = cam.k1 + 2.0 * cam.k2 * r2;
  // d(u, v) / d(xn, yn) (f, aspect applied) times d(xn, yn) / d(pc) = iz [1 0 -xn; 0 1 -yn], weighted.
  const double f = cam.focal_length_px;
  const double n00 = (d + 2 * xn * xn * dd_dr2) * f * aspect, n01 = 2 * xn * yn * dd_dr2 * f * aspect;
  const double n10 = 2 * xn * yn * dd_dr2 * f, n11 = (d + 2 * yn * yn * dd_dr2) * f;
  out.xn = xn;
  out.yn = yn;
  out.r2 = r2;
  out.d = d;
  const double m00 = sw * n00, m01 = sw * n01, m10 = sw * n10, m11 = sw * n11;  // (sw Dn) Dp as Eigen sums it
  out.Dpix << m00 * iz, m01 * iz, m00 * (-xn * iz) + m01 * (-yn * iz), m10 * iz, m11 * iz, m10 * (-xn * iz) + m11 * (-yn * iz);
  return out;
}

/// D skew(v), row by row D_r^T skew(v) = (D_r x v)^T: the same sums as the 2x3 by 3x3 product
/// without its zero terms.
Matrix23d times_skew(const Matrix23d& D, const Eigen::Vector3d& v) {
  Matrix23d out;
  for (int r = 0; r < 2; ++r) {
    out(r, 0) = D(r, 1) * v.z() - D(r, 2) * v.y();
    out(r, 1) = D(r, 2) * v.x() - D(r, 0) * v.z();
    out(r, 2) = D(r, 0) * v.y() - D(r, 1) * v.x();
  }
  return out;
}

}  // namespace

void ReprojectionModel::intrinsic_columns(int row, double sw, double xn, double yn, double r2, double d,
                                          const CameraModel& cam, Eigen::MatrixXd& out) const {
  const double aspect = cam.aspect();
  const double f = cam.focal_length_px;
  if (i_f_ >= 0) {
    out(row, i_f_) = sw * aspect * d * xn;
    out(row + 1, i_f_) = sw * d * yn;
  }
  if (i_pp_ >= 0) {
    out(row, i_pp_) = sw;
    out(row + 1, i_pp_ + 1) = sw;
  }
  if (i_k1_ >= 0) {
    out(row, i_k1_) = sw * aspect * f * xn * r2;
    out(row + 1, i_k1_) = sw * f * yn * r2;
  }
  if (i_k2_ >= 0) {
    out(row, i_k2_) = sw * aspect * f * xn * r2 * r2;
    out(row + 1, i_k2_) = sw * f * yn * r2 * r2;
  }
  if (i_sx_ >= 0) out(row, i_sx_) = sw * aspect / cam.scale_factor_x * f * d * xn;  // u = cx + aspect f d xn
}

void ReprojectionModel::linearise(int k, const ModelParameters& p, const PoseCorrection& delta, const double* w,
                                  Eigen::MatrixXd& out) const {
  const View& v = problem_.views[static_cast<std::size_t>(k)];
  const int np = num_parameters();
  const int n = static_cast<int>(v.points.size());
  out.setZero(2 * n, np + 7);
  // The chain camera <- X <- V <- Z (mask points): V = inv(base_T_flange) in eye_in_hand, base_T_flange
  // in eye_to_hand; the correction always on the robot's reported base_T_flange (noise.hpp).
  const bool to_hand = problem_.setup == Setup::kEyeToHand;
  const Pose base_T_flange = perturb_left(v.base_T_flange, delta);
  const Pose chain = to_hand ? base_T_flange : Pose(base_T_flange.inverse());
  const Eigen::Matrix3d RXt = p.flange_T_camera.linear().transpose();
  const Eigen::Vector3d tX = p.flange_T_camera.translation();
  const Eigen::Matrix3d RXt_RAt = RXt * chain.linear();
  const Eigen::Vector3d tA = base_T_flange.translation();
  const Eigen::Matrix3d Jl = left_jacobian(delta.head<3>());
  const CameraModel& cam = p.camera;
  const double aspect = cam.aspect();
  for (int i = 0; i < n; ++i) {
    const PointObservation& o = v.points[static_cast<std::size_t>(i)];
    const Eigen::Vector3d P = problem_.mask.point_m(o.row, o.col);
    const Eigen::Vector3d RZP = p.base_T_mask.linear() * P;
    const Eigen::Vector3d b = RZP + p.base_T_mask.translation();  // in the mask mount's frame (base; flange in eye_to_hand)
    const Eigen::Vector3d q = chain * b;                             // in the camera mount's frame
    const Eigen::Vector3d pc = RXt * (q - tX);                       // in the camera frame
    const int row = 2 * i;
    const double sw = w ? std::sqrt(w[i]) : 1.0;
    if (!(pc.z() > 0)) {
      out(row, np + 6) = out(row + 1, np + 6) = sw * 1e6;  // behind the camera: a constant penalty
      continue;
    }
    const ProjectionDerivative pd = projection_derivative(cam, aspect, pc, sw);
    const Matrix23d Dq = times(pd.Dpix, RXt);      // d(pixel) / d(q)
    const Matrix23d Db = times(pd.Dpix, RXt_RAt);  // d(pixel) / d(b)
    out.block<2, 3>(row, 0) = times_skew(Dq, q - tX);
    out.block<2, 3>(row, 3) = -Dq;
    if (i_mask_ >= 0) {
      out.block<2, 3>(row, i_mask_) = -times_skew(Db, RZP);
      out.block<2, 3>(row, i_mask_ + 3) = Db;
    }
    intrinsic_columns(row, sw, pd.xn, pd.yn, pd.r2, pd.d, cam, out);
    // The view's pose correction, R_A <- exp(Jl dw) R_A, t_A <- t_A + dt: eye_in_hand q = R_A^T (b - t_A),
    // eye_to_hand q = R_A b + t_A (the rotation error turns the mask about the flange origin).
    if (to_hand) {
      out.block<2, 3>(row, np) = -times(times_skew(Dq, q - tA), Jl);
      out.block<2, 3>(row, np + 3) = Dq;
    } else {
      out.block<2, 3>(row, np) = times(times_skew(Db, b - tA), Jl);
      out.block<2, 3>(row, np + 3) = -Db;
    }
    out.block<2, 1>(row, np + 6) = sw * (cam.project(pc) - o.px);
  }
}

void ReprojectionModel::view(int k, const ModelParameters& p, const PoseCorrection& delta, Eigen::VectorXd& r,
                             Eigen::MatrixXd* J, Eigen::MatrixXd* B) const {
  Eigen::MatrixXd out;
  linearise(k, p, delta, nullptr, out);
  const int np = num_parameters();
  r = out.col(np + 6);
  if (J) *J = out.leftCols(np);
  if (B) *B = out.middleCols(np, 6);
}

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// The state of a solve: parameters, pose corrections, point weights, variances.
struct Solve {
  const CalibrationProblem& problem;
  const ReprojectionModel& model;
  ModelParameters p;
  std::vector<PoseCorrection> delta;
  std::vector<double> w;         // per point, in view order
  std::vector<int> first_point;  // per view: index of its first point in w
  double sigma2 = 1.0;
  Vector6d s = Vector6d::Zero();  // pose sigmas per component

  Solve(const CalibrationProblem& pr, const ReprojectionModel& m, const ModelParameters& start)
      : problem(pr), model(m), p(start), delta(pr.views.size(), PoseCorrection::Zero()) {
    int n = 0;
    for (const View& v : pr.views) {
      first_point.push_back(n);
      n += static_cast<int>(v.points.size());
    }
    w.assign(static_cast<std::size_t>(n), 1.0);
  }
  [[nodiscard]] const double* weights(int k) const { return w.data() + first_point[static_cast<std::size_t>(k)]; }
};

// Per-point 2-D residual (predicted - observed) of view k.
void view_residuals(const CalibrationProblem& problem, int k, const ModelParameters& p, const PoseCorrection& delta,
                    std::vector<Eigen::Vector2d>& out) {
  const View& v = problem.views[static_cast<std::size_t>(k)];
  const Pose camera_T_mask = camera_T_mask_of(problem.setup, perturb_left(v.base_T_flange, delta), p.flange_T_camera, p.base_T_mask);
  out.resize(v.points.size());
  for (std::size_t i = 0; i < v.points.size(); ++i) {
    const Eigen::Vector3d pc = camera_T_mask * problem.mask.point_m(v.points[i].row, v.points[i].col);
    out[i] = pc.z() > 0 ? Eigen::Vector2d(p.camera.project(pc) - v.points[i].px) : Eigen::Vector2d(1e6, 1e6);
  }
}

double objective(const Solve& st, const ModelParameters& p, const std::vector<PoseCorrection>& delta) {
  double pix = 0.0, prior = 0.0;
  std::vector<Eigen::Vector2d> r;
  for (int k = 0; k < static_cast<int>(st.problem.views.size()); ++k) {
    view_residuals(st.problem, k, p, delta[static_cast<std::size_t>(k)], r);
    const double* w = st.weights(k);
    for (std::size_t i = 0; i < r.size(); ++i) pix += w[i] * r[i].squaredNorm();
    for (int j = 0; j < 6; ++j) {
      if (st.s[j] > 0) prior += std::pow(delta[static_cast<std::size_t>(k)][j] / st.s[j], 2);
    }
  }
  return pix / st.sigma2 + prior;
}

// The Gram blocks of the free unknowns only (held ones removed: RefineOptions).
ViewGram free_part(const ViewGram& g, const std::vector<int>& free) {
  ViewGram out = g;
  out.A = g.A(free, free);
  out.C = g.C(free, Eigen::all);
  out.a = g.a(free);
  return out;
}

// A vector / matrix of the free unknowns written into the full order, held entries zero.
Eigen::VectorXd embed(const Eigen::VectorXd& x, const ReprojectionModel& model) {
  if (!model.holds_any()) return x;
  Eigen::VectorXd out = Eigen::VectorXd::Zero(model.num_parameters());
  out(model.free_parameters()) = x;
  return out;
}
Eigen::MatrixXd embed(const Eigen::MatrixXd& m, const ReprojectionModel& model) {
  if (!model.holds_any()) return m;
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(model.num_parameters(), model.num_parameters());
  out(model.free_parameters(), model.free_parameters()) = m;
  return out;
}

// Per view, the Gram blocks of the free unknowns.
std::vector<ViewGram> grams(const Solve& st, bool weighted) {
  std::vector<ViewGram> out(st.problem.views.size());
  Eigen::MatrixXd buf;
  const int np = st.model.num_parameters();
  for (int k = 0; k < static_cast<int>(out.size()); ++k) {
    const PoseCorrection& d = st.delta[static_cast<std::size_t>(k)];
    st.model.linearise(k, st.p, d, weighted ? st.weights(k) : nullptr, buf);
    buf.col(np + 6) -= buf.middleCols(np, 6) * d;  // residual extrapolated to the reported pose
    out[static_cast<std::size_t>(k)] = detail::gram_of(buf, np);
    if (st.model.holds_any()) out[static_cast<std::size_t>(k)] = free_part(out[static_cast<std::size_t>(k)], st.model.free_parameters());
  }
  return out;
}

// Levenberg-Marquardt on the reduced system at fixed weights and variances from the Gram blocks g
// at the current state (empty: computed here). Returns iterations.
int levenberg_marquardt(Solve& st, int max_iterations, bool& converged, std::vector<ViewGram> g) {
  double cost = objective(st, st.p, st.delta);
  double mu = 1e-4;
  bool relinearise = g.empty();
  converged = false;
  int it = 0;
  for (; it < max_iterations; ++it) {
    if (relinearise) g = grams(st, true);
    const detail::MixedSolution sol = detail::solve_mixed(g, st.sigma2, st.s, mu, detail::Statistics::kNone, &st.delta);
    if (!sol.ok) {
      mu = std::max(mu * 10, 1e-6);
      relinearise = false;
      if (mu > 1e12) break;
      continue;
    }
    const ModelParameters p = st.model.plus(st.p, embed(sol.d_theta, st.model));
    const double trial = objective(st, p, sol.delta);
    if (std::isfinite(trial) && trial <= cost) {
      const double gain = cost - trial;
      st.p = p;
      st.delta = sol.delta;
      cost = trial;
      mu = std::max(mu / 5, 1e-12);
      relinearise = true;
      if (gain <= 1e-10 * cost + 1e-300 || sol.d_theta.norm() < 1e-15) {
        converged = true;
        ++it;
        break;
      }
    } else if (std::isfinite(trial) && trial - cost <= 1e-10 * cost) {  // at the minimum within rounding
      converged = true;
      ++it;
      break;
    } else {
      mu *= 5;
      relinearise = false;
      if (mu > 1e12) break;
    }
  }
  return it;
}

// Huber weights from the current residuals; returns the threshold used.
double huber_weights(const Solve& st, double given_threshold, std::vector<double>& w) {
  std::vector<double> err;
  err.reserve(st.w.size());
  std::vector<Eigen::Vector2d> r;
  for (int k = 0; k < static_cast<int>(st.problem.views.size()); ++k) {
    view_residuals(st.problem, k, st.p, st.delta[static_cast<std::size_t>(k)], r);
    for (const auto& e : r) err.push_back(e.norm());
  }
  double threshold = given_threshold;
  if (threshold <= 0) threshold = std::max(3.0 * median(err) / std::sqrt(2.0 * std::log(2.0)), 1e-9);
  w.resize(err.size());
  for (std::size_t i = 0; i < err.size(); ++i) w[i] = err[i] <= threshold ? 1.0 : threshold / err[i];
  return threshold;
}

// A solution whose camera left every plausible value diverged (a model the views cannot carry).
void check_not_diverged(const CalibrationProblem& problem, const ModelParameters& p) {
  const CameraModel& c = p.camera;
  const CameraModel& n = problem.camera;
  const Eigen::Vector2d size = problem.image_size_px ? problem.image_size_px->cast<double>() : Eigen::Vector2d(2.0 * n.principal_point_px);
  const bool f_ok = std::isfinite(c.focal_length_px) && c.focal_length_px > 0.5 * n.focal_length_px &&
                    c.focal_length_px < 2.0 * n.focal_length_px;
  const bool pp_ok = c.principal_point_px.allFinite() && (c.principal_point_px - n.principal_point_px).cwiseAbs().maxCoeff() < 0.25 * size.maxCoeff();
  const bool rest_ok = std::abs(c.k1) < 5 && std::abs(c.k2) < 50 && std::abs(c.scale_factor_x - 1.0) < 0.2 && p.flange_T_camera.matrix().allFinite();
  if (f_ok && pp_ok && rest_ok) return;
  throw CalibrationError(CalibrationErrorKind::kNotConverged,
                         "the refinement diverged: focal length " + std::to_string(c.focal_length_px) + " px, principal point (" +
                             std::to_string(c.principal_point_px.x()) + ", " + std::to_string(c.principal_point_px.y()) + ") px, k1 " +
                             std::to_string(c.k1) + " (nominal focal length " + std::to_string(n.focal_length_px) + " px)");
}

// Which variances are estimated, their starting values and their origin.
struct VariancePlan {
  detail::RemlSettings reml;
  std::array<double, 3> start{1.0, 0.0, 0.0};
  VarianceOrigin flange_origin = VarianceOrigin::kEstimated;
};

VariancePlan plan_variances(const CalibrationProblem& problem, const RefineOptions& o, double sigma2_start) {
  VariancePlan v;
  v.start[0] = sigma2_start;
  const NoiseModelOptions& n = o.noise;
  v.reml.prior_pseudo_observations = n.prior_pseudo_observations;
  v.reml.ratio_lever_m = n.ratio_lever_m;
  v.reml.max_variance[1] = std::pow(n.max_flange.rotation_deg * kDeg, 2);
  v.reml.max_variance[2] = std::pow(n.max_flange.translation_m, 2);
  v.reml.ratio_spread = n.ratio_spread;
  if (!n.pose_corrections) {
    v.reml.free = {true, false, false};
    v.flange_origin = VarianceOrigin::kFixed;
    return v;
  }
  const FlangePoseSigma declared = problem.flange_pose_sigma.value_or(n.default_flange);
  v.start[1] = std::pow(declared.rotation_deg * kDeg, 2);
  v.start[2] = std::pow(declared.translation_m, 2);
  const bool enough = static_cast<int>(problem.views.size()) >= n.min_views_for_flange_estimate;
  if (!n.estimate || !enough) {
    v.reml.free = {true, false, false};
    v.flange_origin = problem.flange_pose_sigma ? VarianceOrigin::kDeclared : VarianceOrigin::kDefault;
    return v;
  }
  if (problem.flange_pose_sigma) {
    v.reml.prior_variance[1] = v.start[1];
    v.reml.prior_variance[2] = v.start[2];
    v.flange_origin = VarianceOrigin::kEstimatedWithPrior;
  }
  // Start an undeclared or zero estimate off the bound, where the score can move it.
  v.start[1] = std::max(v.start[1], std::pow(n.default_flange.rotation_deg * kDeg, 2));
  v.start[2] = std::max(v.start[2], std::pow(n.default_flange.translation_m, 2));
  return v;
}

bool variances_settled(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  if (std::abs(a[0] - b[0]) > 1e-3 * std::max(a[0], b[0])) return false;
  for (int g = 1; g < 3; ++g) {
    if (std::abs(a[g] - b[g]) > 1e-2 * std::max(a[g], b[g]) && std::max(a[g], b[g]) > 1e-300) return false;
  }
  return true;
}

// -2 log predictive density of a view (constants dropped) at the global unknowns moved by dtheta,
// its pose correction integrated out: r^T V^-1 r + log |V| with V = sigma^2 W^-1 + B S B^T, by
// Woodbury from the view's Gram blocks.
double predictive_deviance(const ViewGram& v, const Eigen::VectorXd& dtheta, double sigma2, const Vector6d& s) {
  const double r2 = (v.c + 2.0 * v.a.dot(dtheta) + dtheta.dot(v.A * dtheta)) / sigma2;
  const Vector6d beta = s.cwiseProduct(v.b + v.C.transpose() * dtheta) / sigma2;
  const Matrix6d D = s.asDiagonal() * v.M * s.asDiagonal() / sigma2 + Matrix6d::Identity();
  const Eigen::LLT<Matrix6d> llt(D);
  const double log_det = 2.0 * llt.matrixLLT().diagonal().array().log().sum();
  return r2 - beta.dot(llt.solve(beta)) + log_det + v.residuals * std::log(sigma2);
}

void fill_variances(RefineResult& r, const Solve& st, const detail::RemlResult& reml, const VariancePlan& plan) {
  VarianceComponents& v = r.variances;
  v.pixel_sigma_px = std::sqrt(st.sigma2);
  v.flange.rotation_deg = st.s[0] / kDeg;
  v.flange.translation_m = st.s[3];
  v.pixel_origin = VarianceOrigin::kEstimated;
  v.flange_origin = plan.flange_origin;
  v.redundancy_pixel = reml.redundancy[0];
  v.redundancy_flange_rotation = reml.redundancy[1];
  v.redundancy_flange_translation = reml.redundancy[2];
  v.flange_rotation_unresolved = reml.at_lower_bound[1];
  v.flange_translation_unresolved = reml.at_lower_bound[2];
  v.flange_rotation_at_bound = reml.at_upper_bound[1];
  v.flange_translation_at_bound = reml.at_upper_bound[2];
  r.sigma_px = v.pixel_sigma_px;
}

// Residuals with and without the corrections; each view left out (linearised): its prediction
// at correction 0, its predictive deviance, and the move of the global unknowns (returned).
std::vector<Eigen::VectorXd> residuals_and_folds(RefineResult& r, const Solve& st, const std::vector<ViewGram>& g,
                                                 const detail::MixedSolution& sol) {
  Eigen::VectorXd G = Eigen::VectorXd::Zero(sol.H.rows());
  for (const auto& gk : sol.view_g) G += gk;
  const int np = st.model.num_parameters();
  Eigen::MatrixXd buf;
  double sum = 0, sum_rep = 0, sum_loo = 0;
  int n_total = 0;
  std::vector<Eigen::Vector2d> res;
  std::vector<Eigen::VectorXd> folds;
  for (int k = 0; k < static_cast<int>(st.problem.views.size()); ++k) {
    view_residuals(st.problem, k, st.p, st.delta[static_cast<std::size_t>(k)], res);
    double s2 = 0;
    for (const auto& e : res) s2 += e.squaredNorm();
    r.point_residuals_px.insert(r.point_residuals_px.end(), res.begin(), res.end());
    st.model.linearise(k, st.p, PoseCorrection::Zero(), nullptr, buf);
    const Eigen::VectorXd e0 = buf.col(np + 6);
    const int n = static_cast<int>(res.size());
    double loo = std::numeric_limits<double>::infinity();
    double deviance = loo;
    const Eigen::LLT<Eigen::MatrixXd> llt(sol.H - sol.view_H[static_cast<std::size_t>(k)]);
    if (llt.info() == Eigen::Success) {
      const Eigen::VectorXd dtheta = -llt.solve(G - sol.view_g[static_cast<std::size_t>(k)]);
      loo = (e0 + buf.leftCols(np) * embed(dtheta, st.model)).squaredNorm();
      deviance = predictive_deviance(g[static_cast<std::size_t>(k)], dtheta, st.sigma2, st.s);
      folds.push_back(embed(dtheta, st.model));
    }
    r.view_loo_deviance.push_back(deviance);
    r.view_rms_px.push_back(n ? std::sqrt(s2 / n) : 0.0);
    r.view_rms_reported_px.push_back(n ? std::sqrt(e0.squaredNorm() / n) : 0.0);
    r.view_loo_rms_px.push_back(n ? std::sqrt(loo / n) : 0.0);
    sum += s2;
    sum_rep += e0.squaredNorm();
    sum_loo += loo;
    n_total += n;
  }
  r.points_used = n_total;
  r.rms_px = n_total ? std::sqrt(sum / n_total) : 0.0;
  r.rms_reported_px = n_total ? std::sqrt(sum_rep / n_total) : 0.0;
  r.loo_rms_px = n_total ? std::sqrt(sum_loo / n_total) : 0.0;
  return folds;
}

// The linearised jackknife over the folds, and the ratio of its variance to the noise model's on
// the six axes of flange_T_camera (mean of the per-axis ratios); 0 with fewer than 3 folds.
double view_scatter(RefineResult& r, const std::vector<Eigen::VectorXd>& folds) {
  const int n = static_cast<int>(folds.size());
  const int p = static_cast<int>(r.covariance.rows());
  r.jackknife_covariance = Eigen::MatrixXd::Zero(p, p);
  if (n < 3 || n < static_cast<int>(r.view_loo_rms_px.size())) return 0.0;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(p);
  for (const auto& f : folds) mean += f;
  mean /= n;
  for (const auto& f : folds) r.jackknife_covariance += (f - mean) * (f - mean).transpose();
  r.jackknife_covariance *= (n - 1.0) / n;
  double ratio = 0.0;
  int axes = 0;
  for (int i = 0; i < 6; ++i) {
    if (!(r.covariance(i, i) > 0)) continue;  // held (RefineOptions::hold_flange_translation)
    ratio += r.jackknife_covariance(i, i) / r.covariance(i, i);
    ++axes;
  }
  return axes ? ratio / axes : 0.0;
}

// Fills the result from the solved state: covariance, variances, residuals, leave-one-out.
// g: the Gram blocks at the solved state (weighted).
RefineResult finish(const Solve& st, const std::vector<ViewGram>& g, const detail::RemlResult& reml,
                    const VariancePlan& plan, bool scale_to_scatter) {
  RefineResult r;
  r.parameters = st.p;
  r.pose_corrections = st.delta;
  r.names = st.model.names();
  const detail::MixedSolution sol = detail::solve_mixed(g, st.sigma2, st.s, 0.0, detail::Statistics::kFull);
  if (!sol.ok) {
    throw CalibrationError(CalibrationErrorKind::kNotDetermined,
                           "the data cannot determine every unknown (" + std::to_string(r.names.size()) +
                               " unknowns: " + r.names.front() + " ...): the reduced information matrix is singular");
  }
  r.covariance = embed(sol.covariance, st.model);
  r.covariance_noise_model = r.covariance;
  r.covariance_from_pose_error = embed(sol.covariance_pose, st.model);
  fill_variances(r, st, reml, plan);
  r.view_scatter_ratio = view_scatter(r, residuals_and_folds(r, st, g, sol));
  // Scaled only when the scatter exceeds what sampling alone gives: a jackknife variance over n
  // folds has a relative stddev of about sqrt(2 / (n - 1)); two of those above 1.
  const double n = static_cast<double>(st.problem.views.size());
  if (scale_to_scatter && n > 2 && r.view_scatter_ratio > 1.0 + 2.0 * std::sqrt(2.0 / (n - 1.0))) {
    r.covariance_scale = r.view_scatter_ratio;
    r.covariance *= r.covariance_scale;
  }
  r.point_weights = st.w;
  return r;
}

}  // namespace

RefineResult refine(const CalibrationProblem& problem, const ModelParameters& start, const RefineOptions& options) {
  const ReprojectionModel model(problem, options);
  Solve st(problem, model, start);
  {  // a starting pixel variance from the robust scale of the start's residuals
    std::vector<double> err;
    std::vector<Eigen::Vector2d> r;
    for (int k = 0; k < model.num_views(); ++k) {
      view_residuals(problem, k, st.p, st.delta[static_cast<std::size_t>(k)], r);
      for (const auto& e : r) err.push_back(e.norm());
    }
    st.sigma2 = std::max(std::pow(median(err) / std::sqrt(2.0 * std::log(2.0)), 2), 1e-12);
  }
  const VariancePlan plan = plan_variances(problem, options, st.sigma2);
  std::array<double, 3> var = plan.start;
  st.s = detail::pose_sigmas(var[1], var[2]);
  detail::RemlResult reml;
  bool converged = false;
  int iterations = 0;
  double threshold = 0.0;
  // Early rounds take a few steps only: the weights and variances they are solved for still move.
  int cap = std::min(4, options.max_iterations);
  const int rounds = std::max(1, options.max_reweightings);
  std::vector<ViewGram> g;  // the Gram blocks at the current state (empty: not yet computed)
  for (int round = 0; round < rounds; ++round) {
    // The Gram blocks do not depend on the variances: those of the last estimate start the next round.
    iterations += levenberg_marquardt(st, round + 1 == rounds ? options.max_iterations : cap, converged, std::move(g));
    std::vector<double> w;
    threshold = huber_weights(st, options.huber_threshold_px, w);
    double change = 0.0;
    for (std::size_t i = 0; i < w.size(); ++i) change = std::max(change, std::abs(w[i] - st.w[i]));
    st.w = w;
    g = grams(st, true);
    reml = detail::estimate_variances(g, var, plan.reml);
    const bool settled = reml.ok && variances_settled(var, reml.variance);
    if (reml.ok) var = reml.variance;
    st.sigma2 = var[0];
    st.s = detail::pose_sigmas(var[1], var[2]);
    if (change < 1e-3 && settled) {
      if (converged) break;
      cap = options.max_iterations;
    }
  }
  check_not_diverged(problem, st.p);
  RefineResult r = finish(st, g, reml, plan, options.noise.scale_to_view_scatter);
  r.converged = converged;
  r.iterations = iterations;
  r.huber_threshold_px = threshold;
  return r;
}

RefineResult evaluate(const CalibrationProblem& problem, const ModelParameters& parameters, const RefineOptions& options) {
  const ReprojectionModel model(problem, options);
  Solve st(problem, model, parameters);
  std::vector<double> w;
  const double threshold = huber_weights(st, options.huber_threshold_px, w);
  st.w = w;
  const VariancePlan plan = plan_variances(problem, options, 1.0);
  std::array<double, 3> var = plan.start;
  const std::vector<ViewGram> g = grams(st, true);
  // A starting pixel variance from the residuals at the given parameters.
  double c = 0;
  int n = 0;
  for (const auto& v : g) {
    c += v.c;
    n += v.residuals;
  }
  var[0] = std::max(c / std::max(1, n), 1e-12);
  const detail::RemlResult reml = detail::estimate_variances(g, var, plan.reml);
  if (reml.ok) var = reml.variance;
  st.sigma2 = var[0];
  st.s = detail::pose_sigmas(var[1], var[2]);
  RefineResult r = finish(st, g, reml, plan, options.noise.scale_to_view_scatter);
  r.huber_threshold_px = threshold;
  return r;
}

Eigen::MatrixXd cramer_rao_bound(const CalibrationProblem& problem, const ModelParameters& truth,
                                 const RefineOptions& options, double sigma_px, const FlangePoseSigma& flange) {
  const ReprojectionModel model(problem, options);
  Solve st(problem, model, truth);
  st.sigma2 = sigma_px * sigma_px;
  st.s = detail::pose_sigmas(std::pow(flange.rotation_deg * kDeg, 2), std::pow(flange.translation_m, 2));
  const detail::MixedSolution sol = detail::solve_mixed(grams(st, false), st.sigma2, st.s, 0.0, detail::Statistics::kFull);
  if (!sol.ok) return Eigen::MatrixXd::Constant(model.num_parameters(), model.num_parameters(), INFINITY);
  return embed(sol.covariance, model);
}

std::vector<Eigen::MatrixXd> view_information(const CalibrationProblem& problem, const ModelParameters& parameters,
                                              const RefineOptions& options, double sigma_px,
                                              const FlangePoseSigma& flange) {
  const ReprojectionModel model(problem, options);
  const Solve st(problem, model, parameters);
  const Vector6d s = detail::pose_sigmas(std::pow(flange.rotation_deg * kDeg, 2), std::pow(flange.translation_m, 2));
  std::vector<Eigen::MatrixXd> out;
  out.reserve(problem.views.size());
  for (const ViewGram& g : grams(st, false)) out.push_back(embed(detail::reduced_information(g, sigma_px * sigma_px, s), model));
  return out;
}

}  // namespace handeye::core
