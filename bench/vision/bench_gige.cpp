// Trigger-to-frame time of the GigE Vision path on loopback (Google Benchmark): the driver
// (drivers/camera) sends a software trigger to the simulated camera (sim/camera, Aravis's fake
// camera on 127.0.0.1) and waits for the 1024 x 768 Mono8 frame, as the procedure does for a view.
// Takes the machine-wide simulated camera on 127.0.0.1: run it while nothing else does.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <memory>

#include "handeye/camera/camera.hpp"
#include "handeye/sim/cell_scene.hpp"
#include "handeye/sim/gige_camera.hpp"
#include "handeye/sim/renderer.hpp"

namespace {
namespace hc = handeye::camera;
namespace hs = handeye::sim;

/// First argument 0: the camera serves a fixed frame (exposure, trigger latency and transfer);
/// 1: it renders the frame when triggered (what handeye-sim does with --render-on-trigger).
/// Second argument: the exposure time (us); the simulated camera sends a frame no sooner than its
/// exposure after the trigger, and the driver takes no frame whose exposure began before the grab.
void BM_GigE_SoftwareTriggerGrab_1024x768(benchmark::State& state) {
  hs::RenderSettings s = hs::cell_render_settings();
  const handeye::core::Pose pose = hs::look_at_mask(s.mask, 0.35, 10.0, 30.0, 5.0);
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-BENCH");
  server.set_frame(hs::render_mask(s, pose).image);
  if (state.range(0) == 1) {
    server.set_frame_source([s, pose]() mutable {
      ++s.seed;
      return hs::render_mask(s, pose).image;
    });
  }
  auto camera = hc::open_gige_camera("127.0.0.1");
  camera->set_exposure_us(static_cast<double>(state.range(1)));
  camera->set_trigger(hc::TriggerMode::kSoftware);
  (void)camera->grab(hc::system_now_ns(), std::chrono::milliseconds(5000));  // stream up
  for (auto _ : state) {
    auto frame = camera->grab(hc::system_now_ns(), std::chrono::milliseconds(5000));
    benchmark::DoNotOptimize(frame);
  }
  state.counters["packet_size_B"] = static_cast<double>(server.stream_packet_size());
}
BENCHMARK(BM_GigE_SoftwareTriggerGrab_1024x768)->Args({0, 10000})->Args({0, 1000})->Args({1, 10000})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
