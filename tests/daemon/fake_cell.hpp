// A robot (fake_robot.hpp) and a camera that answer at once and never block, and a configuration
// for them: the service's unit tests and its request fuzzer (fuzz/fuzz_request.cpp) drive
// Service::handle with these instead of a controller and a GigE camera.
#pragma once

#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "fake_robot.hpp"
#include "handeye/camera/camera.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/service/config.hpp"

namespace handeye::fake {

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
