// Chessboard detection side by side with OpenCV 4.6, on the same rendered frames, against the
// renderer's ground truth. Run: bench_chessboard (about 6 minutes; --benchmark_filter=2MP for the
// 2 MP set alone).
//
// Frames: a 17 x 28 inner-corner board (15 mm squares) at 2 MP (1928 x 1208, f = 2000 px) and at
// 5 MP (2448 x 2048, f = 2400 px), kFrames views each: tilt 0 to 45 degrees in even steps, azimuth
// and roll at random, the board filling 55 - 80 % of the image width where the tilt allows;
// per frame at random: defocus blur 0.5 - 1.5 px, sensor noise 1 - 3 grey levels, uneven lighting
// 0.1 - 0.4, radial distortion k1 in [-0.15, 0.15], the principal point up to 20 px off the
// image centre. Seeds are fixed: every method sees the same pixels.
//
// Methods (each benchmark is one method on one frame set; an iteration is one frame):
//   Classic_CornerSubPix11   findChessboardCorners (adaptive threshold, normalise) on the full
//                            frame, then cornerSubPix 23 x 23 (OpenCV's tutorial settings)
//   SB                       findChessboardCornersSB, no flags
//   SB_Exhaustive_Accuracy   findChessboardCornersSB, NORMALIZE | EXHAUSTIVE | ACCURACY
//   Previous                 the previous handeye detector: SB with those flags, then cornerSubPix
//                            with a window of 0.3 square (at most 25 x 25)
//   CoarseClassic_CornerSubPix  our coarse stage alone: findChessboardCorners on the image scaled
//   to
//                            1024 px, then cornerSubPix at full resolution (0.3 square)
//   Detect                   vision::detect (coarse classic, cornerSubPix, X-corner model fit,
//                            checks, labelling by colour)
// Also: BM_Chessboard_2MP_Hard, the 2 MP views with blur 2.5 px, noise 5 grey levels and lighting
// 0.6 (each timed once; not the SB finder alone); BM_Chessboard_2MP_NoCompleteBoard/Detect, the
// time of a frame without a complete board (four views cut by the image border and a blank frame),
// where every finder has to give up. Counters: detected = fraction of frames found; rms_px / max_px
// = corner error against the truth over all corners of the frames found (OpenCV's corners matched
// to the nearest true corner; vision::detect's by their labels); labels_ok = fraction of the frames
// found whose every label is the true one (vision::detect only: OpenCV does not label).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "handeye/sim/renderer.hpp"
#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"

namespace hv = handeye::vision;
namespace hs = handeye::sim;

namespace {

constexpr int kFrames = 8;

struct Frame {
  hs::RenderResult render;
  /// A view of the rendered pixels (valid while the frame lives and is not moved).
  [[nodiscard]] cv::Mat gray() const {
    return {render.image.height, render.image.width, CV_8UC1,
            const_cast<std::uint8_t*>(render.image.pixels.data())};
  }
};

struct FrameSet {
  hv::MaskSpec mask;
  std::vector<Frame> frames;
};

hv::MaskSpec board() {
  hv::MaskSpec m;
  m.type = hv::MaskType::kChessboard;
  m.rows = 17;
  m.cols = 28;
  m.pitch_m = 0.015;
  return m;
}

/// True when every square of the board (and a 12 px margin) is inside the image.
bool board_fits(const hs::RenderSettings& s, const handeye::core::Pose& camera_T_mask) {
  for (int r = -1; r <= s.mask.rows; ++r) {
    for (int c = -1; c <= s.mask.cols; ++c) {
      const Eigen::Vector3d p = camera_T_mask * s.mask.point_m(r, c);
      const Eigen::Vector2d uv = hv::project(s.intrinsics, p);
      if (!(uv.x() > 12 && uv.y() > 12 && uv.x() < s.width_px - 13 && uv.y() < s.height_px - 13)) {
        return false;
      }
    }
  }
  return true;
}

/// Frame k of a set: the board's pose, camera and image degradations drawn from a seed; `hard`
/// replaces the degradations by strong ones (blur 2.5 px, noise 5 grey levels, lighting 0.6).
Frame render_frame(int width, int height, double focal_px, int k, bool hard = false) {
  std::mt19937_64 rng(1000 + static_cast<std::uint64_t>(k) +
                      97 * static_cast<std::uint64_t>(width));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  hs::RenderSettings s;
  s.width_px = width;
  s.height_px = height;
  s.mask = board();
  s.intrinsics = {focal_px,
                  focal_px,
                  0.5 * (width - 1) + 40.0 * (u(rng) - 0.5),
                  0.5 * (height - 1) + 40.0 * (u(rng) - 0.5),
                  0.3 * (u(rng) - 0.5),
                  0.0};
  s.blur_sigma_px = 0.5 + u(rng);
  s.noise_sigma_grey = 1.0 + 2.0 * u(rng);
  s.lighting_variation = 0.1 + 0.3 * u(rng);
  if (hard) {
    s.blur_sigma_px = 2.5;
    s.noise_sigma_grey = 5.0;
    s.lighting_variation = 0.6;
  }
  s.supersampling = 8;
  s.seed = 1 + static_cast<std::uint64_t>(k);
  const double tilt = 45.0 * k / (kFrames - 1);
  const double azimuth = 360.0 * u(rng);
  const double roll = 360.0 * u(rng);
  const double board_width_m = (s.mask.cols + 1) * s.mask.pitch_m;
  double distance_m = focal_px * board_width_m / ((0.55 + 0.25 * u(rng)) * width);
  handeye::core::Pose pose = hs::look_at_mask(s.mask, distance_m, tilt, azimuth, roll);
  while (!board_fits(s, pose)) {
    distance_m *= 1.05;
    pose = hs::look_at_mask(s.mask, distance_m, tilt, azimuth, roll);
  }
  return Frame{hs::render_mask(s, pose)};
}

FrameSet make_set(int width, int height, double focal_px, bool hard = false) {
  FrameSet set;
  set.mask = board();
  for (int k = 0; k < kFrames; ++k) {
    set.frames.push_back(render_frame(width, height, focal_px, k, hard));
  }
  return set;
}

/// Frames without a complete board: four views of the 2 MP set with the board moved sideways by
/// a third of its width (cut by the image border), and a blank grey frame with noise.
FrameSet make_cut_set() {
  FrameSet set;
  set.mask = board();
  for (int k = 0; k < 4; ++k) {
    hs::RenderSettings s;
    s.width_px = 1928;
    s.height_px = 1208;
    s.mask = board();
    s.intrinsics = {2000.0, 2000.0, 963.5, 603.5, 0.05, 0.0};
    s.blur_sigma_px = 0.8;
    s.noise_sigma_grey = 2.0;
    s.lighting_variation = 0.2;
    s.supersampling = 8;
    s.seed = 50 + static_cast<std::uint64_t>(k);
    handeye::core::Pose pose = hs::look_at_mask(s.mask, 0.6, 10.0 * k, 40.0 * k, 25.0 * k);
    const double side = (k % 2 == 0 ? 1.0 : -1.0) * (s.mask.cols + 1) * s.mask.pitch_m / 3.0;
    pose.translation().x() += k < 2 ? side : 0.0;
    pose.translation().y() += k < 2 ? 0.0 : 0.6 * side;
    set.frames.push_back(Frame{hs::render_mask(s, pose)});
  }
  Frame blank = set.frames.back();
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(128.0, 2.0);
  for (auto& px : blank.render.image.pixels) {
    px = static_cast<std::uint8_t>(std::clamp(std::lround(noise(rng)), 0L, 255L));
  }
  set.frames.push_back(std::move(blank));
  return set;
}

const FrameSet& set_2mp() {
  static const FrameSet set = make_set(1928, 1208, 2000.0);
  return set;
}

const FrameSet& set_5mp() {
  static const FrameSet set = make_set(2448, 2048, 2400.0);
  return set;
}

const FrameSet& set_2mp_hard() {
  static const FrameSet set = make_set(1928, 1208, 2000.0, true);
  return set;
}

const FrameSet& set_cut() {
  static const FrameSet set = make_cut_set();
  return set;
}

/// A detection result as the benchmark scores it: corners and, when labelled, their labels.
struct Found {
  bool ok = false;
  std::vector<cv::Point2d> corners;
  std::vector<std::pair<int, int>> labels;  // empty when the method does not label
};

using Method = Found (*)(const FrameSet&, const Frame&);

Found from_opencv(bool ok, const std::vector<cv::Point2f>& corners) {
  Found f;
  f.ok = ok && corners.size() == static_cast<std::size_t>(board().point_count());
  for (const auto& c : corners) f.corners.emplace_back(c.x, c.y);
  return f;
}

cv::Size pattern(const FrameSet& s) { return {s.mask.cols, s.mask.rows}; }

int third_of_a_square(const std::vector<cv::Point2f>& c, int cols) {
  double sum = 0.0;
  int n = 0;
  for (std::size_t k = 0; k + 1 < c.size(); ++k) {
    if (static_cast<int>((k + 1) % static_cast<std::size_t>(cols)) == 0) continue;
    sum += cv::norm(c[k + 1] - c[k]);
    ++n;
  }
  return std::clamp(static_cast<int>(std::lround(0.3 * sum / std::max(1, n))), 2, 12);
}

Found classic_subpix11(const FrameSet& s, const Frame& f) {
  std::vector<cv::Point2f> c;
  const bool ok = cv::findChessboardCorners(
      f.gray(), pattern(s), c, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
  if (ok) {
    cv::cornerSubPix(f.gray(), c, cv::Size(11, 11), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 30, 0.001));
  }
  return from_opencv(ok, c);
}

Found sb_plain(const FrameSet& s, const Frame& f) {
  std::vector<cv::Point2f> c;
  const bool ok = cv::findChessboardCornersSB(f.gray(), pattern(s), c, 0);
  return from_opencv(ok, c);
}

constexpr int kSbFlags =
    cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_EXHAUSTIVE | cv::CALIB_CB_ACCURACY;

Found sb_accuracy(const FrameSet& s, const Frame& f) {
  std::vector<cv::Point2f> c;
  const bool ok = cv::findChessboardCornersSB(f.gray(), pattern(s), c, kSbFlags);
  return from_opencv(ok, c);
}

Found previous(const FrameSet& s, const Frame& f) {
  std::vector<cv::Point2f> c;
  const bool ok = cv::findChessboardCornersSB(f.gray(), pattern(s), c, kSbFlags);
  if (ok) {
    const int half = third_of_a_square(c, s.mask.cols);
    cv::cornerSubPix(f.gray(), c, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
  }
  return from_opencv(ok, c);
}

Found coarse_classic_subpix(const FrameSet& s, const Frame& f) {
  const double scale = 1024.0 / std::max(f.gray().cols, f.gray().rows);
  cv::Mat small;
  cv::resize(f.gray(), small, cv::Size(), scale, scale, cv::INTER_AREA);
  std::vector<cv::Point2f> c;
  const bool ok = cv::findChessboardCorners(
      small, pattern(s), c, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
  if (ok) {
    for (auto& p : c) {
      p.x = static_cast<float>((p.x + 0.5) / scale - 0.5);
      p.y = static_cast<float>((p.y + 0.5) / scale - 0.5);
    }
    const int half = third_of_a_square(c, s.mask.cols);
    cv::cornerSubPix(f.gray(), c, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
  }
  return from_opencv(ok, c);
}

Found ours(const FrameSet& s, const Frame& f) {
  const hv::Detection d = hv::detect(f.render.image, s.mask);
  Found out;
  out.ok = d.ok();
  for (const auto& p : d.points) {
    out.corners.emplace_back(p.u_px, p.v_px);
    out.labels.emplace_back(p.row, p.col);
  }
  return out;
}

struct Score {
  int detected = 0;
  int labelled_right = 0;
  double sum2 = 0.0;
  int corners = 0;
  double max_px = 0.0;
};

/// Adds a frame's result: errors to the labelled truth point, or to the nearest one.
void score(const FrameSet& s, const Frame& f, const Found& found, Score* sc) {
  if (!found.ok) return;
  ++sc->detected;
  bool labels_right = !found.labels.empty();
  for (std::size_t k = 0; k < found.corners.size(); ++k) {
    const cv::Point2d p = found.corners[k];
    std::size_t nearest = 0;
    double best = HUGE_VAL;
    for (std::size_t t = 0; t < f.render.truth.size(); ++t) {
      const auto& g = f.render.truth[t];
      const double e = std::hypot(p.x - g.u_px, p.y - g.v_px);
      if (e < best) {
        best = e;
        nearest = t;
      }
    }
    double e = best;
    if (!found.labels.empty()) {
      const auto [r, c] = found.labels[k];
      const auto& g = f.render.truth[static_cast<std::size_t>(r * s.mask.cols + c)];
      e = std::hypot(p.x - g.u_px, p.y - g.v_px);
      labels_right =
          labels_right && f.render.truth[nearest].row == r && f.render.truth[nearest].col == c;
    }
    sc->sum2 += e * e;
    sc->max_px = std::max(sc->max_px, e);
    ++sc->corners;
  }
  if (labels_right) ++sc->labelled_right;
}

void run(benchmark::State& state, const FrameSet& set, Method method) {
  Score sc;
  std::size_t k = 0;
  int frames = 0;
  for (auto _ : state) {
    const Frame& f = set.frames[k++ % set.frames.size()];
    Found found = method(set, f);
    benchmark::DoNotOptimize(found);
    state.PauseTiming();
    if (frames < static_cast<int>(set.frames.size())) score(set, f, found, &sc);  // once each
    ++frames;
    state.ResumeTiming();
  }
  const int scored = std::min(frames, static_cast<int>(set.frames.size()));
  state.counters["detected"] = static_cast<double>(sc.detected) / std::max(1, scored);
  state.counters["rms_px"] = sc.corners > 0 ? std::sqrt(sc.sum2 / sc.corners) : NAN;
  state.counters["max_px"] = sc.corners > 0 ? sc.max_px : NAN;
  if (method == &ours) {
    state.counters["labels_ok"] =
        sc.detected > 0 ? static_cast<double>(sc.labelled_right) / sc.detected : NAN;
  }
}

void add(const std::string& name, const FrameSet& (*get)(), Method method, int iterations) {
  benchmark::RegisterBenchmark(name.c_str(),
                               [get, method](benchmark::State& st) { run(st, get(), method); })
      ->Iterations(iterations)
      ->MeasureProcessCPUTime()
      ->Unit(benchmark::kMillisecond);
}

void register_all() {
  struct Entry {
    const char* name;
    Method method;
    int passes;  // how many times each frame is timed
  };
  const Entry methods[] = {
      {"Classic_CornerSubPix11", &classic_subpix11, 3},
      {"SB", &sb_plain, 1},
      {"SB_Exhaustive_Accuracy", &sb_accuracy, 1},
      {"Previous", &previous, 1},
      {"CoarseClassic_CornerSubPix", &coarse_classic_subpix, 3},
      {"Detect", &ours, 3},
  };
  struct Set {
    const char* name;
    const FrameSet& (*get)();
  };
  const Set sets[] = {{"2MP_1928x1208", &set_2mp}, {"5MP_2448x2048", &set_5mp}};
  for (const Set& s : sets) {
    for (const Entry& m : methods) {
      add(std::string("BM_Chessboard_") + s.name + "/" + m.name, s.get, m.method,
          kFrames * m.passes);
    }
  }
  // Strongly degraded frames: detection rate and accuracy against the previous detector.
  for (const Entry& m : methods) {
    if (m.method == &sb_plain || m.method == &sb_accuracy) continue;
    add(std::string("BM_Chessboard_2MP_Hard/") + m.name, &set_2mp_hard, m.method, kFrames);
  }
  // What a frame without a complete board costs (5 frames, each timed once). Not the classic
  // finder with its default flags: it takes minutes to give up on such a 2 MP frame.
  add("BM_Chessboard_2MP_NoCompleteBoard/Detect", &set_cut, &ours, 5);
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
