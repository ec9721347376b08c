// A robot and a camera that answer at once and never block, and a configuration for them: the
// service's unit tests and its request fuzzer (fuzz/fuzz_request.cpp) drive Service::handle with
// these instead of a controller and a GigE camera.
#pragma once

#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "handeye/camera/camera.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/robot/robot.hpp"
#include "handeye/service/config.hpp"

namespace handeye::fake {

/// Reports a fixed pose (the last target), completes every stop at once, and records the moves
/// and stops it was given. Moves complete at once, or, with hold_moves(true), only when a stop
/// comes (kAborted) or release() is called: a move in flight that a test can watch being stopped.
class Robot final : public robot::Robot {
 public:
  void start() override {}
  void shutdown() override {}
  [[nodiscard]] robot::LinkStatus status() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return {held_ ? robot::LinkState::kMoving : robot::LinkState::kReady, "", 0, 0};
  }
  [[nodiscard]] robot::SpeedResolution speed_resolution() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return resolution_;
  }
  /// The speed step the fake link states (default: continuous).
  void set_speed_resolution(robot::SpeedResolution r) {
    std::lock_guard<std::mutex> lock(mutex_);
    resolution_ = std::move(r);
  }
  void async_read_pose(robot::PoseCallback done) override {
    robot::FlangeSample s;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      s.base_T_flange = pose_;
      s.sequence = ++sequence_;
    }
    s.heartbeat = s.sequence;
    s.stamp = robot::Clock::now();
    done({s, {}});
  }
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      moves_.push_back(request.base_T_flange);
      commands_.push_back("move");
      if (hold_) {
        held_ = std::move(done);
        target_ = request.base_T_flange;
        return;
      }
      pose_ = request.base_T_flange;
    }
    done({});
  }
  void async_stop(robot::StopCallback done) override {
    robot::MoveCallback held;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++stops_;
      commands_.push_back("stop");
      held = std::move(held_);
      held_ = nullptr;
    }
    if (held) held({{robot::ErrorCode::kAborted, "stopped on request", 0}, std::chrono::milliseconds(0)});
    done(robot::Error::none());
  }
  void hold_moves(bool hold) {
    std::lock_guard<std::mutex> lock(mutex_);
    hold_ = hold;
  }
  /// Completes the move held, at its target; false if none is held.
  bool release() {
    robot::MoveCallback held;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      held = std::move(held_);
      held_ = nullptr;
      if (held) pose_ = target_;
    }
    if (held) held({});
    return static_cast<bool>(held);
  }
  [[nodiscard]] bool moving() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return static_cast<bool>(held_);
  }
  [[nodiscard]] std::size_t moves() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return moves_.size();
  }
  [[nodiscard]] int stops() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stops_;
  }
  /// "move" and "stop" in the order received.
  [[nodiscard]] std::vector<std::string> commands() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return commands_;
  }

 private:
  mutable std::mutex mutex_;
  core::Pose pose_ = core::make_pose(Eigen::Matrix3d::Identity(), {0.4, 0.0, 0.3});
  core::Pose target_ = core::Pose::Identity();
  std::uint64_t sequence_ = 0;
  std::vector<core::Pose> moves_;
  std::vector<std::string> commands_;
  int stops_ = 0;
  robot::SpeedResolution resolution_;
  bool hold_ = false;
  robot::MoveCallback held_;
};

/// Hands over a grey frame at once (no mask in it); reports the health it is given.
class Camera final : public camera::Camera {
 public:
  Camera(int width, int height) : width_(width), height_(height) {}
  [[nodiscard]] std::string device() const override { return "fake"; }
  [[nodiscard]] camera::CameraHealth health() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return health_;
  }
  void set_health(camera::CameraHealth h) {
    std::lock_guard<std::mutex> lock(mutex_);
    health_ = std::move(h);
  }
  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds) override {
    vision::Image img;
    img.width = width_;
    img.height = height_;
    img.pixels.assign(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_), 128);
    img.timestamp_ns = std::max(camera::system_now_ns(), not_before_ns);
    return img;
  }

 private:
  int width_, height_;
  mutable std::mutex mutex_;
  camera::CameraHealth health_;
};

/// A detector that never finds the mask.
inline procedure::Detector no_mask_detector() {
  return [](const vision::Image&, const vision::MaskSpec&, std::string& reason) {
    reason = "fake detector: no mask";
    return std::optional<std::vector<core::PointObservation>>();
  };
}

/// A small valid configuration whose state lives in `state_dir`, with TCP on and `token` set
/// (as load_token would from a file); nothing waits (settle_ms = 0).
inline service::Config config(const std::filesystem::path& state_dir, const std::string& token) {
  const std::string text = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n"
                           "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n"
                           "[procedure]\nsettle_ms = 0\nmove_timeout_ms = 1000\nmin_views = 3\nviews = 3\n"
                           "[limits]\nworkspace_min_m = [-1, -1, 0]\nworkspace_max_m = [1, 1, 1]\n"
                           "[storage]\nstate_dir = \"" + state_dir.string() + "\"\n"
                           "[control]\nsocket = \"control.sock\"\ntcp_port = 1\ntoken_file = \"unused\"\n";
  service::Config c = service::parse_config(text, state_dir / "handeyed.toml");
  c.control.token = token;
  return c;
}

}  // namespace handeye::fake
