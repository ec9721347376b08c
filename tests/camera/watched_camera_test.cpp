// The camera watch (issue 12, class 6: a lost camera stayed lost, silently) on a scripted camera:
// a failed grab stalls it, repeated failures or a lost control channel close it, it is reopened with
// backoff and its settings applied again, an idle camera is checked, and a grab while it is lost
// fails at once with the reason. Timing is asserted only from below (a loaded machine can only make
// things later), never as a deadline that load could break.
#include "handeye/camera/watched_camera.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

namespace hc = handeye::camera;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

namespace {

// What the scripted cameras do; shared by every camera the opener makes.
struct Script {
  std::atomic<bool> grab_fails{false};
  std::atomic<bool> check_fails{false};
  std::atomic<bool> check_lost{false};  // the control channel is gone
  std::atomic<bool> open_fails{false};
  std::atomic<int> grabs{0}, checks{0}, opened{0}, closed{0};
  std::mutex mu;
  std::vector<Clock::time_point> open_attempts;
  std::vector<double> exposures;  // set_exposure_us calls, on any camera
};

class ScriptedCamera final : public hc::Camera {
 public:
  ScriptedCamera(Script& s, int id) : s_(s), id_(id) {}
  ~ScriptedCamera() override { ++s_.closed; }
  [[nodiscard]] std::string device() const override { return "scripted:" + std::to_string(id_); }
  handeye::vision::Image grab(std::int64_t, std::chrono::milliseconds) override {
    ++s_.grabs;
    if (s_.grab_fails) throw hc::CameraError(device() + ": no frame within 10 ms");
    handeye::vision::Image img = handeye::vision::make_mono_image(16, 16);
    img.pixels[0] = static_cast<std::uint8_t>(id_);
    return img;
  }
  [[nodiscard]] bool has_exposure() const override { return true; }
  void set_exposure_us(double us) override {
    std::lock_guard lk(s_.mu);
    s_.exposures.push_back(us);
  }
  void check() override {
    ++s_.checks;
    if (s_.check_lost) throw hc::CameraLostError(device() + ": control channel lost");
    if (s_.check_fails) throw hc::CameraError(device() + ": no answer on the control channel");
  }

 private:
  Script& s_;
  int id_;
};

hc::CameraOpener opener_for(Script& s) {
  return [&s]() -> std::unique_ptr<hc::Camera> {
    {
      std::lock_guard lk(s.mu);
      s.open_attempts.push_back(Clock::now());
    }
    if (s.open_fails) throw hc::CameraError("scripted: cannot open the camera: no answer");
    return std::make_unique<ScriptedCamera>(s, ++s.opened);
  };
}

bool eventually(const std::function<bool()>& pred, std::chrono::milliseconds bound = 10s) {
  const auto end = Clock::now() + bound;
  while (Clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(2ms);
  }
  return pred();
}

std::string grab_error(hc::Camera& c) {
  try {
    (void)c.grab(0, 10ms);
  } catch (const hc::CameraError& e) {
    return e.what();
  }
  return "";
}

hc::CameraWatchOptions fast() {
  hc::CameraWatchOptions o;
  o.check_period = 50ms;
  o.reopen_backoff_initial = 40ms;
  o.reopen_backoff_max = 160ms;
  o.failures_before_reopen = 2;
  return o;
}

}  // namespace

TEST(WatchedCamera, AFailedGrabStallsItAndTheNextFrameClearsIt) {
  Script s;
  hc::WatchedCamera cam("scripted", opener_for(s), std::make_unique<ScriptedCamera>(s, 0), fast());
  EXPECT_EQ(cam.health().state, hc::CameraState::kOk);
  EXPECT_EQ(grab_error(cam), "");
  s.grab_fails = true;
  const std::string e = grab_error(cam);
  EXPECT_NE(e.find("no frame within 10 ms"), std::string::npos) << e;
  hc::CameraHealth h = cam.health();
  EXPECT_EQ(h.state, hc::CameraState::kStalled);
  EXPECT_NE(h.reason.find("no frame within 10 ms"), std::string::npos) << h.reason;
  EXPECT_EQ(h.failed_grabs, 1u);
  EXPECT_GE(s.checks.load(), 1) << "a failed grab is followed by a check of the camera";
  s.grab_fails = false;
  EXPECT_EQ(grab_error(cam), "");
  h = cam.health();
  EXPECT_EQ(h.state, hc::CameraState::kOk);
  EXPECT_TRUE(h.reason.empty());
  EXPECT_EQ(s.opened.load(), 0) << "one stalled grab does not reopen the camera";
}

TEST(WatchedCamera, RepeatedFailuresCloseItAndItIsReopenedWithBackoffAndItsSettings) {
  Script s;
  hc::WatchedCamera cam("scripted", opener_for(s), std::make_unique<ScriptedCamera>(s, 0), fast());
  cam.set_exposure_us(2500.0);
  s.grab_fails = true;
  s.check_fails = true;  // the grab and the check after it: two failures in a row
  s.open_fails = true;
  (void)grab_error(cam);
  hc::CameraHealth h = cam.health();
  ASSERT_TRUE(h.state == hc::CameraState::kLost || h.state == hc::CameraState::kReopening) << hc::to_string(h.state);
  EXPECT_TRUE(eventually([&] { return s.closed.load() == 1; })) << "the failed camera was not closed";
  // While it is lost a grab fails at once, naming the camera, the state and the reason.
  const std::string e = grab_error(cam);
  EXPECT_NE(e.find("scripted: camera "), std::string::npos) << e;
  EXPECT_NE(e.find("no answer on the control channel"), std::string::npos) << e;
  EXPECT_EQ(s.grabs.load(), 1) << "a lost camera was asked for a frame";
  // Attempts back off: 40, 80, 160, 160 ms apart at least.
  ASSERT_TRUE(eventually([&] {
    std::lock_guard lk(s.mu);
    return s.open_attempts.size() >= 4;
  }));
  {
    std::lock_guard lk(s.mu);
    const std::vector<std::chrono::milliseconds> least = {80ms, 160ms, 160ms};
    for (std::size_t i = 1; i < 4; ++i) {
      EXPECT_GE(s.open_attempts[i] - s.open_attempts[i - 1], least[i - 1] - 2ms) << "attempt " << i + 1 << " came too soon";
    }
  }
  h = cam.health();
  EXPECT_NE(h.reason.find("reopening failed (attempt"), std::string::npos) << h.reason;
  EXPECT_NE(h.reason.find("cannot open the camera"), std::string::npos) << h.reason;
  // The camera comes back: reopened, the exposure applied again, frames again.
  s.grab_fails = false;
  s.check_fails = false;
  s.open_fails = false;
  ASSERT_TRUE(eventually([&] { return cam.health().state == hc::CameraState::kOk; }));
  EXPECT_EQ(cam.health().reopens, 1u);
  EXPECT_EQ(grab_error(cam), "");
  std::lock_guard lk(s.mu);
  ASSERT_EQ(s.exposures.size(), 2u);
  EXPECT_DOUBLE_EQ(s.exposures[1], 2500.0);
}

TEST(WatchedCamera, ALostControlChannelClosesItAtOnce) {
  Script s;
  hc::WatchedCamera cam("scripted", opener_for(s), std::make_unique<ScriptedCamera>(s, 0), fast());
  s.grab_fails = true;
  s.check_lost = true;
  (void)grab_error(cam);
  const hc::CameraHealth h = cam.health();
  EXPECT_TRUE(h.state == hc::CameraState::kLost || h.state == hc::CameraState::kReopening) << hc::to_string(h.state);
  EXPECT_NE(h.reason.find("control channel lost"), std::string::npos) << h.reason;
  s.grab_fails = false;
  s.check_lost = false;
  ASSERT_TRUE(eventually([&] { return cam.health().state == hc::CameraState::kOk && cam.health().reopens == 1; }));
  EXPECT_EQ(grab_error(cam), "");
}

TEST(WatchedCamera, AnIdleCameraIsCheckedAndALossShowsWithoutAGrab) {
  Script s;
  hc::WatchedCamera cam("scripted", opener_for(s), std::make_unique<ScriptedCamera>(s, 0), fast());
  ASSERT_TRUE(eventually([&] { return s.checks.load() >= 2; })) << "an idle camera is never checked";
  EXPECT_EQ(cam.health().state, hc::CameraState::kOk);
  s.check_fails = true;
  s.open_fails = true;
  // First failure: stalled; the second in a row: lost. No grab involved.
  ASSERT_TRUE(eventually([&] { return cam.health().state == hc::CameraState::kLost; }));
  EXPECT_EQ(s.grabs.load(), 0);
  EXPECT_EQ(cam.health().failed_grabs, 0u);
  s.check_fails = false;
  s.open_fails = false;
  ASSERT_TRUE(eventually([&] { return cam.health().state == hc::CameraState::kOk; }));
  EXPECT_EQ(grab_error(cam), "");
}

TEST(WatchedCamera, ACameraNotOpenedAtStartIsOpenedByTheWatch) {
  Script s;
  hc::WatchedCamera cam("scripted", opener_for(s), nullptr, fast());
  ASSERT_TRUE(eventually([&] { return cam.health().state == hc::CameraState::kOk; }));
  EXPECT_EQ(s.opened.load(), 1);
  EXPECT_EQ(grab_error(cam), "");
  EXPECT_THROW(hc::WatchedCamera("x", opener_for(s), nullptr, hc::CameraWatchOptions{0ms, 10ms, 20ms, 2}), std::invalid_argument);
  EXPECT_THROW(hc::WatchedCamera("x", opener_for(s), nullptr, hc::CameraWatchOptions{10ms, 10ms, 20ms, 0}), std::invalid_argument);
}
