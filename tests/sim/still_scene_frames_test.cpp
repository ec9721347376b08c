// StillSceneFrames: a frame always shows the scene at the pose it has when the frame is taken,
// whether it was prepared ahead or rendered when asked; no image is handed over twice.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/sim/still_scene_frames.hpp"

namespace {
namespace hs = handeye::sim;
using handeye::core::Pose;
using std::chrono::milliseconds;

Pose pose_at(double x_m, double angle_rad = 0.0) {
  Pose p = Pose::Identity();
  p.linear() = handeye::core::axis_rotation(handeye::core::Axis::kZ, angle_rad);
  p.translation() = Eigen::Vector3d(x_m, 0.02, 0.35);
  return p;
}

/// A scene whose pose and rest the test sets, and a renderer that records the pose of every
/// render under its seed and writes the seed into the image.
struct Scene {
  std::mutex mutex;
  Pose now = pose_at(0.0);
  std::optional<Pose> rest = pose_at(0.0);
  std::map<std::uint64_t, Pose> rendered;  // seed -> pose
  milliseconds render_time{0};
  std::atomic<int> renders_started{0};

  hs::StillSceneFrames::PoseNow pose_now() {
    return [this] {
      std::lock_guard<std::mutex> lock(mutex);
      return now;
    };
  }
  hs::StillSceneFrames::PoseAtRest pose_at_rest() {
    return [this] {
      std::lock_guard<std::mutex> lock(mutex);
      return rest;
    };
  }
  hs::StillSceneFrames::Render render() {
    return [this](const Pose& p, std::uint64_t seed) {
      ++renders_started;
      std::this_thread::sleep_for(render_time);
      handeye::vision::Image image = handeye::vision::make_mono_image(16, 16);
      for (int i = 0; i < 8; ++i) image.pixels[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(seed >> (8 * i));
      std::lock_guard<std::mutex> lock(mutex);
      rendered.emplace(seed, p);
      return image;
    };
  }
  void set(const Pose& n, std::optional<Pose> r) {
    std::lock_guard<std::mutex> lock(mutex);
    now = n;
    rest = r;
  }
  Pose pose_of(const handeye::vision::Image& image) {
    const std::uint64_t seed = seed_of(image);
    std::lock_guard<std::mutex> lock(mutex);
    const auto it = rendered.find(seed);
    EXPECT_NE(it, rendered.end()) << "seed " << seed << " was never rendered";
    return it == rendered.end() ? Pose::Identity() : it->second;
  }
  static std::uint64_t seed_of(const handeye::vision::Image& image) {
    std::uint64_t seed = 0;
    for (int i = 0; i < 8; ++i) seed |= static_cast<std::uint64_t>(image.pixels[static_cast<std::size_t>(i)]) << (8 * i);
    return seed;
  }
};

/// Waits (bounded: 30 s, generous since it ends when they are) until the preparing thread has
/// rendered `n` images ahead.
bool wait_prepared(const hs::StillSceneFrames& frames, std::uint64_t n) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (frames.stats().prepared < n) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(milliseconds(1));
  }
  return true;
}

bool same(const Pose& a, const Pose& b) { return (a.matrix() - b.matrix()).norm() == 0.0; }

const hs::StillSceneFrames::Tolerance kTol{};
const milliseconds kPoll{1};
const milliseconds kNever{3'600'000};

TEST(StillSceneFrames, RendersWhenAskedWhileTheSceneMoves) {
  Scene scene;
  scene.set(pose_at(0.01), std::nullopt);
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 100, kTol, kPoll, kNever);
  std::this_thread::sleep_for(milliseconds(20));
  const auto image = frames.frame();
  EXPECT_TRUE(same(scene.pose_of(image), pose_at(0.01)));
  EXPECT_EQ(Scene::seed_of(image), 100u);
  EXPECT_EQ(frames.stats().prepared, 0u);
  EXPECT_EQ(frames.stats().rendered_on_demand, 1u);
}

TEST(StillSceneFrames, HandsOverTheImagePreparedWhereTheSceneRests) {
  Scene scene;
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 7, kTol, kPoll, kNever);
  ASSERT_TRUE(wait_prepared(frames, 1));
  const int renders = scene.renders_started.load();
  const auto image = frames.frame();
  EXPECT_EQ(scene.renders_started.load(), renders) << "the frame was rendered when asked, not prepared";
  EXPECT_TRUE(same(scene.pose_of(image), pose_at(0.0)));
  EXPECT_EQ(frames.stats().handed_prepared, 1u);
  EXPECT_EQ(frames.stats().rendered_on_demand, 0u);
}

TEST(StillSceneFrames, ASceneStillConvergingWithinTheToleranceGetsThePreparedImage) {
  Scene scene;
  scene.set(pose_at(0.0 + 0.5e-9, 0.5e-9), pose_at(0.0));  // the servo lag's last nanometre
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 1, kTol, kPoll, kNever);
  ASSERT_TRUE(wait_prepared(frames, 1));
  const auto image = frames.frame();
  EXPECT_EQ(frames.stats().handed_prepared, 1u);
  EXPECT_TRUE(same(scene.pose_of(image), pose_at(0.0)));
}

TEST(StillSceneFrames, ASceneNotYetWhereItWillRestIsRenderedWhereItIs) {
  for (const Pose& off : {pose_at(2e-9), pose_at(0.0, 2e-9), pose_at(1e-4)}) {
    Scene scene;
    scene.set(off, pose_at(0.0));
    hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 1, kTol, kPoll, kNever);
    ASSERT_TRUE(wait_prepared(frames, 1));
    const auto image = frames.frame();
    EXPECT_TRUE(same(scene.pose_of(image), off)) << "the frame must show the scene where it is";
    EXPECT_EQ(frames.stats().handed_prepared, 0u);
    EXPECT_EQ(frames.stats().rendered_on_demand, 1u);
  }
}

TEST(StillSceneFrames, NoImageIsHandedOverTwice) {
  Scene scene;
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 50, kTol, kPoll, kNever);
  ASSERT_TRUE(wait_prepared(frames, 1));
  const auto a = frames.frame();
  const auto b = frames.frame();  // same rest, at once: rendered when asked, with its own noise
  EXPECT_NE(Scene::seed_of(a), Scene::seed_of(b));
  EXPECT_TRUE(same(scene.pose_of(b), pose_at(0.0)));
  EXPECT_EQ(frames.stats().handed_prepared, 1u);
  EXPECT_EQ(frames.stats().rendered_on_demand, 1u);
}

TEST(StillSceneFrames, ARestThatHoldsAfterAHandOverIsPreparedAgain) {
  Scene scene;
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 1, kTol, kPoll, milliseconds(20));
  ASSERT_TRUE(wait_prepared(frames, 1));
  const auto a = frames.frame();
  ASSERT_TRUE(wait_prepared(frames, 2));
  const auto b = frames.frame();
  EXPECT_NE(Scene::seed_of(a), Scene::seed_of(b));
  EXPECT_EQ(frames.stats().handed_prepared, 2u);
  EXPECT_EQ(frames.stats().rendered_on_demand, 0u);
}

TEST(StillSceneFrames, AFrameAskedWhileItsImageIsPreparedWaitsForIt) {
  Scene scene;
  scene.render_time = milliseconds(150);
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 1, kTol, kPoll, kNever);
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (scene.renders_started.load() == 0 && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(milliseconds(1));
  ASSERT_EQ(scene.renders_started.load(), 1);
  const auto image = frames.frame();
  EXPECT_EQ(scene.renders_started.load(), 1) << "a second render of the same pose was started";
  EXPECT_EQ(frames.stats().handed_prepared, 1u);
  EXPECT_TRUE(same(scene.pose_of(image), pose_at(0.0)));
}

TEST(StillSceneFrames, APreparedImageIsDiscardedWhenTheSceneRestsElsewhere) {
  Scene scene;
  hs::StillSceneFrames frames(scene.pose_now(), scene.pose_at_rest(), scene.render(), 1, kTol, kPoll, kNever);
  ASSERT_TRUE(wait_prepared(frames, 1));
  scene.set(pose_at(0.05), std::nullopt);  // moving
  std::this_thread::sleep_for(milliseconds(10));
  EXPECT_EQ(frames.stats().discarded, 0u) << "kept while moving: it may come back";
  scene.set(pose_at(0.05), pose_at(0.05));
  ASSERT_TRUE(wait_prepared(frames, 2));
  EXPECT_EQ(frames.stats().discarded, 1u);
  const auto image = frames.frame();
  EXPECT_TRUE(same(scene.pose_of(image), pose_at(0.05)));
  EXPECT_EQ(frames.stats().handed_prepared, 1u);
}

TEST(StillSceneFrames, ToleranceIsOnTranslationAndRotation) {
  EXPECT_TRUE(hs::StillSceneFrames::same_view(pose_at(0.0), pose_at(1e-9), kTol));
  EXPECT_FALSE(hs::StillSceneFrames::same_view(pose_at(0.0), pose_at(1.1e-9), kTol));
  EXPECT_TRUE(hs::StillSceneFrames::same_view(pose_at(0.0, 0.0), pose_at(0.0, 0.9e-9), kTol));
  EXPECT_FALSE(hs::StillSceneFrames::same_view(pose_at(0.0, 0.0), pose_at(0.0, 1.2e-9), kTol));
}

}  // namespace
