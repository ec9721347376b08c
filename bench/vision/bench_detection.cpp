// Detection time per frame. Run: bench_vision --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include <cstdio>
#include <filesystem>

#include "handeye/sim/cell_scene.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace hv = handeye::vision;
namespace hs = handeye::sim;

namespace {

hv::MaskSpec mask() {
  hv::MaskSpec m;
  m.type = hv::MaskType::kModifiedCircleGrid;
  m.rows = 10;
  m.cols = 10;
  m.pitch_m = 0.0254;
  m.dot_diameter_m = 0.0127;
  m.origin_dot_diameter_m = 0.0229;
  return m;
}

/// A view of the grid filling about 40 % of the image width, 25 degrees of tilt, noise 2 grey
/// levels, seed 3.
hv::Image rendered(int width, int height, double focal_px) {
  hs::RenderSettings s;
  s.width_px = width;
  s.height_px = height;
  s.intrinsics = {focal_px, focal_px, 0.5 * (width - 1), 0.5 * (height - 1), 0.0, 0.0};
  s.mask = mask();
  s.noise_sigma_grey = 2.0;
  s.lighting_variation = 0.2;
  s.seed = 3;
  const double grid_m = 9 * s.mask.pitch_m;
  const double distance_m = focal_px * grid_m / (0.4 * width);
  return hs::render_mask(s, hs::look_at_mask(s.mask, distance_m, 25.0, 30.0, 5.0)).image;
}

void run(benchmark::State& state, const hv::Image& image, const hv::MaskSpec& m) {
  if (image.empty() || !hv::detect(image, m).ok()) {
    state.SkipWithError("the mask is not detected in the benchmark image");
    return;
  }
  for (auto _ : state) {
    hv::Detection d = hv::detect(image, m);
    benchmark::DoNotOptimize(d);
  }
  state.counters["px"] = static_cast<double>(image.width) * image.height;
}

void BM_Detect_640x480(benchmark::State& state) {
  static const hv::Image image = rendered(640, 480, 550.0);
  run(state, image, mask());
}
BENCHMARK(BM_Detect_640x480)->Unit(benchmark::kMillisecond);

void BM_Detect_2448x2048(benchmark::State& state) {
  static const hv::Image image = rendered(2448, 2048, 2100.0);
  run(state, image, mask());
}
BENCHMARK(BM_Detect_2448x2048)->Unit(benchmark::kMillisecond);

void BM_Detect_Real_rct_10x10_view0(benchmark::State& state) {
  static const hv::Image image = [] {
    try {
      return hv::load_image(std::filesystem::path(HANDEYE_TESTDATA_DIR) / "rct_10x10" / "images" /
                            "0.png");
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s\n", e.what());
      return hv::Image{};
    }
  }();
  hv::MaskSpec m = mask();
  m.dot_diameter_m = 0.0;
  m.origin_dot_diameter_m = 0.0;
  run(state, image, m);
}
BENCHMARK(BM_Detect_Real_rct_10x10_view0)->Unit(benchmark::kMillisecond);

/// The simulated cell's frame (sim::cell_render_settings: 1024 x 768, f 1000 px, blur 0.6 px,
/// noise 2 grey levels, lighting 0.15) seen from its start pose, 0.35 m above the mask.
void BM_Render_SimCell_1024x768(benchmark::State& state) {
  // Argument: supersampling of the pixels near an edge (the cell uses 8).
  hs::RenderSettings s = hs::cell_render_settings();
  s.supersampling = static_cast<int>(state.range(0));
  const handeye::core::Pose pose = hs::look_at_mask(s.mask, 0.35, 10.0, 30.0, 5.0);
  for (auto _ : state) {
    ++s.seed;
    hs::RenderResult r = hs::render_mask(s, pose);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_Render_SimCell_1024x768)->Arg(8)->Arg(4)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
