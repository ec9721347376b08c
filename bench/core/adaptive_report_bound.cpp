#include "adaptive_report_bound.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "handeye/core/next_view.hpp"
#include "handeye/core/refine.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/setup.hpp"

namespace handeye::bench {

namespace {

using namespace handeye::core;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Blocks = std::vector<Eigen::MatrixXd>;

const UncertaintyTarget kTarget{0.01, 1e-4};

/// The truth as the solver's unknowns (eye_to_hand: base_T_camera and flange_T_mask).
ModelParameters truth(const SyntheticCell& cell) {
  return {cell.options().flange_T_camera, cell.options().base_T_mask, cell.true_camera()};
}

/// A view at base_T_flange as the true camera images the whole mask, without noise.
View exact_view(const SyntheticCell& cell, const Pose& base_T_flange) {
  const SyntheticSceneOptions& o = cell.options();
  View v;
  v.base_T_flange = base_T_flange;
  const Pose camera_T_mask = camera_T_mask_of(o.setup, base_T_flange, o.flange_T_camera, o.base_T_mask);
  for (int r = 0; r < o.mask.rows; ++r) {
    for (int c = 0; c < o.mask.cols; ++c) {
      v.points.push_back({r, c, cell.true_camera().project(camera_T_mask * o.mask.point_m(r, c))});
    }
  }
  return v;
}

/// What the solver's noise model is told: the camera model estimated and the flange pose sigmas.
struct Variant {
  const char* name;
  CameraModelSpec model;
  FlangePoseSigma flange;
};

/// Each pose's reduced information block (refine.hpp view_information) at the truth.
Blocks blocks_of(const SyntheticCell& cell, const std::vector<Pose>& poses, bool taught, const Variant& v, double sigma_px) {
  CalibrationProblem p = cell.empty_problem();
  for (const Pose& q : poses) p.views.push_back(exact_view(cell, q));
  RefineOptions ro;
  ro.estimate_mask_pose = !taught;
  ro.intrinsics = v.model;
  return view_information(p, truth(cell), ro, sigma_px, v.flange);
}

Matrix6d corner(const Eigen::MatrixXd& H) {
  const Eigen::LLT<Eigen::MatrixXd> llt(H);
  if (llt.info() != Eigen::Success) return Matrix6d::Constant(INFINITY);
  return llt.solve(Eigen::MatrixXd::Identity(H.rows(), H.cols())).topLeftCorner<6, 6>();
}

double score(const Eigen::MatrixXd& H) { return criterion_score(corner(H), kTarget, NextViewCriterion::kLargestRatio); }

Eigen::MatrixXd sum_of(const Blocks& B, const std::vector<int>& set) {
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(B.front().rows(), B.front().cols());
  for (const int k : set) H += B[static_cast<std::size_t>(k)];
  return H;
}

/// The candidate that, added to H, gives the smallest score.
int best_addition(const Blocks& B, const Eigen::MatrixXd& H, double* best) {
  int arg = -1;
  for (std::size_t c = 0; c < B.size(); ++c) {
    const double s = score(H + B[c]);
    if (arg < 0 || s < *best) {
      *best = s;
      arg = static_cast<int>(c);
    }
  }
  return arg;
}

/// Greedy from `set` to `views`, then exchange passes over the positions from `first_free` on.
std::vector<int> search(const Blocks& B, std::vector<int> set, int views, std::size_t first_free) {
  while (static_cast<int>(set.size()) < views) {
    double s = 0;
    set.push_back(best_addition(B, sum_of(B, set), &s));
  }
  double current = score(sum_of(B, set));
  for (int pass = 0; pass < 20; ++pass) {
    bool improved = false;
    for (std::size_t j = first_free; j < set.size(); ++j) {
      const Eigen::MatrixXd without = sum_of(B, set) - B[static_cast<std::size_t>(set[j])];
      double s = 0;
      const int c = best_addition(B, without, &s);
      if (s < current * (1 - 1e-9)) {
        set[j] = c;
        current = s;
        improved = true;
      }
    }
    if (!improved) break;
  }
  return set;
}

/// "0.0123 deg (ry) / 0.0845 mm (tx), ratio 1.23"
std::string describe(const Eigen::MatrixXd& H) {
  const PredictedStddev s = stddev_of(corner(H), kTarget);
  Eigen::Index ir = 0, it = 0;
  s.rotation_deg.maxCoeff(&ir);
  s.translation_m.maxCoeff(&it);
  char buf[160];
  std::snprintf(buf, sizeof buf, "%.4f (r%c) / %.4f (t%c) | %.2f", s.rotation_deg[ir], "xyz"[ir], s.translation_m[it] * 1e3,
                "xyz"[it], s.criterion);
  return buf;
}

/// The chosen poses as "rotation deg / translation mm from the start".
std::string poses_of(const std::vector<Pose>& all, const std::vector<int>& set, const Pose& start) {
  std::string out;
  for (const int k : set) {
    const Pose& p = all[static_cast<std::size_t>(k)];
    char buf[48];
    std::snprintf(buf, sizeof buf, "%s%.0f/%.0f", out.empty() ? "" : " ", rotation_error_deg(p, start),
                  translation_error_m(p, start) * 1e3);
    out += buf;
  }
  return out;
}

/// The candidates the chooser generates at the truth, both fixed plans' poses after them; all checked.
std::vector<Pose> candidates(const PlanScene& truth_scene, const PlanLimits& limits, const std::vector<Pose>& fixed) {
  CandidateOptions co;
  co.distance_range_m = limits.max_distance_from_start_m;
  co.limit_margin_m = 1e-3;  // as choose_next_view
  co.allowed = allowed_motions(limits.rotation);
  if (const char* t = std::getenv("ADAPTIVE_TILT_DEG")) co.tilt_deg = std::atof(t);
  if (const char* t = std::getenv("ADAPTIVE_SPIN_DEG")) co.spin_deg = std::atof(t);
  if (const char* t = std::getenv("ADAPTIVE_LATERAL_RANGE_M")) co.lateral_range_m = std::atof(t);
  std::vector<Pose> all = fixed;  // the fixed plans' poses first (the seeds' indices stay 0-3)
  for (const Pose& p : view_candidates(truth_scene, co)) all.push_back(p);
  std::vector<Pose> out;
  for (const Pose& p : all) {
    if (check_view_pose(p, truth_scene, limits, 20.0).ok() && check_dot_extent(p, truth_scene, 20.0).ok()) out.push_back(p);
  }
  return out;
}

/// The fixed plan (18 views) and its kind's other plan, as the procedure makes them.
std::vector<Pose> fixed_poses(const PlanScene& ps, const PlanLimits& limits, bool taught, bool other) {
  PlanOptions po;
  po.views = 18;
  po.kind = taught != other ? PlanOptions::Kind::kTranslations : PlanOptions::Kind::kTilted;
  return plan_views(ps, limits, po).base_T_flange;
}

void bound_seed(bool taught, std::uint64_t seed, int views, const handeye::test::CellNoise& n, Setup setup,
                const PlanLimits& limits) {
  const SyntheticCell cell(handeye::test::adaptive_cell(taught, seed, true, n, setup));
  PlanScene ps = handeye::test::plan_scene(cell);
  ps.camera = cell.true_camera();
  const std::vector<Pose> own = fixed_poses(ps, limits, taught, false);
  // Candidates: the fixed plan's 4 seeds (0-3), the adaptive plan's (4-7), both fixed plans, the chooser's.
  std::vector<Pose> fixed(own.begin(), own.begin() + 4);
  const Plan plan{own, {}};
  for (int k = 0; k < 4; ++k) {
    AdaptiveOptions seeds_at_distance;  // the seeds at distance (kStartCloser, not the default)
    seeds_at_distance.seed_distance = AdaptiveOptions::SeedDistance::kStartCloser;
    fixed.push_back(adaptive_step(plan, k, cell.empty_problem(), nullptr, ps, limits, seeds_at_distance).base_T_flange);
  }
  fixed.insert(fixed.end(), own.begin(), own.end());
  for (const Pose& p : fixed_poses(ps, limits, taught, true)) fixed.push_back(p);
  const std::vector<Pose> all = candidates(ps, limits, fixed);
  if (all.size() < fixed.size()) std::printf("(a seed fails its checks at the truth)\n");
  CameraModelSpec chosen;  // what the solver chooses at this noise: f, cx cy, k1 (adaptive_report's trace)
  chosen.principal_point = chosen.k1 = true;
  CameraModelSpec pp_known = chosen;
  pp_known.principal_point = false;
  const FlangePoseSigma flange{n.flange_translation_m, n.flange_rotation_deg};
  const Variant variants[] = {{"model", chosen, flange}, {"pp known", pp_known, flange}, {"no pose error", chosen, {}},
                              {"pp known, no pose error", pp_known, {}}};
  const Blocks B = blocks_of(cell, all, taught, variants[0], n.pixel_px);
  std::vector<int> fixed18;
  for (std::size_t k = 0; k < own.size(); ++k) fixed18.push_back(static_cast<int>(8 + k));
  const std::vector<int> plan_seeds = search(B, {0, 1, 2, 3}, views, 4);
  const std::vector<int> adaptive_seeds = search(B, {4, 5, 6, 7}, views, 4);
  const std::vector<int> start_kept = search(B, adaptive_seeds, views, 1);
  std::printf("| %llu | %s | %s | %s | %s |", static_cast<unsigned long long>(seed), describe(sum_of(B, fixed18)).c_str(),
              describe(sum_of(B, plan_seeds)).c_str(), describe(sum_of(B, adaptive_seeds)).c_str(),
              describe(sum_of(B, start_kept)).c_str());
  for (std::size_t v = 1; v < 4; ++v) {
    const Blocks Bv = blocks_of(cell, all, taught, variants[v], n.pixel_px);
    std::printf(" %s |", describe(sum_of(Bv, start_kept)).c_str());
  }
  std::printf(" %s |\n", poses_of(all, start_kept, cell.start_base_T_flange()).c_str());
  std::fflush(stdout);
}

}  // namespace

void print_bound(bool taught, int seeds, int first_seed, int views, const handeye::test::CellNoise& noise, Setup setup,
                 const PlanLimits& limits) {
  std::printf("\n%s: the noise model's stddevs at the truth, deg (axis) / mm (axis) | largest ratio to 0.01 deg, 0.1 mm\n\n",
              taught ? "taught mask" : "unknown mask");
  std::printf("| seed | fixed plan, 18 views | best %d, the fixed plan's 4 seeds kept | best %d, the seeds at distance kept | "
              "best %d, the start kept | the same %d: principal point known | no flange pose error | both | those %d: deg / mm "
              "from the start |\n",
              views, views, views, views, views);
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (int s = first_seed; s < first_seed + seeds; ++s) bound_seed(taught, static_cast<std::uint64_t>(s), views, noise, setup, limits);
}

}  // namespace handeye::bench
