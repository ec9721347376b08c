#include "handeye/sim/still_scene_frames.hpp"

#include <condition_variable>
#include <mutex>
#include <thread>
#include <utility>

#include "handeye/core/rotation.hpp"

namespace handeye::sim {

struct StillSceneFrames::Impl {
  PoseNow now;
  PoseAtRest at_rest;
  Render render;
  Tolerance tolerance;
  std::chrono::milliseconds poll;
  std::chrono::milliseconds repeat_after;

  mutable std::mutex mutex;
  std::condition_variable changed;
  struct Prepared {
    core::Pose pose;
    vision::Image image;
  };
  std::optional<Prepared> ready;      // rendered ahead, not handed over yet
  std::optional<core::Pose> preparing;  // the pose being rendered ahead right now
  std::optional<core::Pose> last_rest;  // the rest pose last prepared
  std::optional<std::chrono::steady_clock::time_point> handed_at;  // the last hand-over of a prepared image
  std::uint64_t next_seed = 0;
  Stats stats;
  bool stop = false;
  std::thread worker;

  void prepare_loop() {
    std::unique_lock<std::mutex> lock(mutex);
    while (!stop) {
      changed.wait_for(lock, poll, [this] { return stop; });
      if (stop) break;
      lock.unlock();
      const std::optional<core::Pose> rest = at_rest();
      lock.lock();
      if (stop) break;
      if (!rest) continue;  // moving: whatever is ready may still match where it stops
      if (preparing) continue;
      if (ready && same_view(ready->pose, *rest, tolerance)) continue;
      if (last_rest && same_view(*last_rest, *rest, tolerance) &&
          (!handed_at || std::chrono::steady_clock::now() - *handed_at < repeat_after)) {
        continue;  // this rest has had its image; another once it has held for a while
      }
      if (ready) {
        ready.reset();
        ++stats.discarded;
      }
      preparing = *rest;
      last_rest = *rest;
      const std::uint64_t seed = next_seed++;
      lock.unlock();
      std::optional<vision::Image> image;
      try {
        image = render(*rest, seed);
      } catch (...) {
        // A render that fails ahead of time fails again, with its message, when a frame is asked.
      }
      lock.lock();
      preparing.reset();
      if (image) {
        ready = Prepared{*rest, std::move(*image)};
        ++stats.prepared;
      }
      changed.notify_all();
    }
  }
};

StillSceneFrames::StillSceneFrames(PoseNow now, PoseAtRest at_rest, Render render, std::uint64_t first_seed,
                                   Tolerance tolerance, std::chrono::milliseconds poll,
                                   std::chrono::milliseconds repeat_after)
    : impl_(std::make_unique<Impl>()) {
  impl_->now = std::move(now);
  impl_->at_rest = std::move(at_rest);
  impl_->render = std::move(render);
  impl_->tolerance = tolerance;
  impl_->poll = poll;
  impl_->repeat_after = repeat_after;
  impl_->next_seed = first_seed;
  impl_->worker = std::thread([this] { impl_->prepare_loop(); });
}

StillSceneFrames::~StillSceneFrames() {
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->stop = true;
  }
  impl_->changed.notify_all();
  impl_->worker.join();
}

vision::Image StillSceneFrames::frame() {
  const core::Pose pose = impl_->now();
  std::unique_lock<std::mutex> lock(impl_->mutex);
  while (true) {
    if (impl_->ready && same_view(impl_->ready->pose, pose, impl_->tolerance)) {
      vision::Image image = std::move(impl_->ready->image);
      impl_->ready.reset();
      ++impl_->stats.handed_prepared;
      impl_->handed_at = std::chrono::steady_clock::now();
      impl_->changed.notify_all();
      return image;
    }
    if (!impl_->stop && impl_->preparing && same_view(*impl_->preparing, pose, impl_->tolerance)) {
      impl_->changed.wait(lock);  // the image of this very pose is on its way
      continue;
    }
    break;
  }
  const std::uint64_t seed = impl_->next_seed++;
  ++impl_->stats.rendered_on_demand;
  lock.unlock();
  return impl_->render(pose, seed);
}

StillSceneFrames::Stats StillSceneFrames::stats() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->stats;
}

bool StillSceneFrames::same_view(const core::Pose& a, const core::Pose& b, const Tolerance& tolerance) {
  return (a.translation() - b.translation()).norm() <= tolerance.translation_m &&
         core::rotation_angle_between(a.linear(), b.linear()) <= tolerance.rotation_rad;
}

}  // namespace handeye::sim
