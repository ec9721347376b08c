// Speed of the calibration core: one RLS update, full solves of 15 views x 100 points, and the
// refinement with per-view flange pose corrections on 30 views x 500 points (issue 11).
#include <benchmark/benchmark.h>

#include <random>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rls.hpp"
#include "handeye/core/synthetic.hpp"

using namespace handeye::core;

static void BM_RlsUpdate(benchmark::State& state) {
  const int cols = static_cast<int>(state.range(0));
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 1);
  std::vector<Eigen::VectorXd> rows(1024, Eigen::VectorXd(cols));
  for (auto& r : rows)
    for (int i = 0; i < cols; ++i) r[i] = n(rng);
  RecursiveLeastSquares rls(cols);
  std::size_t k = 0;
  for (auto _ : state) {
    rls.add_row(rows[k++ & 1023]);
  }
  benchmark::DoNotOptimize(rls.solve(cols - 1).x);
}
BENCHMARK(BM_RlsUpdate)->Arg(4)->Arg(9);

// One update followed by a fresh estimate with its covariance: the live-progress cost.
static void BM_RlsUpdateAndSolve(benchmark::State& state) {
  const int cols = static_cast<int>(state.range(0));
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 1);
  RecursiveLeastSquares rls(cols);
  Eigen::VectorXd r(cols);
  for (int i = 0; i < 50; ++i) {
    for (int j = 0; j < cols; ++j) r[j] = n(rng);
    rls.add_row(r);
  }
  for (auto _ : state) {
    for (int j = 0; j < cols; ++j) r[j] = n(rng);
    rls.add_row(r);
    benchmark::DoNotOptimize(rls.solve(cols - 1).covariance);
  }
}
BENCHMARK(BM_RlsUpdateAndSolve)->Arg(4)->Arg(9);

static void solve_bench(benchmark::State& state, SyntheticSceneOptions::Plan plan, bool refine, bool reuse_model = false) {
  SyntheticSceneOptions o;
  o.plan = plan;
  o.mask_pose_taught = plan == SyntheticSceneOptions::Plan::kTranslations;
  o.pixel_noise_px = 0.3;
  o.num_views = 15;
  o.min_visible_fraction = 1.0;  // every view sees all 100 points
  const SyntheticScene s = make_synthetic_scene(o);
  CalibrationOptions opt;
  opt.refine = refine;
  if (reuse_model) opt.reuse_model = CameraModelSpec{};  // the live estimates' case: the model given
  for (auto _ : state) benchmark::DoNotOptimize(calibrate(s.problem, opt).flange_T_camera);
  state.counters["points"] = static_cast<double>(s.problem.views.size() * 100);
}
BENCHMARK_CAPTURE(solve_bench, translations_taught_full, SyntheticSceneOptions::Plan::kTranslations, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(solve_bench, translations_taught_model_given, SyntheticSceneOptions::Plan::kTranslations, true, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(solve_bench, translations_taught_linear_only, SyntheticSceneOptions::Plan::kTranslations, false)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(solve_bench, tilted_unknown_mask_full, SyntheticSceneOptions::Plan::kTiltedViews, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(solve_bench, tilted_unknown_mask_model_given, SyntheticSceneOptions::Plan::kTiltedViews, true, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(solve_bench, tilted_unknown_mask_linear_only, SyntheticSceneOptions::Plan::kTiltedViews, false)->Unit(benchmark::kMillisecond);

// Issue 11's target: 30 views x 500 points (a 20 x 25 grid), mask pose unknown, tilted views, flange
// pose error 0.1 mm / 0.01 deg, principal point 18 px off and k1 in the scene. "refine": the
// refinement alone with pose corrections and the variances estimated, the camera model given
// (f, principal point, k1), from the linear start; "calibrate_reused_model": calibrate() with that
// model given (the daemon's live estimates); "calibrate_default": calibrate() with every default
// (the model and the weighting chosen: 8 candidates and the pixel-only fit).
static SyntheticScene large_scene() {
  SyntheticSceneOptions o;
  o.plan = SyntheticSceneOptions::Plan::kTiltedViews;
  o.mask_pose_taught = false;
  o.num_views = 30;
  o.mask = {MaskType::kDotGrid, 20, 25, 0.008};
  o.min_visible_fraction = 1.0;
  o.pixel_noise_px = 0.3;
  o.flange_translation_noise_m = 1e-4;
  o.flange_rotation_noise_deg = 0.01;
  o.principal_point_offset_px = {15.0, -10.0};
  o.lens_k1 = -0.08;
  return make_synthetic_scene(o);
}

static CameraModelSpec large_scene_model() {
  CameraModelSpec m;
  m.principal_point = m.k1 = true;
  return m;
}

static void BM_Refine_PoseCorrections_30x500(benchmark::State& state) {
  const SyntheticScene s = large_scene();
  CalibrationOptions lin;
  lin.refine = false;
  lin.reuse_model = CameraModelSpec{};
  const CalibrationResult l = calibrate(s.problem, lin);
  ModelParameters start{l.linear.flange_T_camera, l.linear.base_T_mask, s.problem.camera};
  start.camera.focal_length_px = l.linear.focal_length_px;
  RefineOptions ro;
  ro.intrinsics = large_scene_model();
  int iterations = 0;
  for (auto _ : state) {
    const RefineResult r = refine(s.problem, start, ro);
    iterations = r.iterations;
    benchmark::DoNotOptimize(r.parameters.flange_T_camera);
  }
  state.counters["points"] = 15000;
  state.counters["lm_iterations"] = iterations;
}
BENCHMARK(BM_Refine_PoseCorrections_30x500)->Unit(benchmark::kMillisecond);

static void BM_Calibrate_30x500(benchmark::State& state, bool reuse) {
  const SyntheticScene s = large_scene();
  CalibrationOptions opt;
  if (reuse) opt.reuse_model = large_scene_model();
  for (auto _ : state) benchmark::DoNotOptimize(calibrate(s.problem, opt).flange_T_camera);
  state.counters["points"] = 15000;
}
BENCHMARK_CAPTURE(BM_Calibrate_30x500, calibrate_reused_model, true)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Calibrate_30x500, calibrate_default, false)->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
