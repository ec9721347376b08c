// Trigger-to-frame time of the GigE Vision path on loopback (Google Benchmark): the driver
// (drivers/camera) sends a software trigger to the simulated camera (sim/camera, Aravis's fake
// camera on 127.0.0.1) and waits for the 1024 x 768 Mono8 frame, as the procedure does for a view.
// Also: grabs under stream packet loss (the fake camera drops packets and never resends), how
// many incomplete frames each costs and how many end within a 600 ms timeout (the figure the
// loss test used to print; how many frames arrive in a given time depends on the machine's load,
// so the test asserts what a grab returns and this reports how long it takes).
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

/// First argument: the packet loss ratio in units of 1e-4; second: 0 free run, 1 software trigger.
/// 640 x 480 Mono8 frames (228 packets of 1400 bytes) as in the loss test.
void BM_GigE_GrabUnderPacketLoss_640x480(benchmark::State& state) {
  hs::RenderSettings s;
  s.mask.type = handeye::vision::MaskType::kModifiedCircleGrid;
  s.mask.rows = 8;
  s.mask.cols = 10;
  s.mask.pitch_m = 0.02;
  s.mask.dot_diameter_m = 0.01;
  s.mask.origin_dot_diameter_m = 0.016;
  s.noise_sigma_grey = 2.0;
  s.seed = 11;
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-BENCH-L");
  server.set_frame(hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 15.0, 20.0, 3.0)).image);
  auto camera = hc::open_gige_camera("127.0.0.1");
  if (state.range(1) == 1) camera->set_trigger(hc::TriggerMode::kSoftware);
  (void)camera->grab(hc::system_now_ns(), std::chrono::milliseconds(5000));  // stream up
  server.set_packet_loss(static_cast<double>(state.range(0)) * 1e-4);
  const std::uint64_t incomplete_before = camera->incomplete_frames();
  std::int64_t within_600_ms = 0, failed = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      auto frame = camera->grab(hc::system_now_ns(), std::chrono::milliseconds(30000));
      benchmark::DoNotOptimize(frame);
      within_600_ms += std::chrono::steady_clock::now() - t0 <= std::chrono::milliseconds(600);
    } catch (const hc::CameraError&) {
      ++failed;
    }
  }
  const auto n = static_cast<double>(state.iterations());
  state.counters["incomplete/grab"] = static_cast<double>(camera->incomplete_frames() - incomplete_before) / n;
  state.counters["within_600ms"] = static_cast<double>(within_600_ms) / n;
  state.counters["failed"] = static_cast<double>(failed);
}
BENCHMARK(BM_GigE_GrabUnderPacketLoss_640x480)
    ->ArgsProduct({{0, 5, 20, 100}, {0, 1}})
    ->Iterations(20)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
