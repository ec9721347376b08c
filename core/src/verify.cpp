#include "handeye/core/verify.hpp"

#include <Eigen/Cholesky>
#include <boost/math/distributions/chi_squared.hpp>
#include <boost/math/distributions/fisher_f.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"

namespace handeye::core {

namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
constexpr double kDeg = M_PI / 180.0;

// A rate in percent to two significant digits ("0.1", "0.0001"): fixed decimals showed 1e-6 as 0.00.
std::string percent(double rate) {
  std::ostringstream s;
  s.precision(2);
  s << 100 * rate;
  return s.str();
}

std::string fixed(double v, int precision) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

bool has(const std::vector<std::string>& names, const std::string& n) {
  return std::find(names.begin(), names.end(), n) != names.end();
}

// The refinement's options that give `names` (the stored covariance's order).
RefineOptions options_for(const StoredModel& m) {
  RefineOptions o;
  o.estimate_mask_pose = has(m.names, mask_mount_name(m.setup) + ".rx");
  o.intrinsics.focal_length = has(m.names, "focal_length_px");
  o.intrinsics.principal_point = has(m.names, "principal_point_px.x");
  o.intrinsics.k1 = has(m.names, "k1");
  o.intrinsics.k2 = has(m.names, "k2");
  o.intrinsics.aspect = has(m.names, "scale_factor_x");
  return o;
}

void check_inputs(const StoredModel& model, const std::vector<View>& views, double false_alarm_rate) {
  if (views.empty()) throw std::invalid_argument("check: no view to check the result on");
  for (std::size_t k = 0; k < views.size(); ++k) {
    if (views[k].points.size() < 6) {
      throw std::invalid_argument("check: view " + std::to_string(k + 1) + " has " + std::to_string(views[k].points.size()) +
                                  " mask points (at least 6 are needed)");
    }
  }
  const auto n = static_cast<Eigen::Index>(model.names.size());
  if (n < 6 || model.covariance.rows() != n || model.covariance.cols() != n || !model.covariance.allFinite()) {
    throw std::invalid_argument("check: the stored covariance (" + std::to_string(model.covariance.rows()) + " x " +
                                std::to_string(model.covariance.cols()) + ") does not match its " + std::to_string(n) +
                                " named unknowns");
  }
  if (!(model.pixel_sigma_px > 0) || !std::isfinite(model.pixel_sigma_px)) {
    throw std::invalid_argument("check: the stored pixel sigma " + std::to_string(model.pixel_sigma_px) + " px is not positive");
  }
  if (!(false_alarm_rate > 0 && false_alarm_rate < 0.5)) {
    throw std::invalid_argument("check: false alarm rate " + std::to_string(false_alarm_rate) + " is outside (0, 0.5)");
  }
}

// One view's linearisation at the stored model, with zero pose correction.
struct ViewTerms {
  Eigen::VectorXd e;       // predicted - observed, 2 per point
  Eigen::MatrixXd J;       // with respect to the global unknowns
  Eigen::MatrixXd B;       // with respect to the flange pose correction
  Eigen::MatrixXd P;       // 6 x 2n: d = P e, P = -(B^T B)^-1 B^T
  Eigen::VectorXd mm_per_px;  // per point: depth / focal length, in mm
};

}  // namespace

std::string to_string(CheckVerdict verdict) { return verdict == CheckVerdict::kHolds ? "holds" : "drifted"; }

StoredModel stored_model_of(const CalibrationResult& r) {
  StoredModel m;
  m.setup = r.setup;
  m.flange_T_camera = r.flange_T_camera;
  m.base_T_mask = r.base_T_mask;
  m.mask_pose_estimated = r.mask_pose_estimated;
  m.camera = r.camera;
  m.names = r.refinement.names;
  m.covariance = r.refinement.covariance;
  m.pixel_sigma_px = r.noise.pixel_sigma_px;
  m.flange = r.noise.flange;
  m.pixel_dof = r.noise.redundancy_pixel;
  if (r.noise.flange_origin == VarianceOrigin::kEstimated || r.noise.flange_origin == VarianceOrigin::kEstimatedWithPrior) {
    m.flange_rotation_dof = r.noise.redundancy_flange_rotation;
    m.flange_translation_dof = r.noise.redundancy_flange_translation;
  }
  return m;
}

namespace {

/// The noise the check expects: pixel variance and the flange pose error's diagonal (rad^2, m^2).
struct ExpectedNoise {
  double s2 = 0;
  Eigen::Matrix<double, 6, 1> sdiag;
};

ExpectedNoise expected_noise(const StoredModel& model) {
  ExpectedNoise n;
  n.s2 = model.pixel_sigma_px * model.pixel_sigma_px;
  const double sr = model.flange.rotation_deg * kDeg, st = model.flange.translation_m;
  n.sdiag << sr * sr, sr * sr, sr * sr, st * st, st * st, st * st;
  return n;
}

/// Sums over a view's points (or all views): squared error and its expected value, in px^2 and mm^2.
struct ErrorSums {
  double e2 = 0, var = 0, mm2 = 0, var_mm = 0;
  void add(const ErrorSums& o) {
    e2 += o.e2;
    var += o.var;
    mm2 += o.mm2;
    var_mm += o.var_mm;
  }
};

/// One view's linearisation at the stored model (`t`), its figures, and its sums.
ErrorSums view_figures(const StoredModel& model, const MaskSpec& mask, const View& v, const ExpectedNoise& noise, ViewTerms& t,
                       CheckViewFigures& f) {
  const Matrix6d BtB = t.B.transpose() * t.B;
  t.P = -BtB.ldlt().solve(t.B.transpose());
  const Pose camera_T_mask = camera_T_mask_of(model.setup, v.base_T_flange, model.flange_T_camera, model.base_T_mask);
  const int np = static_cast<int>(v.points.size());
  t.mm_per_px.resize(np);
  // Sigma_k's diagonal: pixel noise, pose error and the stored uncertainty, per coordinate.
  const Eigen::MatrixXd JC = t.J * model.covariance;
  const Eigen::MatrixXd BS = t.B * noise.sdiag.asDiagonal();
  f.points = np;
  ErrorSums sums;
  for (int i = 0; i < np; ++i) {
    const auto& point = v.points[static_cast<std::size_t>(i)];
    const double z = (camera_T_mask * mask.point_m(point.row, point.col)).z();
    t.mm_per_px[i] = 1e3 * z / model.camera.focal_length_px;
    double pe2 = 0, pvar = 0;
    for (int c = 0; c < 2; ++c) {
      const int row = 2 * i + c;
      pe2 += t.e[row] * t.e[row];
      pvar += noise.s2 + BS.row(row).dot(t.B.row(row)) + JC.row(row).dot(t.J.row(row));
    }
    const double mm2_per_px2 = t.mm_per_px[i] * t.mm_per_px[i];
    sums.add({pe2, pvar, pe2 * mm2_per_px2, pvar * mm2_per_px2});
  }
  f.rms_px = std::sqrt(sums.e2 / np);
  f.expected_rms_px = std::sqrt(sums.var / np);
  f.rms_mm = std::sqrt(sums.mm2 / np);
  const Eigen::Matrix<double, 6, 1> d = t.P * t.e;
  f.rotation_deg = d.head<3>() / kDeg;
  f.translation_mm = d.tail<3>() * 1e3;
  return sums;
}

/// The statistic over the stacked flange corrections d: d^T Cov(d)^-1 d, and the degrees of freedom
/// of the variance estimate that scales Cov(d) (Satterthwaite).
void stacked_statistic(const StoredModel& model, const std::vector<ViewTerms>& terms, const ExpectedNoise& noise, PredictionCheck& out) {
  // The stacked d and its covariance: per view P (s2 I) P^T + S (P B = -I), and across views the
  // stored uncertainty (P_k J_k) C (P_l J_l)^T.
  const int n = static_cast<int>(terms.size());
  const int dim = 6 * n;
  Eigen::VectorXd d(dim);
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::MatrixXd PJ(dim, static_cast<Eigen::Index>(model.names.size()));
  // The parts of Cov(d) each estimated variance scales: pixel, flange rotation, flange translation.
  Eigen::MatrixXd part_px = Eigen::MatrixXd::Zero(dim, dim), part_r = part_px, part_t = part_px;
  for (int k = 0; k < n; ++k) {
    const ViewTerms& t = terms[static_cast<std::size_t>(k)];
    d.segment<6>(6 * k) = t.P * t.e;
    part_px.block<6, 6>(6 * k, 6 * k) = noise.s2 * t.P * t.P.transpose();
    part_r.block<3, 3>(6 * k, 6 * k) = noise.sdiag.head<3>().asDiagonal();
    part_t.block<3, 3>(6 * k + 3, 6 * k + 3) = noise.sdiag.tail<3>().asDiagonal();
    cov.block<6, 6>(6 * k, 6 * k) = part_px.block<6, 6>(6 * k, 6 * k) + Matrix6d(noise.sdiag.asDiagonal());
    PJ.middleRows(6 * k, 6) = t.P * t.J;
  }
  cov += PJ * model.covariance * PJ.transpose();
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(cov);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all()) {
    throw std::invalid_argument("check: the predicted covariance is singular (a zero flange pose sigma and pixel sigma?)");
  }
  out.statistic = d.dot(ldlt.solve(d));
  out.degrees_of_freedom = dim;
  // Satterthwaite: each group's share of E[T] = dim, and its variance estimate's dof.
  double inv_nu = 0;
  const std::pair<const Eigen::MatrixXd*, double> groups[] = {
      {&part_px, model.pixel_dof}, {&part_r, model.flange_rotation_dof}, {&part_t, model.flange_translation_dof}};
  for (const auto& [part, r] : groups) {
    const double w = ldlt.solve(*part).trace() / dim;
    if (r > 0 && std::isfinite(r)) inv_nu += w * w / r;
  }
  out.variance_dof = inv_nu > 0 ? 1.0 / inv_nu : 0.0;
}

/// The threshold at the false alarm rate (F when the variances were estimated, else chi-square),
/// the p-value and the verdict.
void decide(PredictionCheck& out) {
  const int dim = out.degrees_of_freedom;
  const double t_clamped = std::isfinite(out.statistic) ? std::max(0.0, out.statistic) : 0.0;
  if (out.variance_dof > 0) {
    const boost::math::fisher_f dist(dim, out.variance_dof);
    out.threshold = dim * boost::math::quantile(boost::math::complement(dist, out.false_alarm_rate));
    out.p_value = std::isfinite(out.statistic) ? boost::math::cdf(boost::math::complement(dist, t_clamped / dim)) : 0.0;
  } else {
    const boost::math::chi_squared dist(dim);
    out.threshold = boost::math::quantile(boost::math::complement(dist, out.false_alarm_rate));
    out.p_value = std::isfinite(out.statistic) ? boost::math::cdf(boost::math::complement(dist, t_clamped)) : 0.0;
  }
  out.verdict = std::isfinite(out.statistic) && out.statistic <= out.threshold ? CheckVerdict::kHolds : CheckVerdict::kDrifted;
}

std::string sentence_of(const PredictionCheck& out) {
  const int dim = out.degrees_of_freedom;
  const std::string figures = "prediction error " + fixed(out.rms_px, 2) + " px RMS (" + fixed(out.rms_mm, 3) +
                              " mm at the mask) where " + fixed(out.expected_rms_px, 2) + " px (" + fixed(out.expected_rms_mm, 3) +
                              " mm) is expected; statistic " + fixed(out.statistic, 1) + " against " + fixed(out.threshold, 1) +
                              (out.variance_dof > 0 ? " (F, " + std::to_string(dim) + " and " + fixed(out.variance_dof, 0) + " degrees of freedom"
                                                         : " (chi-square, " + std::to_string(dim) + " degrees of freedom") +
                              ", false alarm rate " + percent(out.false_alarm_rate) + " %), " + std::to_string(out.views) + " views";
  return out.verdict == CheckVerdict::kHolds ? "holds: " + figures : "drifted: recalibrate — " + figures;
}

}  // namespace

PredictionCheck check_prediction(const StoredModel& model, const MaskSpec& mask, const std::vector<View>& views,
                                 double false_alarm_rate) {
  check_inputs(model, views, false_alarm_rate);
  CalibrationProblem problem;
  problem.setup = model.setup;
  problem.camera = model.camera;
  problem.mask = mask;
  problem.views = views;
  if (!model.mask_pose_estimated) problem.base_T_mask = model.base_T_mask;
  const ReprojectionModel rm(problem, options_for(model));
  if (rm.names() != model.names) throw std::invalid_argument("check: the stored covariance's unknowns are not in the solver's order");
  ModelParameters p;
  p.flange_T_camera = model.flange_T_camera;
  p.base_T_mask = model.base_T_mask;
  p.camera = model.camera;

  const ExpectedNoise noise = expected_noise(model);
  const int n = static_cast<int>(views.size());
  std::vector<ViewTerms> terms(static_cast<std::size_t>(n));
  PredictionCheck out;
  out.views = n;
  out.false_alarm_rate = false_alarm_rate;
  ErrorSums total;
  for (int k = 0; k < n; ++k) {
    ViewTerms& t = terms[static_cast<std::size_t>(k)];
    rm.view(k, p, PoseCorrection::Zero(), t.e, &t.J, &t.B);
    CheckViewFigures f;
    total.add(view_figures(model, mask, views[static_cast<std::size_t>(k)], noise, t, f));
    out.per_view.push_back(f);
    out.points += f.points;
  }
  out.rms_px = std::sqrt(total.e2 / out.points);
  out.expected_rms_px = std::sqrt(total.var / out.points);
  out.rms_mm = std::sqrt(total.mm2 / out.points);
  out.expected_rms_mm = std::sqrt(total.var_mm / out.points);
  stacked_statistic(model, terms, noise, out);
  decide(out);
  out.sentence = sentence_of(out);
  return out;
}

namespace {

// A refusal naming the nearest recorded view within the separation, or a pass.
PoseCheck apart(const Pose& candidate, const std::vector<Pose>& recorded, const CheckPlanOptions& o) {
  for (std::size_t i = 0; i < recorded.size(); ++i) {
    const double dt = translation_error_m(candidate, recorded[i]);
    const double dr = rotation_error_deg(candidate, recorded[i]);
    if (dt < o.min_separation_m && dr < o.min_separation_deg) {
      return PoseCheck::refuse(PoseRefusal::kNearARecordedView,
                               "within " + fixed(dt * 1e3, 1) + " mm and " + fixed(dr, 2) + " deg of recorded view " + std::to_string(i + 1) +
                                   " (needs " + fixed(o.min_separation_m * 1e3, 1) + " mm or " + fixed(o.min_separation_deg, 1) + " deg)");
    }
  }
  return {};
}

// How far two poses are for spreading the chosen ones: flange distance plus turn at 0.3 m.
double spread(const Pose& a, const Pose& b) { return translation_error_m(a, b) + 0.3 * rotation_error_deg(a, b) * kDeg; }

}  // namespace

CheckPlan plan_check_views(const PlanScene& scene, const PlanLimits& limits, const CheckPlanOptions& options,
                           const std::vector<Pose>& recorded_base_T_flange) {
  CheckPlan out;
  std::vector<Pose> candidates;
  for (const double f : {0.5, 0.75, 0.35, 0.9}) {
    PlanOptions po = options.plan;
    po.translation_m *= f;
    po.tilt_deg *= f;
    po.views = std::max(po.views, 2 * options.views);
    const Plan plan = plan_views(scene, limits, po);  // each passed check_view_pose
    for (const auto& r : plan.rejected) out.rejected.push_back(r);
    for (const Pose& c : plan.base_T_flange) {
      if (PoseCheck near = apart(c, recorded_base_T_flange, options); !near.ok()) {
        out.rejected.push_back(std::move(near));
        continue;
      }
      if (!apart(c, candidates, {1, 1e-4, 0.05, po}).ok()) continue;  // the same pose from another factor
      candidates.push_back(c);
    }
  }
  // Farthest-point choice, starting from the candidate farthest from the start pose.
  std::vector<bool> taken(candidates.size(), false);
  while (static_cast<int>(out.base_T_flange.size()) < options.views) {
    int best = -1;
    double best_d = -1;
    for (std::size_t i = 0; i < candidates.size(); ++i) {
      if (taken[i]) continue;
      double d = out.base_T_flange.empty() ? spread(candidates[i], scene.start_base_T_flange) : std::numeric_limits<double>::infinity();
      for (const Pose& c : out.base_T_flange) d = std::min(d, spread(candidates[i], c));
      if (d > best_d) {
        best_d = d;
        best = static_cast<int>(i);
      }
    }
    if (best < 0) break;
    taken[static_cast<std::size_t>(best)] = true;
    out.base_T_flange.push_back(candidates[static_cast<std::size_t>(best)]);
  }
  return out;
}

ResultComparison compare_results(const Pose& previous, const Eigen::Vector3d& previous_rotation_sd_deg,
                                 const Eigen::Vector3d& previous_translation_sd_m, const Pose& current,
                                 const Eigen::Vector3d& current_rotation_sd_deg,
                                 const Eigen::Vector3d& current_translation_sd_m) {
  for (const Eigen::Vector3d* v : {&previous_rotation_sd_deg, &previous_translation_sd_m, &current_rotation_sd_deg, &current_translation_sd_m}) {
    if (!v->allFinite() || !(v->array() > 0).all()) throw std::invalid_argument("compare: a stddev is not positive and finite");
  }
  ResultComparison c;
  c.translation_m = current.translation() - previous.translation();
  c.rotation_deg = matrix_to_rotation_vector(current.linear() * previous.linear().transpose()) / kDeg;
  const Eigen::Vector3d sd_t = (previous_translation_sd_m.array().square() + current_translation_sd_m.array().square()).sqrt();
  const Eigen::Vector3d sd_r = (previous_rotation_sd_deg.array().square() + current_rotation_sd_deg.array().square()).sqrt();
  c.translation_sigma = c.translation_m.cwiseQuotient(sd_t);
  c.rotation_sigma = c.rotation_deg.cwiseQuotient(sd_r);
  for (int i = 0; i < 3; ++i) {
    if (std::abs(c.translation_sigma[i]) > c.max_sigma) {
      c.max_sigma = std::abs(c.translation_sigma[i]);
      c.largest = std::string("translation ") + "xyz"[i];
    }
    if (std::abs(c.rotation_sigma[i]) > c.max_sigma) {
      c.max_sigma = std::abs(c.rotation_sigma[i]);
      c.largest = std::string("rotation ") + "xyz"[i];
    }
  }
  return c;
}

}  // namespace handeye::core
