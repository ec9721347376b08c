// Chessboards: orientation from the colours of the squares where they fix it, the convention
// where they do not, the finders and the corner fit (white-box, through the private headers of
// vision/src/detection), and corner accuracy against the renderer's truth (with a lower bound from
// the injected noise, and OpenCV's cornerSubPix on the same frames for comparison).
//
// Colour convention (docs/vision.md): the renderer, like a printed board, has the square between
// points (0, 0) and (1, 1) dark, and so the board's corner square beyond (0, 0).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <random>
#include <variant>
#include <vector>

#include "detection/checks.hpp"
#include "detection/chessboard_corners.hpp"
#include "detection/chessboard_refinement.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/detection.hpp"

namespace hv = handeye::vision;
namespace hs = handeye::sim;
namespace hd = handeye::vision::detail;

namespace {

hv::MaskSpec board(int rows, int cols) {
  hv::MaskSpec m;
  m.type = hv::MaskType::kChessboard;
  m.rows = rows;
  m.cols = cols;
  m.pitch_m = 0.02;
  return m;
}

hs::RenderSettings settings(const hv::MaskSpec& m, std::uint64_t seed) {
  hs::RenderSettings s;
  s.mask = m;
  s.noise_sigma_grey = 1.5;
  s.blur_sigma_px = 0.7;
  s.lighting_variation = 0.2;
  s.seed = seed;
  return s;
}

/// The truth of the point the detection labels (r, c), mapped through `map` (truth label of a
/// detected label).
template <typename Map>
double worst_error_px(const hv::Detection& d, const hs::RenderResult& r, Map map) {
  double worst = 0.0;
  for (const auto& p : d.points) {
    const auto [tr, tc] = map(p.row, p.col);
    const auto& g = r.truth[static_cast<std::size_t>(tr * d.mask.cols + tc)];
    worst = std::max(worst, std::hypot(p.u_px - g.u_px, p.v_px - g.v_px));
  }
  return worst;
}

const auto same = [](int r, int c) { return std::pair{r, c}; };

/// > 0 when x (along cols) turns clockwise onto y (along rows) on the screen.
double handedness(const hv::Detection& d) {
  const auto& o = d.at(0, 0);
  const auto& x = d.at(0, d.mask.cols - 1);
  const auto& y = d.at(d.mask.rows - 1, 0);
  return (x.u_px - o.u_px) * (y.v_px - o.v_px) - (x.v_px - o.v_px) * (y.u_px - o.u_px);
}

hv::Image mirror_horizontally(const hv::Image& in) {
  hv::Image out = in;
  for (int v = 0; v < in.height; ++v) {
    for (int u = 0; u < in.width; ++u) {
      out.pixels[static_cast<std::size_t>(v * in.width + u)] =
          in.pixels[static_cast<std::size_t>(v * in.width + (in.width - 1 - u))];
    }
  }
  return out;
}

}  // namespace

// ---- orientation -------------------------------------------------------------------------------

TEST(ChessboardOrientation, OddByEvenSquaresAreLabelledLikeTheTruthAtAnyRoll) {
  // 5 x 8 inner corners = 6 x 9 squares and 6 x 5 = 7 x 6: a half turn would swap the colours of
  // opposite corner squares, so the labelling is read from the board, whatever the roll.
  for (const auto& [rows, cols] : {std::pair{5, 8}, std::pair{6, 5}}) {
    const hv::MaskSpec m = board(rows, cols);
    for (const double roll : {0.0, 90.0, 180.0, 270.0, 37.0, -140.0}) {
      const auto r = hs::render_mask(settings(m, 3), hs::look_at_mask(m, 0.55, 25.0, 60.0, roll));
      const auto d = hv::detect(r.image, m);
      ASSERT_TRUE(d.ok()) << rows << " x " << cols << " roll " << roll << ": " << d.reason;
      EXPECT_FALSE(d.ambiguous_orientation) << rows << " x " << cols << " roll " << roll;
      EXPECT_LT(worst_error_px(d, r, same), 0.1) << rows << " x " << cols << " roll " << roll;
      EXPECT_GT(handedness(d), 0.0);
    }
  }
}

TEST(ChessboardOrientation, ColoursInvertedTurnTheLabelsByHalfATurn) {
  // The contract is the colour: in a negative of the image (the square at the truth's (0, 0) now
  // light) the origin is the other dark corner, half a turn from the truth's labels.
  const hv::MaskSpec m = board(5, 8);
  const auto r = hs::render_mask(settings(m, 4), hs::look_at_mask(m, 0.55, 20.0, 0.0, 15.0));
  hv::Image negative = r.image;
  for (auto& px : negative.pixels) px = static_cast<std::uint8_t>(255 - px);
  const auto d = hv::detect(negative, m);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_FALSE(d.ambiguous_orientation);
  EXPECT_LT(worst_error_px(d, r,
                           [&](int rr, int cc) {
                             return std::pair{m.rows - 1 - rr, m.cols - 1 - cc};
                           }),
            0.1);
}

TEST(ChessboardOrientation, MirroredOddByEvenBoardIsLabelledRightHanded) {
  // Such a board is its own mirror image, so a mirrored view cannot be told: it is labelled
  // right-handed from a dark corner, which is the mirror of the true (0, cols - 1).
  const hv::MaskSpec m = board(5, 8);
  const auto r = hs::render_mask(settings(m, 5), hs::look_at_mask(m, 0.55, 15.0, 30.0, 10.0));
  const auto original = hv::detect(r.image, m);
  ASSERT_TRUE(original.ok()) << original.reason;
  const auto d = hv::detect(mirror_horizontally(r.image), m);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_GT(handedness(d), 0.0);
  const auto& mirrored_origin = d.at(0, 0);
  const auto& true_end = original.at(0, m.cols - 1);
  EXPECT_NEAR(mirrored_origin.u_px, r.image.width - 1 - true_end.u_px, 0.1);
  EXPECT_NEAR(mirrored_origin.v_px, true_end.v_px, 0.1);
}

TEST(ChessboardOrientation, SymmetricBoardsKeepTheConventionAndItsFlag) {
  // Even x even squares (5 x 7 inner corners) and odd x odd (6 x 8): the same after half a turn,
  // so (0, 0) is the corner nearest the image's top-left and the result says so.
  for (const auto& [rows, cols] : {std::pair{5, 7}, std::pair{6, 8}}) {
    const hv::MaskSpec m = board(rows, cols);
    const auto r = hs::render_mask(settings(m, 6), hs::look_at_mask(m, 0.55, 15.0, 0.0, 180.0));
    const auto d = hv::detect(r.image, m);
    ASSERT_TRUE(d.ok()) << rows << " x " << cols << ": " << d.reason;
    EXPECT_TRUE(d.ambiguous_orientation);
    // The truth's (0, 0) is at the bottom right: the labels are half a turn from it.
    EXPECT_LT(worst_error_px(d, r,
                             [&](int rr, int cc) {
                               return std::pair{rows - 1 - rr, cols - 1 - cc};
                             }),
              0.1)
        << rows << " x " << cols;
  }
}

TEST(ChessboardOrientation, SquareBoardAtFortyFiveDegreesIsRejectedAsAmbiguous) {
  // 5 x 5 inner corners: a quarter turn maps the board onto itself, colours included. Turned by
  // 45 degrees in a square image, two corners are equally near the top-left: refused.
  const hv::MaskSpec m = board(5, 5);
  auto s = settings(m, 7);
  s.width_px = 480;
  s.height_px = 480;
  s.intrinsics.cx_px = 239.5;
  s.intrinsics.cy_px = 239.5;
  const auto r = hs::render_mask(s, hs::look_at_mask(m, 0.45, 0.0, 0.0, 45.0));
  const auto d = hv::detect(r.image, m);
  EXPECT_EQ(d.status, hv::DetectionStatus::kAmbiguous) << d.reason;
  EXPECT_TRUE(d.points.empty());
}

// ---- the stages (white-box: the private headers of vision/src/detection) --------------------

TEST(ChessboardFinders, ClassicFirstSectorBasedForABoardPrintedToItsEdge) {
  // With a white margin the classic quad finder finds the board; without one (the outer squares
  // touch a dark background) it loses the outer squares and the sector-based finder is used.
  const hv::MaskSpec m = board(5, 8);
  for (const double margin : {1.0, 0.0}) {
    auto s = settings(m, 8);
    s.margin_pitches = margin;
    s.background_grey = 40.0;
    const auto r = hs::render_mask(s, hs::look_at_mask(m, 0.55, 20.0, 30.0, 10.0));
    const cv::Mat gray(r.image.height, r.image.width, CV_8UC1,
                       const_cast<std::uint8_t*>(r.image.pixels.data()));
    const auto coarse = hd::find_chessboard_corners(gray, m, {});
    ASSERT_TRUE(std::holds_alternative<hd::CoarseCorners>(coarse)) << "margin " << margin;
    EXPECT_EQ(std::get<hd::CoarseCorners>(coarse).finder,
              margin > 0.0 ? hd::ChessboardFinder::kClassic : hd::ChessboardFinder::kSectorBased)
        << "margin " << margin;
    const auto d = hv::detect(r.image, m);
    ASSERT_TRUE(d.ok()) << "margin " << margin << ": " << d.reason;
    EXPECT_LT(worst_error_px(d, r, same), 0.1) << "margin " << margin;
  }
}

TEST(ChessboardFinders, SmallSquaresAreFoundWithTheFullResolutionSearch) {
  // 17 x 28 inner corners at 2 MP with squares of 12 px: about 6 px in the default coarse copy
  // (1024 px), too small for the finders there; with coarse_max_side_px = 0 they search the full
  // frame.
  hs::RenderSettings s;
  s.width_px = 1928;
  s.height_px = 1208;
  s.intrinsics = {2000.0, 2000.0, 963.5, 603.5, 0.05, 0.0};
  s.mask = board(17, 28);
  s.mask.pitch_m = 0.015;
  s.blur_sigma_px = 0.8;
  s.noise_sigma_grey = 2.0;
  s.lighting_variation = 0.2;
  s.supersampling = 4;
  s.seed = 5;
  const auto r =
      hs::render_mask(s, hs::look_at_mask(s.mask, 2000.0 * 0.015 / 12.0, 30.0, 30.0, 10.0));
  hv::DetectorOptions full;
  full.coarse_max_side_px = 0;
  const auto d = hv::detect(r.image, s.mask, full);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_FALSE(d.ambiguous_orientation);
  EXPECT_LT(worst_error_px(d, r, same), 0.1);
}

TEST(ChessboardLattice, ACornerASquareOffIsRepairedBeforeRefinement) {
  // The classic finder can put a corner of a strongly blurred board most of a square off (seen on
  // a 2 MP frame, blur 2.5 px, noise 5). Its neighbours' predictions are spoilt by it too, so the
  // worst goes first; then the refinement starts from the prediction.
  const hv::MaskSpec m = board(5, 8);
  const auto r = hs::render_mask(settings(m, 10), hs::look_at_mask(m, 0.55, 30.0, 20.0, 5.0));
  const cv::Mat gray(r.image.height, r.image.width, CV_8UC1,
                     const_cast<std::uint8_t*>(r.image.pixels.data()));
  hd::IndexGrid g;
  g.h = m.rows;
  g.w = m.cols;
  for (const auto& t : r.truth) g.p.emplace_back(t.u_px + 0.4, t.v_px - 0.3);  // coarse corners
  const std::size_t bad = 2 * static_cast<std::size_t>(m.cols);                // corner (2, 0)
  const cv::Point2d step = g.p[bad + 1] - g.p[bad];
  g.p[bad] += 0.7 * cv::Point2d(step.y, -step.x);
  ASSERT_EQ(hd::repair_worst_outliers(g.p, g.h, g.w, 3), 1);
  ASSERT_FALSE(hd::first_lattice_outlier(g.p, g.h, g.w).has_value());
  hd::refine_corners(gray, g);
  for (std::size_t k = 0; k < g.p.size(); ++k) {
    EXPECT_LT(std::hypot(g.p[k].x - r.truth[k].u_px, g.p[k].y - r.truth[k].v_px), 0.05)
        << "corner " << k;
  }
  // More bad corners than allowed: reported as such.
  g.p[0] += 0.7 * step;
  g.p[10] -= 0.7 * step;
  g.p[20] += 0.7 * cv::Point2d(step.y, -step.x);
  EXPECT_EQ(hd::repair_worst_outliers(g.p, g.h, g.w, 2), 3);
}

TEST(ChessboardCornerFit, FitsACornerAndRefusesAPatchWithoutOne) {
  const hv::MaskSpec m = board(5, 8);
  const auto r = hs::render_mask(settings(m, 9), hs::look_at_mask(m, 0.55, 30.0, 20.0, 5.0));
  const cv::Mat gray(r.image.height, r.image.width, CV_8UC1,
                     const_cast<std::uint8_t*>(r.image.pixels.data()));
  const auto truth = [&](int row, int col) {
    const auto& g = r.truth[static_cast<std::size_t>(row * m.cols + col)];
    return cv::Point2d(g.u_px, g.v_px);
  };
  const cv::Point2d q = truth(2, 3);
  const cv::Point2d step_col = truth(2, 4) - q;
  const cv::Point2d step_row = truth(3, 3) - q;
  const hd::SmoothedArea smooth = hd::smooth_area(gray, {q}, 40.0);
  // From 0.4 px off: back to the corner.
  const auto fit = hd::fit_x_corner(smooth, q + cv::Point2d(0.3, -0.25), step_col, step_row,
                                    0.35 * cv::norm(step_col));
  ASSERT_TRUE(fit.ok);
  EXPECT_LT(cv::norm(fit.corner - q), 0.03);
  // The middle of a square has no corner: refused.
  const cv::Point2d middle = q + 0.5 * (step_col + step_row);
  const auto none = hd::fit_x_corner(smooth, middle, step_col, step_row, 0.3 * cv::norm(step_col));
  EXPECT_FALSE(none.ok);
}

// ---- accuracy ----------------------------------------------------------------------------------

namespace {

/// An 800 x 600 camera (f = 800 px, principal point 12 px and -9 px off centre, k1 = -0.08) and a
/// 7 x 10 board of 20 mm squares 0.4 m away: squares of about 40 px; blur 0.8 px, lighting 0.2.
/// Noise is added to the clean render by with_noise().
hs::RenderSettings accuracy_scene(double noise_grey, std::uint64_t seed) {
  hs::RenderSettings s;
  s.width_px = 800;
  s.height_px = 600;
  s.intrinsics = {800.0, 800.0, 411.5, 290.5, -0.08, 0.0};
  s.mask = board(7, 10);
  s.blur_sigma_px = 0.8;
  s.lighting_variation = 0.2;
  s.noise_sigma_grey = noise_grey;
  s.seed = seed;
  return s;
}

/// Cramer-Rao bound (px RMS over the corners, both axes) for the corner positions of a noise-free
/// image under Gaussian pixel noise sigma, for an estimator that knows everything but the
/// position: Fisher information sum(grad I grad I^T) / sigma^2 over the pixels nearer to the
/// corner than half its shortest neighbour distance. Estimating the edge directions, blur and
/// shading as well can only do worse.
double corner_bound_rms_px(const hs::RenderResult& clean, const hv::MaskSpec& m, double sigma) {
  const cv::Mat img(clean.image.height, clean.image.width, CV_8UC1,
                    const_cast<std::uint8_t*>(clean.image.pixels.data()));
  cv::Mat gu, gv;
  cv::Sobel(img, gu, CV_64F, 1, 0, 1, 0.5);  // central differences
  cv::Sobel(img, gv, CV_64F, 0, 1, 1, 0.5);
  double sum = 0.0;
  for (int r = 0; r < m.rows; ++r) {
    for (int c = 0; c < m.cols; ++c) {
      const auto& g = clean.truth[static_cast<std::size_t>(r * m.cols + c)];
      double shortest = HUGE_VAL;
      for (const auto& [dr, dc] :
           {std::pair{0, 1}, std::pair{0, -1}, std::pair{1, 0}, std::pair{-1, 0}}) {
        if (r + dr < 0 || c + dc < 0 || r + dr >= m.rows || c + dc >= m.cols) continue;
        const auto& n = clean.truth[static_cast<std::size_t>((r + dr) * m.cols + c + dc)];
        shortest = std::min(shortest, std::hypot(n.u_px - g.u_px, n.v_px - g.v_px));
      }
      const double radius = 0.5 * shortest;
      double a = 0.0, b = 0.0, d = 0.0;
      for (int v = static_cast<int>(g.v_px - radius); v <= static_cast<int>(g.v_px + radius) + 1;
           ++v) {
        for (int u = static_cast<int>(g.u_px - radius); u <= static_cast<int>(g.u_px + radius) + 1;
             ++u) {
          if (std::hypot(u - g.u_px, v - g.v_px) > radius) continue;
          const double x = gu.at<double>(v, u);
          const double y = gv.at<double>(v, u);
          a += x * x;
          b += x * y;
          d += y * y;
        }
      }
      sum += sigma * sigma * (a + d) / (a * d - b * b);  // trace of the inverse information
    }
  }
  return std::sqrt(sum / m.point_count());
}

struct Errors {
  double ours_rms_px = 0.0;
  double subpix_rms_px = 0.0;  // cornerSubPix, 0.3 square window, started 0.3 px off the truth
};

struct Scene {
  handeye::core::Pose camera_T_mask;
  hs::RenderResult clean;  // rendered without noise
};

/// The scenes: tilts 0, 25 and 40 degrees, two azimuths and rolls each, rendered once.
const std::vector<Scene>& scenes() {
  static const std::vector<Scene> all = [] {
    std::vector<Scene> out;
    const hv::MaskSpec m = board(7, 10);
    for (const double tilt : {0.0, 25.0, 40.0}) {
      for (int k = 1; k <= 2; ++k) {
        const auto pose = hs::look_at_mask(m, 0.4, tilt, 35.0 * k, 20.0 + 50.0 * k);
        out.push_back({pose, hs::render_mask(accuracy_scene(0.0, 1), pose)});
      }
    }
    return out;
  }();
  return all;
}

/// The clean image with Gaussian noise of sigma grey levels, rounded to 8 bits.
hv::Image with_noise(const hv::Image& clean, double sigma, std::uint64_t seed) {
  hv::Image out = clean;
  if (sigma <= 0.0) return out;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  for (auto& px : out.pixels) {
    px = static_cast<std::uint8_t>(std::clamp(std::lround(px + noise(rng)), 0L, 255L));
  }
  return out;
}

/// Corner errors against the truth over the scenes (seeds 1.. per scene, printed), ours and
/// cornerSubPix with a window of 0.3 square (the previous refinement) started 0.3 px off the truth.
Errors measure(double noise_grey, double* bound_rms_px) {
  const hv::MaskSpec m = board(7, 10);
  double ours2 = 0.0, sub2 = 0.0, bound2 = 0.0;
  int n = 0;
  std::uint64_t seed = 0;
  for (const Scene& scene : scenes()) {
    const hs::RenderResult& r = scene.clean;
    const hv::Image image = with_noise(r.image, noise_grey, ++seed);
    const auto d = hv::detect(image, m);
    EXPECT_TRUE(d.ok()) << "noise " << noise_grey << " seed " << seed << ": " << d.reason;
    if (!d.ok()) continue;
    std::vector<cv::Point2f> start;
    for (const auto& g : r.truth) {
      start.emplace_back(static_cast<float>(g.u_px + 0.3), static_cast<float>(g.v_px - 0.3));
    }
    const cv::Mat img(image.height, image.width, CV_8UC1,
                      const_cast<std::uint8_t*>(image.pixels.data()));
    const int half = static_cast<int>(std::lround(0.3 * 800.0 * m.pitch_m / 0.4));
    cv::cornerSubPix(img, start, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
    for (const auto& p : d.points) {
      const auto k = static_cast<std::size_t>(p.row * m.cols + p.col);
      const auto& g = r.truth[k];
      ours2 += std::pow(p.u_px - g.u_px, 2) + std::pow(p.v_px - g.v_px, 2);
      sub2 += std::pow(start[k].x - g.u_px, 2) + std::pow(start[k].y - g.v_px, 2);
      ++n;
    }
    if (bound_rms_px != nullptr) bound2 += std::pow(corner_bound_rms_px(r, m, noise_grey), 2);
  }
  Errors e;
  if (n > 0) {
    e.ours_rms_px = std::sqrt(ours2 / n);
    e.subpix_rms_px = std::sqrt(sub2 / n);
  }
  if (bound_rms_px != nullptr)
    *bound_rms_px = std::sqrt(bound2 / static_cast<double>(scenes().size()));
  std::printf("noise %.1f grey (seeds 1-%d): ours %.4f px RMS, cornerSubPix %.4f px RMS",
              noise_grey, static_cast<int>(seed), e.ours_rms_px, e.subpix_rms_px);
  if (bound_rms_px != nullptr) std::printf(", bound %.4f px RMS", *bound_rms_px);
  std::printf("\n");
  return e;
}

}  // namespace

TEST(ChessboardAccuracy, CornersNearTheNoiseBoundAndBetterThanCornerSubPix) {
  double bound2 = 0.0, bound4 = 0.0;
  const Errors clean = measure(0.0, nullptr);
  const Errors noisy = measure(2.0, &bound2);
  const Errors noisier = measure(4.0, &bound4);
  // Without noise only the detector's own bias is left: below the bound at 2 grey levels.
  EXPECT_LT(clean.ours_rms_px, bound2);
  // No estimator beats the bound; ours stays within twice it.
  EXPECT_GE(noisy.ours_rms_px, bound2);
  EXPECT_LE(noisy.ours_rms_px, 2.0 * bound2);
  EXPECT_GE(noisier.ours_rms_px, bound4);
  EXPECT_LE(noisier.ours_rms_px, 2.0 * bound4);
  // The error follows the noise.
  EXPECT_GT(noisier.ours_rms_px / noisy.ours_rms_px, 1.5);
  EXPECT_LT(noisier.ours_rms_px / noisy.ours_rms_px, 2.5);
  // Better than cornerSubPix on the same frames, with and without noise.
  EXPECT_LT(clean.ours_rms_px, clean.subpix_rms_px);
  EXPECT_LT(noisy.ours_rms_px, noisy.subpix_rms_px);
  EXPECT_LT(noisier.ours_rms_px, noisier.subpix_rms_px);
}
