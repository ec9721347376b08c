// Labelling rules and rejections, on rendered views (known truth) and on edited real images:
// rotated, mirrored, cropped, inverted, larger than specified, cluttered.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "handeye/sim/renderer.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/overlay.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace hv = handeye::vision;
namespace hs = handeye::sim;
namespace fs = std::filesystem;

namespace {

hv::MaskSpec dots(hv::MaskType type, int rows, int cols) {
  hv::MaskSpec m;
  m.type = type;
  m.rows = rows;
  m.cols = cols;
  m.pitch_m = 0.02;
  m.dot_diameter_m = 0.008;
  m.origin_dot_diameter_m = type == hv::MaskType::kModifiedCircleGrid ? 0.014 : 0.0;
  return m;
}

hs::RenderSettings settings_for(const hv::MaskSpec& m, std::uint64_t seed = 7) {
  hs::RenderSettings s;
  s.mask = m;
  s.noise_sigma_grey = 1.0;
  s.seed = seed;
  return s;
}

/// Largest distance (px) between detected point (r, c) and the truth of label map(r, c).
template <typename Map>
double worst_error_px(const hv::Detection& d, const hs::RenderResult& truth, Map map) {
  double worst = 0.0;
  for (const auto& p : d.points) {
    const auto [tr, tc] = map(p.row, p.col);
    const auto& g = truth.truth[static_cast<std::size_t>(tr * d.mask.cols + tc)];
    worst = std::max(worst, std::hypot(p.u_px - g.u_px, p.v_px - g.v_px));
  }
  return worst;
}

auto same = [](int r, int c) { return std::pair{r, c}; };

hv::Image mirror_horizontally(const hv::Image& in) {
  hv::Image out = in;
  const int bpp = hv::bytes_per_pixel(in.format);
  for (int v = 0; v < in.height; ++v) {
    for (int u = 0; u < in.width; ++u) {
      for (int k = 0; k < bpp; ++k) {
        out.pixels[static_cast<std::size_t>((v * in.width + u) * bpp + k)] =
            in.pixels[static_cast<std::size_t>((v * in.width + (in.width - 1 - u)) * bpp + k)];
      }
    }
  }
  return out;
}

hv::Image crop(const hv::Image& in, int u0, int v0, int w, int h) {
  hv::Image out;
  out.width = w;
  out.height = h;
  out.format = in.format;
  const int bpp = hv::bytes_per_pixel(in.format);
  for (int v = v0; v < v0 + h; ++v) {
    const auto* row = in.pixels.data() + static_cast<std::size_t>((v * in.width + u0) * bpp);
    out.pixels.insert(out.pixels.end(), row, row + w * bpp);
  }
  return out;
}

double handedness(const hv::Detection& d) {
  const auto& o = d.at(0, 0);
  const auto& x = d.at(0, d.mask.cols - 1);
  const auto& y = d.at(d.mask.rows - 1, 0);
  return (x.u_px - o.u_px) * (y.v_px - o.v_px) - (x.v_px - o.v_px) * (y.u_px - o.u_px);
}

const fs::path kRct = fs::path(HANDEYE_TESTDATA_DIR) / "rct_10x10" / "images";

hv::MaskSpec rct_mask() {
  hv::MaskSpec m;
  m.type = hv::MaskType::kModifiedCircleGrid;
  m.rows = 10;
  m.cols = 10;
  m.pitch_m = 0.0254;
  return m;
}

}  // namespace

// ---- modified circle grid ------------------------------------------------------------------

TEST(ModifiedCircleGrid, RectangularGridLabelledLikeTheTruthAtAnyRoll) {
  const auto m = dots(hv::MaskType::kModifiedCircleGrid, 6, 8);
  for (const double roll : {0.0, 37.0, 90.0, 180.0, -120.0}) {
    const auto pose = hs::look_at_mask(m, 0.45, 20.0, 30.0, roll);
    const auto r = hs::render_mask(settings_for(m), pose);
    const auto d = hv::detect(r.image, m);
    ASSERT_TRUE(d.ok()) << "roll " << roll << ": " << d.reason;
    EXPECT_FALSE(d.ambiguous_orientation);
    EXPECT_LT(worst_error_px(d, r, same), 0.1) << "roll " << roll;
    EXPECT_GT(handedness(d), 0.0);
  }
}

TEST(ModifiedCircleGrid, MirroredRectangularGridIsRejected) {
  const auto m = dots(hv::MaskType::kModifiedCircleGrid, 6, 8);
  const auto r = hs::render_mask(settings_for(m), hs::look_at_mask(m, 0.45, 15.0, 0.0, 10.0));
  ASSERT_TRUE(hv::detect(r.image, m).ok());
  const auto d = hv::detect(mirror_horizontally(r.image), m);
  EXPECT_EQ(d.status, hv::DetectionStatus::kMirrored) << d.reason;
  EXPECT_TRUE(d.points.empty());
  EXPECT_NE(d.reason.find("mirrored"), std::string::npos) << d.reason;
}

TEST(ModifiedCircleGrid, MirroredSquareGridIsRelabelledRightHanded) {
  // A mirrored square grid with its origin dot is the same pattern with rows and cols swapped:
  // the rule (origin dot, right-handed) still labels it consistently.
  const hv::Image image = hv::load_image(kRct / "0.png");
  const auto d = hv::detect(mirror_horizontally(image), rct_mask());
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_GT(handedness(d), 0.0);
  EXPECT_GT(d.at(0, 0).diameter_px, 1.5 * d.at(1, 1).diameter_px);
  const auto original = hv::detect(image, rct_mask());
  ASSERT_TRUE(original.ok());
  // The origin is the same dot, mirrored.
  EXPECT_NEAR(d.at(0, 0).u_px, image.width - 1 - original.at(0, 0).u_px, 0.05);
  EXPECT_NEAR(d.at(0, 0).v_px, original.at(0, 0).v_px, 0.05);
}

TEST(ModifiedCircleGrid, CroppedRealViewsAreRejectedNotMislabelled) {
  const hv::Image image = hv::load_image(kRct / "0.png");
  const auto full = hv::detect(image, rct_mask());
  ASSERT_TRUE(full.ok());
  double umin = 1e9, umax = -1e9, vmin = 1e9;
  for (const auto& p : full.points) {
    umin = std::min(umin, p.u_px);
    umax = std::max(umax, p.u_px);
    vmin = std::min(vmin, p.v_px);
  }
  struct Case {
    const char* what;
    int u0, v0, w, h;
  };
  const int cut_right = static_cast<int>(umax) - 2;  // through the last column of dots
  const int cut_left = static_cast<int>(umin) + 3;   // through the origin's column
  const int cut_top = static_cast<int>(vmin) + 3;    // through the top row
  for (const Case& c :
       {Case{"right column cut", 0, 0, cut_right, image.height},
        Case{"left column cut", cut_left, 0, image.width - cut_left, image.height},
        Case{"top row cut", 0, cut_top, image.width, image.height - cut_top},
        Case{"half the grid", 0, 0, static_cast<int>((umin + umax) / 2), image.height}}) {
    const auto d = hv::detect(crop(image, c.u0, c.v0, c.w, c.h), rct_mask());
    EXPECT_FALSE(d.ok()) << c.what;
    EXPECT_TRUE(d.status == hv::DetectionStatus::kPartial ||
                d.status == hv::DetectionStatus::kNotFound)
        << c.what << ": " << d.reason;
    EXPECT_FALSE(d.reason.empty());
    std::printf("%s: %s\n", c.what, d.reason.c_str());
  }
}

TEST(ModifiedCircleGrid, NoDistinctOriginDotIsAmbiguous) {
  auto m = dots(hv::MaskType::kModifiedCircleGrid, 6, 8);
  auto plain = m;
  plain.origin_dot_diameter_m = m.dot_diameter_m;
  const auto r = hs::render_mask(settings_for(plain), hs::look_at_mask(m, 0.45, 10.0));
  const auto d = hv::detect(r.image, m);
  EXPECT_EQ(d.status, hv::DetectionStatus::kAmbiguous) << d.reason;
}

TEST(ModifiedCircleGrid, GridLargerThanSpecifiedIsRejected) {
  const auto big = dots(hv::MaskType::kDotGrid, 7, 9);
  const auto r = hs::render_mask(settings_for(big), hs::look_at_mask(big, 0.5, 10.0));
  auto asked = big;
  asked.rows = 6;
  const auto d = hv::detect(r.image, asked);
  EXPECT_FALSE(d.ok()) << "a 6 x 9 sub-grid of a 7 x 9 grid must not be labelled";
  std::printf("6 x 9 asked of a 7 x 9 grid: %s\n", d.reason.c_str());
}

TEST(ModifiedCircleGrid, ClutterBlurAndUnevenLightingStillDetected) {
  const auto m = dots(hv::MaskType::kModifiedCircleGrid, 6, 8);
  auto s = settings_for(m, 11);
  s.stray_blobs = 6;
  s.blur_sigma_px = 1.2;
  s.lighting_variation = 0.5;
  s.noise_sigma_grey = 3.0;
  const auto r = hs::render_mask(s, hs::look_at_mask(m, 0.45, 25.0, 60.0, 5.0));
  const auto d = hv::detect(r.image, m);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_LT(worst_error_px(d, r, same), 0.15);
  const fs::path out = fs::path(HANDEYE_BINARY_DIR) / "tests" / "vision" / "overlay_clutter.png";
  fs::create_directories(out.parent_path());
  hv::write_overlay(r.image, d, out);
  EXPECT_TRUE(fs::exists(out));
}

// ---- symmetric dot grid ----------------------------------------------------------------------

TEST(DotGrid, OriginIsTheCornerNearestTheTopLeftAndFlaggedAmbiguous) {
  const auto m = dots(hv::MaskType::kDotGrid, 5, 7);
  const int R = m.rows;
  const int C = m.cols;
  // Roll 0: the truth's (0, 0) is at the top left already.
  {
    const auto r = hs::render_mask(settings_for(m), hs::look_at_mask(m, 0.45, 15.0, 0.0, 0.0));
    const auto d = hv::detect(r.image, m);
    ASSERT_TRUE(d.ok()) << d.reason;
    EXPECT_TRUE(d.ambiguous_orientation);
    EXPECT_LT(worst_error_px(d, r, same), 0.1);
  }
  // Roll 180: the truth's (0, 0) is at the bottom right, so the labels turn by half a turn.
  {
    const auto r = hs::render_mask(settings_for(m), hs::look_at_mask(m, 0.45, 15.0, 0.0, 180.0));
    const auto d = hv::detect(r.image, m);
    ASSERT_TRUE(d.ok()) << d.reason;
    EXPECT_TRUE(d.ambiguous_orientation);
    EXPECT_LT(worst_error_px(d, r,
                             [&](int rr, int cc) {
                               return std::pair{R - 1 - rr, C - 1 - cc};
                             }),
              0.1);
    EXPECT_GT(handedness(d), 0.0);
  }
}

TEST(DotGrid, SquareGridAtFortyFiveDegreesIsAmbiguous) {
  // A square image with the grid centred and turned by 45 degrees: its left and top corners are
  // equally far from the image's top-left pixel.
  const auto m = dots(hv::MaskType::kDotGrid, 6, 6);
  auto s = settings_for(m);
  s.width_px = 480;
  s.height_px = 480;
  s.intrinsics.cx_px = 239.5;
  s.intrinsics.cy_px = 239.5;
  const auto r = hs::render_mask(s, hs::look_at_mask(m, 0.45, 0.0, 0.0, 45.0));
  const auto d = hv::detect(r.image, m);
  EXPECT_EQ(d.status, hv::DetectionStatus::kAmbiguous) << d.reason;
}

TEST(DotGrid, LightDotsOnDarkAreFound) {
  const auto m = dots(hv::MaskType::kDotGrid, 5, 7);
  auto s = settings_for(m);
  s.inverted = true;
  const auto r = hs::render_mask(s, hs::look_at_mask(m, 0.45, 20.0, 45.0, 0.0));
  const auto d = hv::detect(r.image, m);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_TRUE(d.light_on_dark);
  EXPECT_LT(worst_error_px(d, r, same), 0.1);
  auto dark_only = m;
  dark_only.polarity = hv::Polarity::kDarkOnLight;
  EXPECT_FALSE(hv::detect(r.image, dark_only).ok());
}

// ---- chessboard --------------------------------------------------------------------------------

TEST(Chessboard, CornersFoundAndLabelledLikeTheTruth) {
  hv::MaskSpec m;
  m.type = hv::MaskType::kChessboard;
  m.rows = 5;
  m.cols = 7;
  m.pitch_m = 0.025;
  const auto r = hs::render_mask(settings_for(m), hs::look_at_mask(m, 0.5, 20.0, 30.0, 0.0));
  const auto d = hv::detect(r.image, m);
  ASSERT_TRUE(d.ok()) << d.reason;
  EXPECT_TRUE(d.ambiguous_orientation);
  EXPECT_GT(handedness(d), 0.0);
  EXPECT_LT(worst_error_px(d, r, same), 0.15);
}

TEST(Chessboard, SmallerSpecThanTheBoardIsNeverLabelled) {
  // A 6 x 8 board asked as smaller boards: OpenCV can "find" a 4 x 6 board on every second corner;
  // the square check rejects it.
  hv::MaskSpec board;
  board.type = hv::MaskType::kChessboard;
  board.rows = 6;
  board.cols = 8;
  board.pitch_m = 0.02;
  const auto r = hs::render_mask(settings_for(board), hs::look_at_mask(board, 0.5, 15.0, 30.0));
  ASSERT_TRUE(hv::detect(r.image, board).ok());
  for (const auto& [rows, cols] : {std::pair{4, 6}, std::pair{5, 7}, std::pair{5, 8}}) {
    auto asked = board;
    asked.rows = rows;
    asked.cols = cols;
    const auto d = hv::detect(r.image, asked);
    EXPECT_FALSE(d.ok()) << rows << " x " << cols << " of a 6 x 8 board";
    std::printf("%d x %d asked of a 6 x 8 chessboard: %s\n", rows, cols, d.reason.c_str());
  }
}

// ---- bad input ---------------------------------------------------------------------------------

TEST(Detect, BlankAndEmptyImages) {
  const auto m = dots(hv::MaskType::kModifiedCircleGrid, 6, 8);
  hv::Image blank = hv::make_mono_image(320, 240);
  std::fill(blank.pixels.begin(), blank.pixels.end(), std::uint8_t{200});
  hv::DetectorOptions o;
  o.image_name = "blank.png";
  const auto d = hv::detect(blank, m, o);
  EXPECT_EQ(d.status, hv::DetectionStatus::kNotFound);
  EXPECT_NE(d.reason.find("blank.png"), std::string::npos) << d.reason;
  hv::Image broken;
  broken.width = 10;
  broken.height = 10;  // no pixels
  EXPECT_EQ(hv::detect(broken, m).status, hv::DetectionStatus::kInvalidInput);
  auto bad = m;
  bad.pitch_m = -1.0;
  EXPECT_THROW(hv::detect(blank, bad), std::invalid_argument);
}

TEST(Image, LoadErrorsNameTheFile) {
  try {
    (void)hv::load_image("/nonexistent/frame_12.png");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("frame_12.png"), std::string::npos) << e.what();
  }
}
