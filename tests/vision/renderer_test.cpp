// The renderer (sim/camera): determinism, ground truth, distortion, and its settings checks.
#include "handeye/sim/renderer.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace hv = handeye::vision;
namespace hs = handeye::sim;
namespace fs = std::filesystem;

namespace {
hs::RenderSettings settings() {
  hs::RenderSettings s;
  s.mask.type = hv::MaskType::kModifiedCircleGrid;
  s.mask.rows = 6;
  s.mask.cols = 8;
  s.mask.pitch_m = 0.02;
  s.mask.dot_diameter_m = 0.01;
  s.mask.origin_dot_diameter_m = 0.016;
  s.noise_sigma_grey = 2.0;
  s.seed = 42;
  return s;
}
}  // namespace

TEST(Renderer, DeterministicForASeed) {
  auto s = settings();
  const auto pose = hs::look_at_mask(s.mask, 0.45, 20.0, 10.0, 5.0);
  const auto a = hs::render_mask(s, pose);
  const auto b = hs::render_mask(s, pose);
  EXPECT_EQ(a.image.pixels, b.image.pixels);
  s.seed = 43;
  const auto c = hs::render_mask(s, pose);
  EXPECT_NE(a.image.pixels, c.image.pixels);
}

TEST(Renderer, FrontoParallelGroundTruthIsTheRegularGrid) {
  auto s = settings();
  const auto pose = hs::look_at_mask(s.mask, 0.5, 0.0);
  const auto r = hs::render_mask(s, pose);
  const double pitch_px = s.intrinsics.fx_px * s.mask.pitch_m / 0.5;
  const auto& o = r.truth[0];
  for (const auto& g : r.truth) {
    EXPECT_TRUE(g.visible);
    EXPECT_NEAR(g.u_px - o.u_px, g.col * pitch_px, 1e-9);
    EXPECT_NEAR(g.v_px - o.v_px, g.row * pitch_px, 1e-9);
  }
  // The grid is centred on the principal point.
  const auto& last = r.truth.back();
  EXPECT_NEAR(0.5 * (o.u_px + last.u_px), s.intrinsics.cx_px, 1e-9);
  EXPECT_NEAR(0.5 * (o.v_px + last.v_px), s.intrinsics.cy_px, 1e-9);
}

TEST(Renderer, DistortedViewDetectedAtTheDistortedTruth) {
  auto s = settings();
  s.noise_sigma_grey = 0.0;
  s.intrinsics.k1 = -0.25;
  s.intrinsics.k2 = 0.08;
  const auto pose = hs::look_at_mask(s.mask, 0.4, 10.0, 0.0, 0.0);
  const auto r = hs::render_mask(s, pose);
  const auto d = hv::detect(r.image, s.mask);
  ASSERT_TRUE(d.ok()) << d.reason;
  double worst = 0.0;
  for (const auto& p : d.points) {
    const auto& g = r.truth[static_cast<std::size_t>(p.row * s.mask.cols + p.col)];
    worst = std::max(worst, std::hypot(p.u_px - g.u_px, p.v_px - g.v_px));
  }
  EXPECT_LT(worst, 0.05);
  // unproject_normalised inverts the distortion.
  const Eigen::Vector2d uv(600.0, 20.0);
  const Eigen::Vector2d xy = hv::unproject_normalised(s.intrinsics, uv);
  EXPECT_NEAR((hv::project(s.intrinsics, Eigen::Vector3d(xy.x(), xy.y(), 1.0)) - uv).norm(), 0.0,
              1e-9);
}

TEST(Renderer, GroundTruthFileHasEveryPoint) {
  const auto s = settings();
  const auto pose = hs::look_at_mask(s.mask, 0.45, 20.0);
  const auto r = hs::render_mask(s, pose);
  const fs::path out = fs::path(HANDEYE_BINARY_DIR) / "tests" / "vision" / "truth.json";
  fs::create_directories(out.parent_path());
  hs::write_ground_truth(r, s, pose, out);
  std::ifstream in(out);
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j.at("format"), "handeye-render-truth/1");
  ASSERT_EQ(j.at("points").size(), r.truth.size());
  EXPECT_DOUBLE_EQ(j.at("points")[5].at("u_px").get<double>(), r.truth[5].u_px);
  EXPECT_EQ(j.at("render").at("seed").get<std::uint64_t>(), 42u);
}

TEST(Renderer, SettingsAreValidated) {
  auto s = settings();
  s.mask.dot_diameter_m = 0.0;
  try {
    (void)hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 0.0));
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dot_diameter_m"), std::string::npos) << e.what();
  }
  s = settings();
  s.supersampling = 0;
  EXPECT_THROW((void)hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 0.0)),
               std::invalid_argument);
}
