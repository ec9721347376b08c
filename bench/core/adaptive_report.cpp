// Views to target: the fixed plans against the adaptive plan (core/next_view.hpp), on the
// accuracy report's synthetic scenes with realistic noise. Prints Markdown tables
// (docs/benchmarks.md quotes them).
//
//   adaptive_report [seeds=8] [pixel_noise_px=0.3] [flange_translation_m=5e-5] [flange_rotation_deg=0.005]
//                   [principal_point_offset_x_px=6] [.._y_px=-4] [k1=-0.03] [k2=0]
//
// Environment: ADAPTIVE_CRITERION = max (default), sum or logdet picks the chooser's criterion
// (next_view.hpp NextViewCriterion); ADAPTIVE_TRACE = 1 prints every live estimate to stderr;
// ADAPTIVE_SETUP = taught or unknown prints that table alone; ADAPTIVE_FIRST_SEED = n starts the
// seeds at n (default 1); ADAPTIVE_SCATTER = 0 ranks on the noise model alone (NextViewOptions::foresee_scatter); ADAPTIVE_DISTANCE_RANGE_M sets the candidates' distance range
// (CandidateOptions::distance_range_m; default: the limits' 0.2 m); ADAPTIVE_TILT_DEG and
// ADAPTIVE_SPIN_DEG the candidates' tilt and spin (default 20 and 25 deg); ADAPTIVE_CELL =
// eye_to_hand runs the eye-to-hand cell (SyntheticSceneOptions::eye_to_hand(): the camera fixed
// 1.3 m above the base plane, the mask on the flange; the stddevs and errors are base_T_camera's);
// ADAPTIVE_SEEDS = plan (default), start, closer or farther picks the taught mask's seeds
// (AdaptiveOptions::SeedDistance); ADAPTIVE_MAX_FORESEEN sets NextViewOptions::max_foreseen_ratio;
// ADAPTIVE_REPEATS = 0 refuses repeats of a view taken (NextViewOptions::repeats_allowed).
// ADAPTIVE_BOUND = n prints instead the oracle bound in n views (adaptive_report_bound.hpp: the
// noise model's stddevs at the truth for the best n views the candidates offer; the truth does not
// depend on the seed, so one seed is enough; ADAPTIVE_LATERAL_RANGE_M widens its lateral steps).
//
// Each run visits poses one at a time on a SyntheticCell (the robot reaches the commanded pose and
// reports it with the flange pose error; the true camera has its principal point off the nominal
// one and lens distortion), solves after every view from the third on as the
// procedure's live estimate does (calibrate(), camera model and weighting chosen), and stops as
// the procedure does: every stddev of flange_T_camera at or below its target with at least
// min_views = 6 views, or the budget used. Fixed: plan_views (translations with the mask taught,
// tilted views with it unknown), 18 views. Adaptive: adaptive_step (4 seed views of that plan,
// then the chooser). Same seeds (noise draws) for both.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/next_view.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "adaptive_report_bound.hpp"
#include "synthetic_cells.hpp"  // adaptive_cell, plan_scene: the tests' cell

using namespace handeye::core;

namespace {

// CPU time of the adaptive choices (after the seeds), summed over every run.
double g_choice_s = 0.0;
int g_choices = 0;

constexpr int kBudget = 18;
constexpr int kMinViews = 6;

using Noise = handeye::test::CellNoise;

bool eye_to_hand() {
  const char* c = std::getenv("ADAPTIVE_CELL");
  return c != nullptr && std::string(c) == "eye_to_hand";
}

/// The configuration's default motion limits (config/handeyed.toml); eye_to_hand: a workspace box
/// about the eye-to-hand cell's start (its flange about 1.1 m from the base origin).
PlanLimits limits() {
  PlanLimits l;
  if (eye_to_hand()) {
    l.workspace_min_m = {-2.0, -2.0, -0.5};
    l.workspace_max_m = {2.0, 2.0, 2.0};
  }
  l.max_distance_from_start_m = 0.2;
  l.max_rotation_from_start_deg = 40.0;
  return l;
}

// The flange pose error declared, as a configured cell declares it.
SyntheticSceneOptions scene(bool taught, std::uint64_t seed, const Noise& n) {
  return handeye::test::adaptive_cell(taught, seed, true, n, eye_to_hand() ? Setup::kEyeToHand : Setup::kEyeInHand);
}

// The fixed plan is made with the mounting drawing (the true flange_T_camera).
using handeye::test::plan_scene;

struct Run {
  int views = 0;         ///< views taken
  bool met = false;      ///< the target met (at `views`)
  Eigen::Vector2d stddev = Eigen::Vector2d::Zero();  ///< final largest rotation (deg), translation (m) stddev
  double error_over_sigma = 0.0;                      ///< final largest |error| / stddev over the six axes
  double z2 = 0.0;                                    ///< sum over the six axes of (error / stddev)^2
};

bool meets(const CalibrationResult& r, const UncertaintyTarget& t) {
  return r.stddev.rotation_deg.maxCoeff() <= t.rotation_deg && r.stddev.translation_m.maxCoeff() <= t.translation_m;
}

Run finish(const CalibrationProblem& problem, const SyntheticCell& cell, Run run) {
  const CalibrationResult r = calibrate(problem);
  run.stddev = {r.stddev.rotation_deg.maxCoeff(), r.stddev.translation_m.maxCoeff()};
  const Pose& truth = cell.options().flange_T_camera;
  const Eigen::Vector3d dw = matrix_to_rotation_vector(r.flange_T_camera.linear() * truth.linear().transpose()) * 180 / M_PI;
  const Eigen::Vector3d dt = r.flange_T_camera.translation() - truth.translation();
  for (int i = 0; i < 3; ++i) {
    const double zr = dw[i] / r.stddev.rotation_deg[i], zt = dt[i] / r.stddev.translation_m[i];
    run.error_over_sigma = std::max({run.error_over_sigma, std::abs(zr), std::abs(zt)});
    run.z2 += zr * zr + zt * zt;
  }
  return run;
}

/// One run to the target (or the budget), fixed or adaptive.
Run run(bool taught, std::uint64_t seed, const Noise& noise, bool adaptive, const UncertaintyTarget& target) {
  SyntheticCell cell(scene(taught, seed, noise));
  const PlanScene ps = plan_scene(cell);
  PlanOptions po;
  po.kind = taught ? PlanOptions::Kind::kTranslations : PlanOptions::Kind::kTilted;
  po.views = kBudget;
  const Plan fixed = plan_views(ps, limits(), po);
  AdaptiveOptions ao;
  ao.views = kBudget;
  ao.next.target = target;
  if (const char* c = std::getenv("ADAPTIVE_CRITERION")) {
    const std::string name = c;
    ao.next.criterion = name == "sum" ? NextViewCriterion::kSumOfSquares
                        : name == "logdet" ? NextViewCriterion::kLogDeterminant
                                           : NextViewCriterion::kLargestRatio;
  }
  if (const char* d = std::getenv("ADAPTIVE_DISTANCE_RANGE_M")) ao.next.candidates.distance_range_m = std::atof(d);
  if (const char* t = std::getenv("ADAPTIVE_TILT_DEG")) ao.next.candidates.tilt_deg = std::atof(t);
  if (const char* t = std::getenv("ADAPTIVE_SPIN_DEG")) ao.next.candidates.spin_deg = std::atof(t);
  if (const char* d = std::getenv("ADAPTIVE_SEEDS")) {
    const std::string name = d;
    ao.seed_distance = name == "start"     ? AdaptiveOptions::SeedDistance::kStartCloser
                       : name == "farther" ? AdaptiveOptions::SeedDistance::kFartherFirst
                       : name == "closer"  ? AdaptiveOptions::SeedDistance::kCloserFirst
                                           : AdaptiveOptions::SeedDistance::kPlan;
  }
  if (const char* f = std::getenv("ADAPTIVE_REPEATS")) ao.next.repeats_allowed = std::string(f) != "0";
  if (const char* f = std::getenv("ADAPTIVE_MAX_FORESEEN")) ao.next.max_foreseen_ratio = std::atof(f);
  if (const char* f = std::getenv("ADAPTIVE_SCATTER")) ao.next.foresee_scatter = std::string(f) != "0";
  CalibrationProblem problem = cell.empty_problem();
  std::optional<CalibrationResult> live;
  Run out;
  for (int k = 0; k < kBudget; ++k) {
    Pose next;
    if (adaptive) {
      const auto t0 = std::chrono::steady_clock::now();
      const AdaptiveStep step = adaptive_step(fixed, k, problem, live ? &*live : nullptr, ps, limits(), ao);
      if (k >= ao.seed_views) {
        g_choice_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        ++g_choices;
      }
      if (step.kind == AdaptiveStep::Kind::kStop) break;
      next = step.base_T_flange;
    } else {
      if (k >= static_cast<int>(fixed.base_T_flange.size())) break;
      next = fixed.base_T_flange[static_cast<std::size_t>(k)];
    }
    problem.views.push_back(cell.view_at(next));
    out.views = k + 1;
    if (k + 1 < 3) continue;
    try {
      live = calibrate(problem);
    } catch (const CalibrationError&) {
      live.reset();
      continue;
    }
    if (std::getenv("ADAPTIVE_TRACE")) {
      std::fprintf(stderr, "%s view %d: model %s, sd %.4f deg %.4f mm, scale %.2f, pose %.1f deg %.1f mm from start\n",
                   adaptive ? "A" : "F", k + 1, live->model.chosen.describe().c_str(), live->stddev.rotation_deg.maxCoeff(),
                   live->stddev.translation_m.maxCoeff() * 1e3, live->refinement.covariance_scale,
                   rotation_error_deg(next, ps.start_base_T_flange), translation_error_m(next, ps.start_base_T_flange) * 1e3);
    }
    if (k + 1 >= kMinViews && meets(*live, target)) {
      out.met = true;
      break;
    }
  }
  return finish(problem, cell, out);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string views_cell(const Run& r) { return r.met ? std::to_string(r.views) : "> " + std::to_string(r.views); }

void table(bool taught, int seeds, const Noise& noise) {
  const char* setup = taught ? "taught mask (fixed: translations)" : "unknown mask (fixed: tilted views)";
  std::printf("\n%s\n\n", setup);
  std::printf("| seed | fixed, 18 views: stddev deg / mm | adaptive views to that | error/sigma fixed / adaptive | "
              "views to 0.01 deg, 0.1 mm: fixed / adaptive | error/sigma fixed / adaptive |\n");
  std::printf("|---|---|---|---|---|---|\n");
  std::vector<double> ratio_a, views_b_fixed, views_b_adaptive;
  double z2_fixed = 0, z2_adaptive_a = 0, z2_adaptive_b = 0;
  int a_half = 0, b_eight = 0, b_fixed_more = 0;
  const char* first = std::getenv("ADAPTIVE_FIRST_SEED");
  const int seed0 = first ? std::atoi(first) : 1;
  for (int seed = seed0; seed < seed0 + seeds; ++seed) {
    const auto s = static_cast<std::uint64_t>(seed);
    // (a) the fixed plan's 18-view stddevs as the adaptive plan's target.
    const Run f18 = run(taught, s, noise, false, {1e-9, 1e-12});
    const UncertaintyTarget same{f18.stddev[0], f18.stddev[1]};
    const Run a = run(taught, s, noise, true, same);
    ratio_a.push_back(a.met ? a.views / 18.0 : 2.0);
    z2_fixed += f18.z2;
    z2_adaptive_a += a.z2;
    a_half += a.met && a.views <= 9;
    // (b) the target.
    const UncertaintyTarget target{0.01, 1e-4};
    const Run fb = run(taught, s, noise, false, target);
    const Run ab = run(taught, s, noise, true, target);
    z2_adaptive_b += ab.z2;
    views_b_fixed.push_back(fb.met ? fb.views : 99);
    views_b_adaptive.push_back(ab.met ? ab.views : 99);
    if (!fb.met || fb.views > 8) {
      ++b_fixed_more;
      b_eight += ab.met && ab.views <= 8;
    }
    std::printf("| %d | %.4f / %.4f | %s | %.2f / %.2f | %s / %s | %.2f / %.2f |\n", seed, f18.stddev[0], f18.stddev[1] * 1e3,
                views_cell(a).c_str(), f18.error_over_sigma, a.error_over_sigma, views_cell(fb).c_str(),
                views_cell(ab).c_str(), fb.error_over_sigma, ab.error_over_sigma);
    std::fflush(stdout);
  }
  std::printf("\n%s: (a) adaptive reached the 18-view stddevs in at most 9 views in %d of %d seeds (median %.1f views); "
              "(b) median views to target fixed %.1f, adaptive %.1f; where the fixed plan needs more than 8 (%d seeds) "
              "the adaptive plan needed at most 8 in %d\n",
              setup, a_half, seeds, median(ratio_a) * 18, median(views_b_fixed), median(views_b_adaptive), b_fixed_more, b_eight);
  // About 1 when the errors are what the stddevs say (6 x seeds values each).
  const double n = 6.0 * seeds;
  std::printf("RMS of error / stddev over the six axes and the seeds: fixed 18 views %.2f, adaptive (a) %.2f, adaptive (b) %.2f\n",
              std::sqrt(z2_fixed / n), std::sqrt(z2_adaptive_a / n), std::sqrt(z2_adaptive_b / n));
}

}  // namespace

int main(int argc, char** argv) {
  const int seeds = argc > 1 ? std::atoi(argv[1]) : 8;
  Noise n;
  if (argc > 2) n.pixel_px = std::atof(argv[2]);
  if (argc > 3) n.flange_translation_m = std::atof(argv[3]);
  if (argc > 4) n.flange_rotation_deg = std::atof(argv[4]);
  if (argc > 5) n.principal_point_offset_x_px = std::atof(argv[5]);
  if (argc > 6) n.principal_point_offset_y_px = std::atof(argv[6]);
  if (argc > 7) n.k1 = std::atof(argv[7]);
  if (argc > 8) n.k2 = std::atof(argv[8]);
  std::printf("Views to target, %d seeds; pixel noise %.2f px, flange pose error %.0e m / %.3f deg (declared), principal "
              "point (%.0f, %.0f) px off nominal, k1 %.3f, k2 %.3f; 10 x 10 mask, 20 mm pitch, f = 1200 px, standoff 0.45 m; "
              "limits 0.2 m, 40 deg from the start; %s.\n",
              seeds, n.pixel_px, n.flange_translation_m, n.flange_rotation_deg, n.principal_point_offset_x_px,
              n.principal_point_offset_y_px, n.k1, n.k2,
              eye_to_hand() ? "eye_to_hand (camera fixed, mask on the flange; base_T_camera's stddevs)" : "eye_in_hand");
  const char* only = std::getenv("ADAPTIVE_SETUP");  // "taught" or "unknown": that table alone
  if (const char* b = std::getenv("ADAPTIVE_BOUND")) {  // the oracle bound in that many views
    const char* first = std::getenv("ADAPTIVE_FIRST_SEED");
    const Setup setup = eye_to_hand() ? Setup::kEyeToHand : Setup::kEyeInHand;
    for (const bool taught : {true, false}) {
      if (only == nullptr || std::string(only) == (taught ? "taught" : "unknown")) {
        handeye::bench::print_bound(taught, seeds, first ? std::atoi(first) : 1, std::atoi(b), n, setup, limits());
      }
    }
    return 0;
  }
  if (only == nullptr || std::string(only) == "taught") table(true, seeds, n);
  if (only == nullptr || std::string(only) == "unknown") table(false, seeds, n);
  std::printf("\nadaptive choices: %d, %.1f ms each on average (wall clock)\n", g_choices, 1e3 * g_choice_s / std::max(1, g_choices));
  return 0;
}
