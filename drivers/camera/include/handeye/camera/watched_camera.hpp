// A camera watched like the robot link: it has a state (ok, stalled, lost, reopening) and a reason,
// and a camera that stops working is closed and opened again, with backoff, until it is back.
//
// WatchedCamera wraps the camera an opener makes (the daemon's opener opens the configured camera,
// applies its settings and proves a first frame). The rules:
//   - a grab that succeeds makes it kOk;
//   - a grab that fails makes it kStalled with the error as the reason, and the camera is checked
//     at once (Camera::check: GigE reads its control channel);
//   - a lost control channel (CameraLostError), or failures_before_reopen failures in a row
//     (grabs and checks), make it kLost: the camera is closed and a watch thread opens it again
//     after reopen_backoff_initial, doubling up to reopen_backoff_max between attempts, each
//     attempt logged; it is kReopening during an attempt and kOk once one succeeds (the exposure,
//     gain and trigger set on the WatchedCamera are applied again);
//   - while no grab has run for check_period, the thread checks the camera (so that a camera lost
//     while idle shows in the status, and is reopened, before the next calibration needs it).
// A grab while the camera is lost or being reopened fails at once, naming the camera, the reason
// and the next attempt. A failed camera is closed on the watch thread, never on the grab that
// found it gone (closing a dead GigE camera waits for its control timeouts).
// Thread-safe: grabs, settings and checks are serialised; health() never waits for the camera.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include "handeye/camera/camera.hpp"

namespace handeye::camera {

struct CameraWatchOptions {
  std::chrono::milliseconds check_period{1000};           ///< idle check interval
  std::chrono::milliseconds reopen_backoff_initial{500};  ///< first reopen attempt after the loss
  std::chrono::milliseconds reopen_backoff_max{8000};     ///< longest wait between attempts
  int failures_before_reopen = 2;                         ///< consecutive failures that close the camera
};

/// Opens the camera (throws CameraError when it cannot).
using CameraOpener = std::function<std::unique_ptr<Camera>()>;

class WatchedCamera final : public Camera {
 public:
  /// `device` names the camera while it is closed ("gige:127.0.0.1"); `first` is the camera already
  /// opened (null: the watch thread opens it, and it starts kLost). Throws std::invalid_argument on
  /// options out of range (every period and the backoff positive, failures_before_reopen >= 1).
  WatchedCamera(std::string device, CameraOpener open, std::unique_ptr<Camera> first, CameraWatchOptions options = {});
  ~WatchedCamera() override;
  WatchedCamera(const WatchedCamera&) = delete;
  WatchedCamera& operator=(const WatchedCamera&) = delete;

  [[nodiscard]] std::string device() const override;
  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) override;
  [[nodiscard]] bool has_exposure() const override;
  [[nodiscard]] bool has_gain() const override;
  [[nodiscard]] bool has_trigger() const override;
  void set_exposure_us(double exposure_us) override;
  void set_gain_db(double gain_db) override;
  void set_trigger(TriggerMode mode) override;
  /// Summed over every camera opened so far.
  [[nodiscard]] std::uint64_t incomplete_frames() const override;
  void check() override;
  [[nodiscard]] CameraHealth health() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::camera
