// handeye-sim-camera: a GigE Vision camera on loopback showing a rendered mask (or an image file),
// for trying the daemon or Aravis tools without hardware. Stops by itself after --seconds.
//
//   handeye-sim-camera --seconds 60 --tilt-deg 20 --noise 2 --truth truth.json
//   arv-camera-test-0.8 --name 127.0.0.1     (another terminal; never use discovery)
#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <thread>

#include "handeye/sim/gige_camera.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/image.hpp"

namespace {
volatile std::sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

/// The command line: what to serve and, for a rendering, the scene.
struct Options {
  double seconds = 60.0;
  std::string image_path;
  std::string truth_path;
  std::string serial = "HANDEYE-SIM-0";
  std::string type = "modified_circle_grid";
  int rows = 10, cols = 10, width = 640, height = 480;
  double pitch_m = 0.0254, dot_m = 0.0127, origin_dot_m = 0.0254 * 0.9;
  double distance_m = 0.6, tilt_deg = 0.0, azimuth_deg = 0.0, roll_deg = 0.0;
  double focal_px = 550.0, noise = 2.0, blur = 0.0, lighting = 0.0;
  std::uint64_t seed = 1;
};

void add_options(CLI::App& app, Options& o) {
  app.add_option("--seconds", o.seconds, "Serve this long, then exit (max 86400)")
      ->check(CLI::Range(0.1, 86400.0));
  app.add_option("--image", o.image_path, "Serve this image file instead of a rendering");
  app.add_option("--truth", o.truth_path, "Write the rendering's ground truth (JSON) here");
  app.add_option("--serial", o.serial, "Serial number the camera reports");
  app.add_option("--mask-type", o.type, "dot_grid, modified_circle_grid or chessboard");
  app.add_option("--rows", o.rows);
  app.add_option("--cols", o.cols);
  app.add_option("--pitch-m", o.pitch_m);
  app.add_option("--dot-diameter-m", o.dot_m);
  app.add_option("--origin-dot-diameter-m", o.origin_dot_m);
  app.add_option("--width", o.width)->check(CLI::Range(16, 2048));
  app.add_option("--height", o.height)->check(CLI::Range(16, 2048));
  app.add_option("--focal-px", o.focal_px);
  app.add_option("--distance-m", o.distance_m);
  app.add_option("--tilt-deg", o.tilt_deg);
  app.add_option("--azimuth-deg", o.azimuth_deg);
  app.add_option("--roll-deg", o.roll_deg);
  app.add_option("--noise", o.noise, "Sensor noise sigma, grey levels");
  app.add_option("--blur", o.blur, "Defocus blur sigma, px");
  app.add_option("--lighting", o.lighting, "Uneven lighting, fraction in [0, 1)");
  app.add_option("--seed", o.seed);
}

/// The mask rendered as the options say (and its ground truth written when asked).
handeye::vision::Image render_frame(const Options& o) {
  handeye::sim::RenderSettings s;
  s.width_px = o.width;
  s.height_px = o.height;
  s.intrinsics = {o.focal_px, o.focal_px, 0.5 * (o.width - 1), 0.5 * (o.height - 1), 0.0, 0.0};
  s.mask.type = handeye::vision::parse_mask_type(o.type);
  s.mask.rows = o.rows;
  s.mask.cols = o.cols;
  s.mask.pitch_m = o.pitch_m;
  if (s.mask.type != handeye::vision::MaskType::kChessboard) s.mask.dot_diameter_m = o.dot_m;
  if (s.mask.type == handeye::vision::MaskType::kModifiedCircleGrid) {
    s.mask.origin_dot_diameter_m = o.origin_dot_m;
  }
  s.noise_sigma_grey = o.noise;
  s.blur_sigma_px = o.blur;
  s.lighting_variation = o.lighting;
  s.seed = o.seed;
  const auto pose = handeye::sim::look_at_mask(s.mask, o.distance_m, o.tilt_deg, o.azimuth_deg, o.roll_deg);
  const auto r = handeye::sim::render_mask(s, pose);
  if (!o.truth_path.empty()) handeye::sim::write_ground_truth(r, s, pose, o.truth_path);
  std::printf("rendered %s %d x %d, seed %llu\n", o.type.c_str(), o.rows, o.cols,
              static_cast<unsigned long long>(o.seed));
  return r.image;
}

/// Serves one frame until the time is up or a signal comes.
void serve(const handeye::vision::Image& frame, const Options& o) {
  handeye::sim::SimGigECamera camera(frame.width, frame.height, o.serial);
  camera.set_frame(frame);
  std::printf("serving %d x %d Mono8 as GigE Vision camera %s on %s for %.1f s\n", frame.width,
              frame.height, o.serial.c_str(), camera.address().c_str(), o.seconds);
  std::fflush(stdout);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(o.seconds);
  while (g_stop == 0 && std::chrono::steady_clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::printf("served %llu frames\n", static_cast<unsigned long long>(camera.frames_served()));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Simulated GigE Vision camera on 127.0.0.1 serving a rendered calibration mask"};
  Options o;
  add_options(app, o);
  CLI11_PARSE(app, argc, argv);
  try {
    const handeye::vision::Image frame = o.image_path.empty()
                                             ? render_frame(o)
                                             : handeye::vision::to_mono(handeye::vision::load_image(o.image_path));
    serve(frame, o);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "handeye-sim-camera: %s\n", e.what());
    return 1;
  }
}
