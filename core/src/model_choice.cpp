#include "handeye/core/model_choice.hpp"

#include <boost/math/distributions/chi_squared.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace handeye::core {

std::string to_string(Intrinsic parameter) {
  switch (parameter) {
    case Intrinsic::kFocalLength: return "focal_length";
    case Intrinsic::kPrincipalPoint: return "principal_point";
    case Intrinsic::kAspect: return "scale_factor_x";
    case Intrinsic::kK1: return "k1";
    case Intrinsic::kK2: return "k2";
  }
  return "unknown";
}

std::string to_string(ChoiceReason reason) {
  switch (reason) {
    case ChoiceReason::kForcedEstimate: return "forced_estimate";
    case ChoiceReason::kForcedHold: return "forced_hold";
    case ChoiceReason::kReused: return "reused";
    case ChoiceReason::kPredictsBetter: return "predicts_better";
    case ChoiceReason::kNoBetterPrediction: return "no_better_prediction";
    case ChoiceReason::kNotDetermined: return "not_determined";
    case ChoiceReason::kConfounded: return "confounded";
    case ChoiceReason::kTooFewViews: return "too_few_views";
  }
  return "unknown";
}

IntrinsicSetting IntrinsicSettings::of(Intrinsic p) const {
  switch (p) {
    case Intrinsic::kFocalLength: return focal_length;
    case Intrinsic::kPrincipalPoint: return principal_point;
    case Intrinsic::kAspect: return aspect;
    case Intrinsic::kK1: return k1;
    case Intrinsic::kK2: return k2;
  }
  return IntrinsicSetting::kChoose;
}

namespace {

constexpr Intrinsic kAll[] = {Intrinsic::kFocalLength, Intrinsic::kPrincipalPoint, Intrinsic::kAspect, Intrinsic::kK1,
                              Intrinsic::kK2};

bool has(const CameraModelSpec& s, Intrinsic p) {
  switch (p) {
    case Intrinsic::kFocalLength: return s.focal_length;
    case Intrinsic::kPrincipalPoint: return s.principal_point;
    case Intrinsic::kAspect: return s.aspect;
    case Intrinsic::kK1: return s.k1;
    case Intrinsic::kK2: return s.k2;
  }
  return false;
}

void set(CameraModelSpec& s, Intrinsic p, bool on) {
  switch (p) {
    case Intrinsic::kFocalLength: s.focal_length = on; break;
    case Intrinsic::kPrincipalPoint: s.principal_point = on; break;
    case Intrinsic::kAspect: s.aspect = on; break;
    case Intrinsic::kK1: s.k1 = on; break;
    case Intrinsic::kK2: s.k2 = on; break;
  }
}

// Names of the covariance rows of an intrinsic (refine.hpp).
std::vector<std::string> rows_of(Intrinsic p) {
  switch (p) {
    case Intrinsic::kFocalLength: return {"focal_length_px"};
    case Intrinsic::kPrincipalPoint: return {"principal_point_px.x", "principal_point_px.y"};
    case Intrinsic::kAspect: return {"scale_factor_x"};
    case Intrinsic::kK1: return {"k1"};
    case Intrinsic::kK2: return {"k2"};
  }
  return {};
}

int index_of(const RefineResult& fit, const std::string& name) {
  for (std::size_t i = 0; i < fit.names.size(); ++i) {
    if (fit.names[i] == name) return static_cast<int>(i);
  }
  return -1;
}

// Observability of one estimated intrinsic in a fit: its largest stddev, whether that is small
// against the plausible range, and if not, what it is confounded with.
struct Observability {
  bool ok = true;
  double stddev = 0.0;
  ChoiceReason reason = ChoiceReason::kNotDetermined;
  std::string confounded_with;
};

Observability observability(const RefineResult& fit, Intrinsic p, double range) {
  Observability o;
  const Eigen::MatrixXd& C = fit.covariance;
  for (const std::string& name : rows_of(p)) {
    const int i = index_of(fit, name);
    if (i < 0) continue;
    const double sd = std::sqrt(std::max(0.0, C(i, i)));
    if (!(sd <= o.stddev)) o.stddev = sd;  // NaN propagates as "not determined"
    if (std::isfinite(sd) && sd <= range / 5.0) continue;
    o.ok = false;
    // Confounded: the stddev comes mostly from correlation (its variance with every other unknown
    // known would be much smaller): the variance inflation factor C_ii * H_ii, H = C^-1.
    const Eigen::MatrixXd H = C.inverse();
    const double vif = C(i, i) * H(i, i);
    if (std::isfinite(vif) && vif > 10.0) {
      o.reason = ChoiceReason::kConfounded;
      double best = 0.0;
      for (int j = 0; j < static_cast<int>(C.rows()); ++j) {
        if (j == i) continue;
        const double corr = std::abs(C(i, j)) / std::sqrt(C(i, i) * C(j, j));
        if (corr > best) {
          best = corr;
          o.confounded_with = fit.names[static_cast<std::size_t>(j)];
        }
      }
    }
  }
  return o;
}

// Per-view leave-one-out score: the predictive deviance (refine.hpp).
std::vector<double> view_scores(const RefineResult& fit) { return fit.view_loo_deviance; }

double sum(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s;
}

// Standard error of the summed paired difference a - b over views.
double paired_standard_error(const std::vector<double>& a, const std::vector<double>& b) {
  const std::size_t n = std::min(a.size(), b.size());
  if (n < 2) return 0.0;
  double mean = 0;
  for (std::size_t k = 0; k < n; ++k) mean += a[k] - b[k];
  mean /= static_cast<double>(n);
  double ss = 0;
  for (std::size_t k = 0; k < n; ++k) ss += std::pow(a[k] - b[k] - mean, 2);
  return std::sqrt(static_cast<double>(n) * ss / static_cast<double>(n - 1));
}

struct Scored {
  CandidateScore score;
  std::vector<double> sse;
  double total = 0.0;
  // Per intrinsic: its observability in this candidate (when estimated).
  std::vector<std::pair<Intrinsic, Observability>> checks;
};

Scored score_candidate(const SolvedCandidate& c, const IntrinsicSettings& st, const CalibrationProblem& problem) {
  Scored s;
  s.score.spec = c.spec;
  s.score.loo_rms_px = c.fit.loo_rms_px;
  s.score.rms_px = c.fit.rms_px;
  s.sse = view_scores(c.fit);
  s.total = sum(s.sse);
  s.score.admissible = true;
  for (Intrinsic p : kAll) {
    if (!has(c.spec, p) || st.of(p) != IntrinsicSetting::kChoose) continue;
    const Observability o = observability(c.fit, p, plausible_range(p, problem));
    s.checks.emplace_back(p, o);
    if (!o.ok && s.score.admissible) {
      s.score.admissible = false;
      s.score.rejected_because = o.reason;
    }
  }
  if (s.score.admissible && !std::isfinite(s.total)) {
    s.score.admissible = false;
    s.score.rejected_because = ChoiceReason::kTooFewViews;
  }
  return s;
}

}  // namespace

std::vector<CameraModelSpec> candidate_models(const IntrinsicSettings& st) {
  std::vector<CameraModelSpec> base;
  auto spec = [](bool pp, bool sx, bool k1, bool k2) {
    CameraModelSpec s;
    s.principal_point = pp;
    s.aspect = sx;
    s.k1 = k1;
    s.k2 = k2;
    return s;
  };
  for (bool sx : {false, true}) {
    if (!sx) {
      base.push_back(spec(false, false, false, false));
      base.push_back(spec(false, false, true, false));
    }
    base.push_back(spec(true, sx, false, false));
    base.push_back(spec(true, sx, true, false));
    base.push_back(spec(true, sx, true, true));
  }
  std::vector<CameraModelSpec> out;
  for (CameraModelSpec s : base) {
    for (Intrinsic p : kAll) {
      if (st.of(p) == IntrinsicSetting::kEstimate) set(s, p, true);
      if (st.of(p) == IntrinsicSetting::kHold) set(s, p, false);
    }
    s.focal_length = st.focal_length != IntrinsicSetting::kHold;
    if (st.k2 == IntrinsicSetting::kEstimate) s.k1 = s.k1 || st.k1 != IntrinsicSetting::kHold;
    if (std::find(out.begin(), out.end(), s) == out.end()) out.push_back(s);
  }
  std::stable_sort(out.begin(), out.end(), [](const CameraModelSpec& a, const CameraModelSpec& b) { return a.count() < b.count(); });
  return out;
}

double plausible_range(Intrinsic p, const CalibrationProblem& problem) {
  const Eigen::Vector2d size = problem.image_size_px ? problem.image_size_px->cast<double>()
                                                     : Eigen::Vector2d(2.0 * problem.camera.principal_point_px);
  switch (p) {
    case Intrinsic::kFocalLength: return 0.2 * problem.camera.focal_length_px;
    case Intrinsic::kPrincipalPoint: return 0.05 * std::max(size.norm(), 1.0);
    case Intrinsic::kAspect: return 0.02;
    case Intrinsic::kK1: return 0.5;
    case Intrinsic::kK2: return 0.5;
  }
  return 0.0;
}

namespace {

// Why an intrinsic is held, and its stddev in the smallest candidate that estimates it: some
// admissible candidate has it (then it did not predict better), or its own observability failed
// somewhere, or the candidates with it failed for another reason.
void held_reason(const std::vector<Scored>& sc, Intrinsic p, IntrinsicChoice& c) {
  bool first = true;
  bool in_admissible = false;
  const Scored* failed = nullptr;
  const Scored* smallest = nullptr;
  for (const Scored& s : sc) {
    const auto it = std::find_if(s.checks.begin(), s.checks.end(), [&](const auto& pc) { return pc.first == p; });
    if (it == s.checks.end()) continue;
    if (first) {
      c.stddev = it->second.stddev;
      smallest = &s;
      first = false;
    }
    in_admissible = in_admissible || s.score.admissible;
    if (!it->second.ok && !failed && !c.estimated) {
      failed = &s;
      c.reason = it->second.reason;
      c.confounded_with = it->second.confounded_with;
    }
  }
  if (c.estimated) return;
  if (in_admissible) c.reason = ChoiceReason::kNoBetterPrediction;
  else if (!failed && smallest) c.reason = smallest->score.rejected_because;
}

}  // namespace

namespace {

void check_significance(double significance) {
  if (!(significance > 0.0 && significance < 1.0)) {
    throw std::invalid_argument("model choice significance " + std::to_string(significance) + ": must be in (0, 1)");
  }
}

}  // namespace

double deviance_margin(int extra, double significance) {
  check_significance(significance);
  if (extra <= 0) return 0.0;
  const boost::math::chi_squared dist(extra);
  return std::max(0.0, boost::math::quantile(boost::math::complement(dist, significance)) - 2.0 * extra);
}

CameraModelChoice choose_camera_model(const std::vector<SolvedCandidate>& solved, const IntrinsicSettings& st,
                                      const CalibrationProblem& problem, double significance) {
  check_significance(significance);
  std::vector<Scored> sc;
  for (const SolvedCandidate& c : solved) sc.push_back(score_candidate(c, st, problem));
  CameraModelChoice out;
  out.significance = significance;
  int best = -1;
  for (int i = 0; i < static_cast<int>(sc.size()); ++i) {
    if (sc[i].score.admissible && (best < 0 || sc[i].total < sc[best].total)) best = i;
  }
  int chosen = 0;  // nothing admissible: the simplest candidate
  if (best >= 0) {
    // The simplest admissible candidate the best does not beat by the margin: the likelihood-ratio
    // threshold for the parameters the best has more, and one standard error of the paired difference.
    for (int i = 0; i < static_cast<int>(sc.size()); ++i) {
      if (!sc[i].score.admissible) continue;
      const int extra = sc[best].score.spec.count() - sc[i].score.spec.count();
      const double margin = std::max(deviance_margin(extra, significance), paired_standard_error(sc[i].sse, sc[best].sse));
      if (sc[i].total - sc[best].total <= margin) {
        chosen = i;
        out.margin = margin;
        break;
      }
    }
  }
  out.chosen = solved[static_cast<std::size_t>(chosen)].spec;
  for (const Scored& s : sc) out.candidates.push_back(s.score);
  for (Intrinsic p : kAll) {
    IntrinsicChoice c;
    c.parameter = p;
    c.estimated = has(out.chosen, p);
    c.plausible_range = plausible_range(p, problem);
    c.loo_rms_px = sc[static_cast<std::size_t>(chosen)].score.loo_rms_px;
    // The best admissible candidate that differs from the choice in this parameter.
    double best_other = INFINITY;
    for (const Scored& s : sc) {
      if (has(s.score.spec, p) != c.estimated && s.score.admissible) best_other = std::min(best_other, s.score.loo_rms_px);
    }
    if (std::isfinite(best_other)) c.loo_rms_other_px = best_other;
    held_reason(sc, p, c);
    if (c.estimated) c.stddev = observability(solved[static_cast<std::size_t>(chosen)].fit, p, c.plausible_range).stddev;
    if (st.of(p) == IntrinsicSetting::kEstimate) c.reason = ChoiceReason::kForcedEstimate;
    else if (st.of(p) == IntrinsicSetting::kHold) c.reason = ChoiceReason::kForcedHold;
    else if (c.estimated) c.reason = ChoiceReason::kPredictsBetter;
    else if (best < 0) c.reason = ChoiceReason::kTooFewViews;
    out.parameters.push_back(c);
  }
  return out;
}

CameraModelChoice given_camera_model(const CameraModelSpec& spec, const IntrinsicSettings& st, bool reused) {
  CameraModelChoice out;
  out.chosen = spec;
  for (Intrinsic p : kAll) {
    IntrinsicChoice c;
    c.parameter = p;
    c.estimated = has(spec, p);
    if (st.of(p) == IntrinsicSetting::kEstimate) c.reason = ChoiceReason::kForcedEstimate;
    else if (st.of(p) == IntrinsicSetting::kHold) c.reason = ChoiceReason::kForcedHold;
    else c.reason = reused ? ChoiceReason::kReused : (c.estimated ? ChoiceReason::kForcedEstimate : ChoiceReason::kForcedHold);
    out.parameters.push_back(c);
  }
  return out;
}

}  // namespace handeye::core
