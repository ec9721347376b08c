#include "handeye/camera/watched_camera.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <condition_variable>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>
#include <vector>

namespace handeye::camera {

namespace {
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

long long ms_until(Clock::time_point t) {
  return std::max<long long>(0, std::chrono::duration_cast<milliseconds>(t - Clock::now()).count());
}
}  // namespace

struct WatchedCamera::Impl {
  Impl(std::string d, CameraOpener o, std::unique_ptr<Camera> first, CameraWatchOptions op)
      : name(std::move(d)), opener(std::move(o)), opt(op), cam(std::move(first)) {
    if (opt.check_period.count() <= 0 || opt.reopen_backoff_initial.count() <= 0 ||
        opt.reopen_backoff_max < opt.reopen_backoff_initial || opt.failures_before_reopen < 1) {
      throw std::invalid_argument("camera watch options: periods and backoff must be positive, reopen_backoff_max >= "
                                  "reopen_backoff_initial, failures_before_reopen >= 1");
    }
    if (!opener) throw std::invalid_argument("camera watch: no opener");
    last_activity = Clock::now();
    backoff = opt.reopen_backoff_initial;
    if (cam) {
      remember_controls(*cam);
    } else {
      health.state = CameraState::kLost;
      health.reason = "not opened yet";
      next_attempt = Clock::now();
    }
    thread = std::thread([this] { watch(); });
  }

  ~Impl() {
    {
      std::lock_guard sl(st_mu);
      stopping = true;
    }
    cv.notify_all();
    if (thread.joinable()) thread.join();
  }

  // ---- the state (st_mu) ----
  // A grab or check failed: stalled, or lost once failures_before_reopen came in a row. cam_mu held.
  void failed(const std::string& reason, bool grab) {
    bool lose = false;
    {
      std::lock_guard sl(st_mu);
      if (grab) ++health.failed_grabs;
      ++consecutive;
      health.reason = reason;
      last_activity = Clock::now();
      lose = consecutive >= opt.failures_before_reopen;
      if (!lose && health.state != CameraState::kStalled) {
        health.state = CameraState::kStalled;
        spdlog::warn("camera {}: stalled: {}", name, reason);
      }
    }
    if (lose) lost(reason);
  }

  // The camera is taken out of service (closed by the watch thread) and reopened with backoff. cam_mu held.
  void lost(const std::string& reason) {
    {
      std::lock_guard sl(st_mu);
      if (cam) {
        incomplete_closed += cam->incomplete_frames();
        closing.push_back(std::move(cam));
      }
      health.state = CameraState::kLost;
      health.reason = reason;
      lost_reason = reason;
      lost_since = Clock::now();
      backoff = opt.reopen_backoff_initial;
      next_attempt = Clock::now() + backoff;
      attempts = 0;
      spdlog::warn("camera {}: lost: {}; reopening in {} ms", name, reason, backoff.count());
    }
    cv.notify_all();
  }

  void succeeded() {
    std::lock_guard sl(st_mu);
    consecutive = 0;
    last_activity = Clock::now();
    if (health.state != CameraState::kOk) spdlog::info("camera {}: frames arrive again", name);
    health.state = CameraState::kOk;
    health.reason.clear();
  }

  std::string unavailable() const {
    std::lock_guard sl(st_mu);
    std::string s = name + ": camera " + std::string(to_string(health.state)) + ": " + health.reason;
    if (health.state == CameraState::kLost) s += "; next reopen attempt in " + std::to_string(ms_until(next_attempt)) + " ms";
    return s;
  }

  // ---- the camera (cam_mu) ----
  vision::Image grab(std::int64_t not_before_ns, milliseconds timeout) {
    std::lock_guard cl(cam_mu);
    if (!cam) throw CameraError(unavailable());
    try {
      vision::Image img = cam->grab(not_before_ns, timeout);
      succeeded();
      return img;
    } catch (const CameraLostError& e) {
      {
        std::lock_guard sl(st_mu);
        ++health.failed_grabs;
      }
      lost(e.what());
      throw;
    } catch (const CameraError& e) {
      failed(e.what(), true);
      if (cam) (void)check_locked();  // a stall, or is the camera gone?
      throw;
    }
  }

  // cam_mu held, cam set: one check, its outcome recorded; the failure, if any.
  std::optional<std::string> check_locked() {
    try {
      cam->check();
      std::lock_guard sl(st_mu);
      last_activity = Clock::now();
      return std::nullopt;
    } catch (const CameraLostError& e) {
      lost(e.what());
      return std::string(e.what());
    } catch (const CameraError& e) {
      failed(e.what(), false);
      return std::string(e.what());
    }
  }

  void remember_controls(const Camera& c) {
    has_exposure = c.has_exposure();
    has_gain = c.has_gain();
    has_trigger = c.has_trigger();
  }

  template <typename F>
  void with_camera(F&& f) {
    std::lock_guard cl(cam_mu);
    if (!cam) throw CameraError(unavailable());
    f(*cam);
  }

  // ---- the watch thread ----
  void watch() {
    std::unique_lock sl(st_mu);
    // The next idle check: a check period after the last grab or check, and after the last time the
    // thread came to check (a grab in progress makes it skip, not spin).
    Clock::time_point next_check = Clock::now() + opt.check_period;
    while (!stopping) {
      const auto due_check = [&] { return std::max(next_check, last_activity + opt.check_period); };
      const Clock::time_point wake = health.state == CameraState::kLost ? next_attempt : due_check();
      cv.wait_until(sl, wake, [&] { return stopping || !closing.empty(); });
      if (stopping) break;
      std::vector<std::unique_ptr<Camera>> old;
      old.swap(closing);
      const auto now = Clock::now();
      const bool attempt = health.state == CameraState::kLost && now >= next_attempt;
      const bool idle = health.state != CameraState::kLost && now >= due_check();
      if (idle) next_check = now + opt.check_period;
      sl.unlock();
      old.clear();  // closed here, not on the grab that found it gone (closing a dead camera takes time)
      if (attempt) reopen();
      if (idle) idle_check();
      sl.lock();
    }
  }

  void idle_check() {
    std::unique_lock cl(cam_mu, std::try_to_lock);
    if (!cl.owns_lock()) return;  // a grab is running: it checks the camera itself
    if (cam) (void)check_locked();
  }

  void reopen() {
    int n = 0;
    {
      std::lock_guard sl(st_mu);
      health.state = CameraState::kReopening;
      n = ++attempts;
    }
    spdlog::info("camera {}: reopening (attempt {})", name, n);
    std::optional<double> exposure, gain;
    std::optional<TriggerMode> trig;
    {
      std::lock_guard cl(cam_mu);
      exposure = exposure_us;
      gain = gain_db;
      trig = trigger;
    }
    std::unique_ptr<Camera> fresh;
    std::string error;
    try {
      fresh = opener();
      if (exposure) fresh->set_exposure_us(*exposure);
      if (gain) fresh->set_gain_db(*gain);
      if (trig) fresh->set_trigger(*trig);
    } catch (const std::exception& e) {
      fresh.reset();
      error = e.what();
    }
    std::lock_guard cl(cam_mu);
    std::lock_guard sl(st_mu);
    if (!fresh) {
      backoff = std::min(backoff * 2, opt.reopen_backoff_max);
      next_attempt = Clock::now() + backoff;
      health.state = CameraState::kLost;
      health.reason = lost_reason + "; reopening failed (attempt " + std::to_string(n) + "): " + error;
      spdlog::warn("camera {}: reopening failed (attempt {}): {}; next attempt in {} ms", name, n, error, backoff.count());
      return;
    }
    remember_controls(*fresh);
    cam = std::move(fresh);
    const double down_s = std::chrono::duration<double>(Clock::now() - lost_since).count();
    ++health.reopens;
    health.state = CameraState::kOk;
    health.reason.clear();
    consecutive = 0;
    last_activity = Clock::now();
    spdlog::info("camera {}: reopened after {} attempt(s), {:.1f} s after it was lost ({})", name, n, down_s, lost_reason);
  }

  const std::string name;
  const CameraOpener opener;
  const CameraWatchOptions opt;

  // The camera and what talks to it, one at a time. Lock order: cam_mu, then st_mu.
  mutable std::mutex cam_mu;
  std::unique_ptr<Camera> cam;
  bool has_exposure = false, has_gain = false, has_trigger = false;  ///< the last camera's
  std::optional<double> exposure_us, gain_db;                        ///< applied again after a reopen
  std::optional<TriggerMode> trigger;

  // The state: health() reads it without waiting for the camera.
  mutable std::mutex st_mu;
  std::condition_variable cv;
  CameraHealth health;
  std::string lost_reason;
  std::vector<std::unique_ptr<Camera>> closing;  ///< taken out of service, closed by the watch thread
  std::uint64_t incomplete_closed = 0;
  int consecutive = 0;
  int attempts = 0;
  Clock::time_point last_activity, next_attempt, lost_since;
  milliseconds backoff{0};
  bool stopping = false;
  std::thread thread;
};

WatchedCamera::WatchedCamera(std::string device, CameraOpener open, std::unique_ptr<Camera> first, CameraWatchOptions options)
    : impl_(std::make_unique<Impl>(std::move(device), std::move(open), std::move(first), options)) {}
WatchedCamera::~WatchedCamera() = default;

std::string WatchedCamera::device() const { return impl_->name; }
vision::Image WatchedCamera::grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) {
  return impl_->grab(not_before_ns, timeout);
}
bool WatchedCamera::has_exposure() const {
  std::lock_guard cl(impl_->cam_mu);
  return impl_->has_exposure;
}
bool WatchedCamera::has_gain() const {
  std::lock_guard cl(impl_->cam_mu);
  return impl_->has_gain;
}
bool WatchedCamera::has_trigger() const {
  std::lock_guard cl(impl_->cam_mu);
  return impl_->has_trigger;
}
void WatchedCamera::set_exposure_us(double exposure_us) {
  impl_->with_camera([&](Camera& c) {
    c.set_exposure_us(exposure_us);
    impl_->exposure_us = exposure_us;
  });
}
void WatchedCamera::set_gain_db(double gain_db) {
  impl_->with_camera([&](Camera& c) {
    c.set_gain_db(gain_db);
    impl_->gain_db = gain_db;
  });
}
void WatchedCamera::set_trigger(TriggerMode mode) {
  impl_->with_camera([&](Camera& c) {
    c.set_trigger(mode);
    impl_->trigger = mode;
  });
}
std::uint64_t WatchedCamera::incomplete_frames() const {
  std::lock_guard cl(impl_->cam_mu);
  std::lock_guard sl(impl_->st_mu);
  return impl_->incomplete_closed + (impl_->cam ? impl_->cam->incomplete_frames() : 0);
}
void WatchedCamera::check() {
  std::lock_guard cl(impl_->cam_mu);
  if (!impl_->cam) throw CameraError(impl_->unavailable());
  if (auto failure = impl_->check_locked()) throw CameraError(*failure);
}
CameraHealth WatchedCamera::health() const {
  std::lock_guard sl(impl_->st_mu);
  return impl_->health;
}

}  // namespace handeye::camera
