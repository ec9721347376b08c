// evaluate_consistency and detect_convention (import_conventions.hpp).
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "handeye/cli/import_conventions.hpp"
#include "handeye/core/calibrate.hpp"

namespace handeye::cli::importer {

namespace {

using core::Pose;

// The mask's points carried into the camera: by the robot chain (A_k X)^-1 Z, and as measured
// (B_k^-1, precomputed).
struct ChainProblem {
  const std::vector<Pose>& A;
  const std::vector<Eigen::Vector3d>& points;
  std::vector<std::vector<Eigen::Vector3d>> measured;  // [view][point], camera frame

  ChainProblem(const std::vector<Pose>& a, const std::vector<Pose>& b, const std::vector<Eigen::Vector3d>& pts)
      : A(a), points(pts) {
    for (const Pose& B : b) {
      const Pose camera_T_mask = B.inverse();
      std::vector<Eigen::Vector3d> q;
      for (const auto& p : pts) q.push_back(camera_T_mask * p);
      measured.push_back(std::move(q));
    }
  }
};

void apply_step(const Pose& X, const Pose& Z, const Eigen::Matrix<double, 12, 1>& d, Pose& Xo, Pose& Zo) {
  Xo = core::perturb_left(X, d.head<6>());
  Zo = core::perturb_left(Z, d.tail<6>());
}

using Mat12 = Eigen::Matrix<double, 12, 12>;
using Vec12 = Eigen::Matrix<double, 12, 1>;

// The normal equations of the residuals with respect to the left updates of X and Z
// (core::perturb_left: R <- exp(w) R, t <- t + v), and the cost. The residual of a point,
// r = R_X^T f - q with f = R_A^T (Z p - t_A) - t_X, has the norm of R_X r = f - R_X q for every
// R_X, and that form has the simpler Jacobian
//   d / d w_X = [R_X q]x,  d / d v_X = -I,  d / d w_Z = -R_A^T [R_Z p]x,  d / d v_Z = R_A^T.
double normal_equations(const ChainProblem& pb, const Pose& X, const Pose& Z, Mat12& H, Vec12& g) {
  // J = [S_a, -I, -P S_z, P] with S_a = [R_X q]x, S_z = [R_Z p]x, P = R_A^T; J^T J by blocks
  // (S^T = -S, P^T P = I, S^T S = |v|^2 I - v v^T).
  H.setZero();
  g.setZero();
  double cost = 0.0;
  const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
  for (std::size_t k = 0; k < pb.A.size(); ++k) {
    const Eigen::Matrix3d P = pb.A[k].linear().transpose();
    for (std::size_t i = 0; i < pb.points.size(); ++i) {
      const Eigen::Vector3d z = Z.linear() * pb.points[i];
      const Eigen::Vector3d f = P * (z + Z.translation() - pb.A[k].translation()) - X.translation();
      const Eigen::Vector3d a = X.linear() * pb.measured[k][i];
      const Eigen::Vector3d r = f - a;
      const Eigen::Matrix3d Sa = core::skew(a), Sz = core::skew(z), PSz = P * Sz;
      H.block<3, 3>(0, 0) += a.squaredNorm() * I - a * a.transpose();
      H.block<3, 3>(0, 3) += Sa;
      H.block<3, 3>(0, 6) += Sa * PSz;
      H.block<3, 3>(0, 9) -= Sa * P;
      H.block<3, 3>(3, 3) += I;
      H.block<3, 3>(3, 6) += PSz;
      H.block<3, 3>(3, 9) -= P;
      H.block<3, 3>(6, 6) += z.squaredNorm() * I - z * z.transpose();
      H.block<3, 3>(6, 9) += Sz;
      H.block<3, 3>(9, 9) += I;
      const Eigen::Vector3d Ptr = P.transpose() * r;
      g.segment<3>(0) -= Sa * r;
      g.segment<3>(3) -= r;
      g.segment<3>(6) += Sz * Ptr;
      g.segment<3>(9) += Ptr;
      cost += r.squaredNorm();
    }
  }
  H.triangularView<Eigen::StrictlyLower>() = H.transpose().triangularView<Eigen::StrictlyLower>();
  return cost;
}

double cost_at(const ChainProblem& pb, const Pose& X, const Pose& Z) {
  double cost = 0.0;
  for (std::size_t k = 0; k < pb.A.size(); ++k) {
    const Pose predicted = (pb.A[k] * X).inverse() * Z;
    for (std::size_t i = 0; i < pb.points.size(); ++i) cost += (predicted * pb.points[i] - pb.measured[k][i]).squaredNorm();
  }
  return cost;
}

// Levenberg-Marquardt on the 12 parameters of X and Z.
double refine(const ChainProblem& pb, Pose& X, Pose& Z) {
  Mat12 H;
  Vec12 g;
  double cost = normal_equations(pb, X, Z, H, g);
  double lambda = 1e-3;
  for (int iter = 0; iter < 50; ++iter) {
    const double scale = std::max(H.diagonal().maxCoeff(), 1e-12);
    bool improved = false;
    for (int tries = 0; tries < 10 && !improved; ++tries) {
      Mat12 M = H;
      M.diagonal().array() += lambda * (H.diagonal().array() + 1e-9 * scale);
      const Vec12 step = -M.ldlt().solve(g);
      Pose Xn, Zn;
      apply_step(X, Z, step, Xn, Zn);
      const double cn = cost_at(pb, Xn, Zn);
      if (std::isfinite(cn) && cn < cost) {
        const double gain = cost - cn;
        X = Xn;
        Z = Zn;
        lambda = std::max(lambda / 3, 1e-12);
        improved = true;
        if (gain <= 1e-10 * cn || step.norm() < 1e-12) return cn;
        cost = normal_equations(pb, X, Z, H, g);
      } else {
        lambda *= 4;
      }
    }
    if (!improved) break;
  }
  return cost;
}

// A start for translation-rich data: the flange positions against the camera positions in the
// mask frame give base_T_mask's rotation (Kabsch, proper rotation), then X's rotation by averaging
// and both translations by linear least squares.
std::pair<Pose, Pose> translation_fit_start(const std::vector<Pose>& A, const std::vector<Pose>& B) {
  const std::size_t n = A.size();
  Eigen::Vector3d pa = Eigen::Vector3d::Zero(), pb = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    pa += A[k].translation();
    pb += B[k].translation();
  }
  pa /= static_cast<double>(n);
  pb /= static_cast<double>(n);
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < n; ++k) H += (B[k].translation() - pb) * (A[k].translation() - pa).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d RZ = svd.matrixV() * D * svd.matrixU().transpose();
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < n; ++k) sum += A[k].linear().transpose() * RZ * B[k].linear();
  const Eigen::Matrix3d RX = core::nearest_rotation(sum);
  // R_A t_X - t_Z = R_Z t_B - t_A
  Eigen::MatrixXd M(3 * n, 6);
  Eigen::VectorXd rhs(3 * n);
  for (std::size_t k = 0; k < n; ++k) {
    M.block<3, 3>(3 * k, 0) = A[k].linear();
    M.block<3, 3>(3 * k, 3) = -Eigen::Matrix3d::Identity();
    rhs.segment<3>(3 * k) = RZ * B[k].translation() - A[k].translation();
  }
  const Eigen::VectorXd t = M.colPivHouseholderQr().solve(rhs);
  return {core::make_pose(RX, t.head<3>()), core::make_pose(RZ, t.tail<3>())};
}

bool rotates_about_two_axes(const std::vector<Pose>& B) {
  Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
  for (const Pose& b : B) {
    const Eigen::Vector3d w = core::matrix_to_rotation_vector(B.front().linear().transpose() * b.linear());
    S += w * w.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(S);
  return std::sqrt(std::max(es.eigenvalues()[1], 0.0)) > 5.0 * M_PI / 180.0;
}

bool same_poses(const std::vector<Pose>& a, const std::vector<Pose>& b) {
  for (std::size_t k = 0; k < a.size(); ++k) {
    if ((a[k].matrix() - b[k].matrix()).cwiseAbs().maxCoeff() > 1e-9) return false;
  }
  return true;
}

}  // namespace

Consistency evaluate_consistency(const std::vector<Pose>& A, const std::vector<Pose>& B,
                                 const std::vector<Eigen::Vector3d>& mask_points_m) {
  Consistency c;
  c.views = static_cast<int>(A.size());
  if (A.empty() || A.size() != B.size() || mask_points_m.empty()) return c;
  const ChainProblem pb(A, B, mask_points_m);
  std::vector<std::pair<Pose, Pose>> starts;
  if (A.size() >= 3) {
    try {
      starts.push_back(core::solve_ax_zb(A, B));
    } catch (const std::exception&) {
      // degenerate for the closed form: the translation fit still starts
    }
  }
  starts.push_back(translation_fit_start(A, B));
  double best = std::numeric_limits<double>::infinity();
  for (auto [X, Z] : starts) {
    const double cost = refine(pb, X, Z);
    if (cost < best) {
      best = cost;
      c.flange_T_camera = X;
      c.base_T_mask = Z;
    }
  }
  const double n = static_cast<double>(A.size());
  c.mask_rms_m = std::sqrt(best / (n * static_cast<double>(mask_points_m.size())));
  double rot2 = 0.0, tr2 = 0.0;
  for (std::size_t k = 0; k < A.size(); ++k) {
    const Pose left = A[k] * c.flange_T_camera, right = c.base_T_mask * B[k];
    rot2 += std::pow(core::rotation_error_deg(left, right), 2);
    tr2 += (left.translation() - right.translation()).squaredNorm();
  }
  c.rotation_rms_deg = std::sqrt(rot2 / n);
  c.translation_rms_m = std::sqrt(tr2 / n);
  c.two_rotation_axes = rotates_about_two_axes(B);
  return c;
}

ConventionDecision detect_convention(const std::vector<RawPose>& robot, const std::vector<Pose>& mask_T_camera,
                                     const std::vector<Eigen::Vector3d>& mask_points_m,
                                     const std::vector<Convention>& candidates,
                                     const ConventionConstraints& constraints, const DetectionOptions& options,
                                     core::Setup setup) {
  ConventionDecision d;
  std::vector<std::vector<Pose>> readings;
  for (const Convention& c : candidates) {
    std::vector<Pose> A;
    for (const RawPose& r : robot) A.push_back(core::eye_in_hand_form(setup, apply_convention(r, c)));
    bool merged = false;
    for (std::size_t g = 0; g < readings.size() && !merged; ++g) {
      if (same_poses(readings[g], A)) {
        d.ranked[g].conventions.push_back(c);
        d.ranked[g].allowed = d.ranked[g].allowed || satisfies(c, constraints);
        merged = true;
      }
    }
    if (merged) continue;
    readings.push_back(A);
    d.ranked.push_back({{c}, {}, satisfies(c, constraints)});
  }
  for (std::size_t g = 0; g < readings.size(); ++g) {
    d.ranked[g].figures = evaluate_consistency(readings[g], mask_T_camera, mask_points_m);
  }
  std::stable_sort(d.ranked.begin(), d.ranked.end(), [](const RankedReading& a, const RankedReading& b) {
    return a.figures.mask_rms_m < b.figures.mask_rms_m;
  });
  for (std::size_t g = 0; g < d.ranked.size(); ++g) {
    // Put the allowed conventions of a merged reading first, so that best() reads as stated.
    std::stable_partition(d.ranked[g].conventions.begin(), d.ranked[g].conventions.end(),
                          [&](const Convention& c) { return satisfies(c, constraints); });
    if (!d.ranked[g].allowed) continue;
    if (d.chosen < 0) {
      d.chosen = static_cast<int>(g);
    } else if (d.runner_up < 0) {
      d.runner_up = static_cast<int>(g);
    }
  }
  if (d.chosen < 0) return d;  // kInconsistent: nothing obeys the constraints
  const double best = d.best().figures.mask_rms_m + options.floor_m;
  if (d.runner_up >= 0) d.margin = (d.ranked[static_cast<std::size_t>(d.runner_up)].figures.mask_rms_m + options.floor_m) / best;
  for (int g = 0; g < d.chosen; ++g) {
    if (best / (d.ranked[static_cast<std::size_t>(g)].figures.mask_rms_m + options.floor_m) >= options.min_margin) {
      d.contradicting = g;
      break;
    }
  }
  if (d.contradicting >= 0) {
    d.verdict = DetectionVerdict::kContradicted;
  } else if (!(d.best().figures.mask_rms_m <= options.max_mask_rms_m)) {
    d.verdict = DetectionVerdict::kInconsistent;
  } else if (d.margin < options.min_margin || (robot.size() < 3 && d.runner_up >= 0)) {
    d.verdict = DetectionVerdict::kAmbiguous;
  } else {
    d.verdict = DetectionVerdict::kChosen;
  }
  return d;
}

}  // namespace handeye::cli::importer
