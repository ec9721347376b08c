// GigE Vision through Aravis. The camera is opened by address only (arv_camera_new with a dotted
// quad): no arv_update_device_list, no arv_open_device without an address, so nothing is
// broadcast beyond the given address.
#include <arpa/inet.h>
#include <arv.h>

#include <atomic>
#include <cstring>
#include <map>
#include <string>
#include <thread>

#include "handeye/camera/camera.hpp"

namespace handeye::camera {

namespace {

/// GigE Vision bootstrap register CCP (control channel privilege) and its access bits: a client
/// that holds control reads one of them set; after the camera restarted (or dropped it when its
/// heartbeat timed out) it reads 0. A camera streams only while a client holds control.
constexpr guint64 kControlChannelPrivilege = 0x0a00;
constexpr guint32 kExclusiveAccess = 1u << 0;
constexpr guint32 kControlAccess = 1u << 1;
constexpr guint32 kPrivilegeExclusiveOrControl = kExclusiveAccess | kControlAccess;

const char* status_name(ArvBufferStatus status) {
  switch (status) {
    case ARV_BUFFER_STATUS_MISSING_PACKETS: return "missing packets";
    case ARV_BUFFER_STATUS_TIMEOUT: return "timed out";
    case ARV_BUFFER_STATUS_WRONG_PACKET_ID: return "wrong packet id";
    case ARV_BUFFER_STATUS_SIZE_MISMATCH: return "size mismatch";
    case ARV_BUFFER_STATUS_FILLING: return "still filling";
    case ARV_BUFFER_STATUS_ABORTED: return "aborted";
    case ARV_BUFFER_STATUS_CLEARED: return "cleared";
    default: return "other errors";
  }
}

/// Takes a GError and throws a CameraError naming the device and the action.
void throw_if_error(GError* error, const std::string& device, const char* what) {
  if (error == nullptr) return;
  std::string message = device + ": " + what + ": " + error->message;
  g_error_free(error);
  throw CameraError(message);
}

class GigECamera final : public Camera {
 public:
  GigECamera(const std::string& address, const GigEOptions& options)
      : address_(address), options_(options) {
    in_addr parsed{};
    if (inet_pton(AF_INET, address.c_str(), &parsed) != 1) {
      throw CameraError(device() +
                        ": not an IPv4 address (cameras are opened by address, never discovered)");
    }
    if (options.buffer_count < 1 || options.buffer_count > 64) {
      throw CameraError(device() + ": buffer_count " + std::to_string(options.buffer_count) +
                        " must be in [1, 64]");
    }
    GError* error = nullptr;
    camera_ = arv_camera_new(address.c_str(), &error);
    if (camera_ == nullptr) {
      std::string message = device() + ": cannot open the camera";
      if (error != nullptr) {
        message += std::string(": ") + error->message;
        g_error_free(error);
      }
      throw CameraError(message);
    }
    if (error != nullptr) g_clear_error(&error);
    // Anything that fails from here closes the camera again, giving its control channel back.
    try {
      ensure_control();  // first: a camera another client holds ignores our writes
      const ArvPixelFormat format = arv_camera_get_pixel_format(camera_, &error);
      throw_if_error(error, device(), "reading PixelFormat");
      if (format != ARV_PIXEL_FORMAT_MONO_8) {
        arv_camera_set_pixel_format(camera_, ARV_PIXEL_FORMAT_MONO_8, &error);
        throw_if_error(error, device(), "setting PixelFormat to Mono8 (the only format supported here)");
      }
      has_exposure_ = arv_camera_is_exposure_time_available(camera_, &error) != 0;
      if (error != nullptr) g_clear_error(&error);
      has_gain_ = arv_camera_is_gain_available(camera_, &error) != 0;
      if (error != nullptr) g_clear_error(&error);
      has_trigger_ = arv_camera_is_software_trigger_supported(camera_, &error) != 0;
      if (error != nullptr) g_clear_error(&error);
      // The camera keeps its trigger mode from its previous client: start free-running, as
      // trigger_ says (a camera left waiting for software triggers sends nothing).
      if (has_trigger_) {
        arv_camera_clear_triggers(camera_, &error);
        throw_if_error(error, device(), "clearing the triggers");
      }
      // Aravis's heartbeat thread tells when the camera no longer knows us as its controller.
      control_lost_handler_ = g_signal_connect(arv_camera_get_device(camera_), "control-lost",
                                               G_CALLBACK(&GigECamera::on_control_lost), &control_lost_);
    } catch (...) {
      release_control();
      g_object_unref(camera_);
      throw;
    }
  }

  // Gives the control channel back before returning, so that a client opening the camera next
  // gets it at once (not after the camera's heartbeat timeout, seconds later).
  ~GigECamera() override {
    stop();
    release_control();
    if (camera_ != nullptr) {
      if (control_lost_handler_ != 0) g_signal_handler_disconnect(arv_camera_get_device(camera_), control_lost_handler_);
      g_object_unref(camera_);
    }
  }

  void check() override {
    if (control_lost_.load()) throw CameraLostError(device() + ": " + kControlLost);
    ArvDevice* dev = arv_camera_get_device(camera_);
    if (ARV_IS_GV_DEVICE(dev) && arv_gv_device_is_controller(ARV_GV_DEVICE(dev)) == 0) {
      throw CameraLostError(device() + ": " + kControlLost);
    }
    GError* error = nullptr;
    guint32 privilege = 0;
    arv_device_read_register(dev, kControlChannelPrivilege, &privilege, &error);
    if (error != nullptr) {
      std::string message = device() + ": no answer on the control channel (reading CCP): " + error->message;
      g_error_free(error);
      throw CameraError(message);
    }
    if ((privilege & kPrivilegeExclusiveOrControl) == 0) throw CameraLostError(device() + ": " + kControlLost);
  }

  [[nodiscard]] std::string device() const override { return "gige:" + address_; }
  [[nodiscard]] bool has_exposure() const override { return has_exposure_; }
  [[nodiscard]] bool has_gain() const override { return has_gain_; }
  [[nodiscard]] bool has_trigger() const override { return has_trigger_; }
  [[nodiscard]] std::uint64_t incomplete_frames() const override { return incomplete_; }

  void set_exposure_us(double exposure_us) override {
    if (!has_exposure_) Camera::set_exposure_us(exposure_us);
    GError* error = nullptr;
    arv_camera_set_exposure_time(camera_, exposure_us, &error);
    throw_if_error(error, device(), "setting ExposureTime");
    exposure_us_ = exposure_us;
  }

  void set_gain_db(double gain_db) override {
    if (!has_gain_) Camera::set_gain_db(gain_db);
    GError* error = nullptr;
    arv_camera_set_gain(camera_, gain_db, &error);
    throw_if_error(error, device(), "setting Gain");
  }

  void set_trigger(TriggerMode mode) override {
    if (!has_trigger_) Camera::set_trigger(mode);
    const bool was_streaming = stream_ != nullptr;
    stop();
    GError* error = nullptr;
    if (mode == TriggerMode::kSoftware) {
      arv_camera_set_trigger(camera_, "Software", &error);
      throw_if_error(error, device(), "setting TriggerSource to Software");
    } else {
      arv_camera_clear_triggers(camera_, &error);
      throw_if_error(error, device(), "clearing the triggers");
    }
    trigger_ = mode;
    // Triggered, an armed stream carries nothing until asked, so it is armed now: the first grab
    // then costs a frame, not the stream's setup (tens of milliseconds of control round trips).
    if (was_streaming || mode == TriggerMode::kSoftware) start();
  }

  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) override {
    if (control_lost_.load()) take_control_again();
    if (stream_ == nullptr) start();
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    // Incomplete frames (lost packets: the buffer's status says which kind) are never handed
    // over; they are counted for the error, and the next frame is waited for.
    std::map<std::string, int> failed;
    int failed_total = 0;
    while (true) {
      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) {
        std::string detail;
        for (const auto& [status, n] : failed) {
          detail += (detail.empty() ? ": " : ", ") + std::to_string(n) + " " + status;
        }
        throw CameraError(device() + ": no frame exposed after the requested time within " +
                          std::to_string(timeout.count()) + " ms (" + std::to_string(failed_total) +
                          " incomplete frames" + detail + ")");
      }
      if (trigger_ == TriggerMode::kSoftware) {
        GError* error = nullptr;
        arv_camera_software_trigger(camera_, &error);
        throw_if_error(error, device(), "sending TriggerSoftware");
      }
      ArvBuffer* buffer =
          arv_stream_timeout_pop_buffer(stream_, static_cast<guint64>(left.count()));
      if (buffer == nullptr) continue;  // timed out; the loop ends at the deadline
      if (const ArvBufferStatus status = arv_buffer_get_status(buffer); status != ARV_BUFFER_STATUS_SUCCESS) {
        ++failed[status_name(status)];
        ++failed_total;
        ++incomplete_;
        arv_stream_push_buffer(stream_, buffer);
        continue;
      }
      // Exposure start estimated as the host receipt time minus the exposure time.
      const auto received_ns = static_cast<std::int64_t>(arv_buffer_get_system_timestamp(buffer));
      const std::int64_t exposed_ns = received_ns - static_cast<std::int64_t>(exposure_us_ * 1e3);
      if (exposed_ns < not_before_ns) {
        arv_stream_push_buffer(stream_, buffer);
        continue;
      }
      vision::Image image;
      try {
        image = to_image(buffer);
      } catch (...) {
        arv_stream_push_buffer(stream_, buffer);
        throw;
      }
      arv_stream_push_buffer(stream_, buffer);
      image.timestamp_ns = exposed_ns;
      return image;
    }
  }

 private:
  static constexpr const char* kControlLost =
      "control channel lost (the camera restarted, or dropped this client after its heartbeat timeout)";

  // Aravis's "control-lost" signal, from its heartbeat thread.
  static void on_control_lost(ArvDevice* /*device*/, gpointer flag) { static_cast<std::atomic<bool>*>(flag)->store(true); }

  vision::Image to_image(ArvBuffer* buffer) const {
    const int width = arv_buffer_get_image_width(buffer);
    const int height = arv_buffer_get_image_height(buffer);
    const ArvPixelFormat format = arv_buffer_get_image_pixel_format(buffer);
    if (format != ARV_PIXEL_FORMAT_MONO_8) {
      throw CameraError(device() + ": frame pixel format 0x" + std::to_string(format) +
                        " is not Mono8");
    }
    std::size_t size = 0;
    const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_image_data(buffer, &size));
    const std::size_t expected = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
    if (data == nullptr || width <= 0 || height <= 0 || size < expected) {
      throw CameraError(device() + ": frame of " + std::to_string(size) + " bytes for " +
                        std::to_string(width) + " x " + std::to_string(height) + " Mono8");
    }
    vision::Image image = vision::make_mono_image(width, height);
    std::memcpy(image.pixels.data(), data, expected);
    return image;
  }

  void start() {
    GError* error = nullptr;
    if (has_exposure_) {
      exposure_us_ = arv_camera_get_exposure_time(camera_, &error);
      if (error != nullptr) {
        g_clear_error(&error);
        exposure_us_ = 0.0;
      }
    }
    ensure_control();
    stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, &error);
    if (stream_ == nullptr) {
      throw_if_error(error, device(), "creating the stream");
      throw CameraError(device() + ": creating the stream failed");
    }
    const guint payload = arv_camera_get_payload(camera_, &error);
    throw_if_error(error, device(), "reading PayloadSize");
    for (int i = 0; i < options_.buffer_count; ++i) {
      arv_stream_push_buffer(stream_, arv_buffer_new(payload, nullptr));
    }
    arv_camera_start_acquisition(camera_, &error);
    throw_if_error(error, device(), "starting the acquisition");
  }

  // ---- the control channel (delimited: open, stream start, close) ----
  [[nodiscard]] ArvGvDevice* gv_device() const {
    return arv_camera_is_gv_device(camera_) != 0 ? ARV_GV_DEVICE(arv_camera_get_device(camera_)) : nullptr;
  }

  // Holds control of the camera on return, or throws naming the camera: at open, and before each
  // stream starts, since a camera that missed this client's heartbeat (a loaded host, a pulled
  // cable) has let it go and streams to nobody until control is taken again.
  void ensure_control() {
    ArvGvDevice* gv = gv_device();
    if (gv == nullptr) return;
    const std::string held_elsewhere = device() + ": cannot take control of the camera: another client holds its " +
                                       "control channel (until that client closes the camera or misses its heartbeat)";
    GError* error = nullptr;
    guint32 privilege = 0;
    const bool read = arv_device_read_register(ARV_DEVICE(gv), kControlChannelPrivilege, &privilege, &error) != 0;
    if (error != nullptr) g_clear_error(&error);
    const bool held = read && (privilege & (kControlAccess | kExclusiveAccess)) != 0;
    const bool ours = arv_gv_device_is_controller(gv) != 0;
    if (held && ours) return;
    if (held) throw CameraError(held_elsewhere);  // taking it would be refused (or unanswered)
    if (arv_gv_device_take_control(gv, &error) == 0) {
      std::string message = held_elsewhere;
      if (error != nullptr) {
        message += std::string(": ") + error->message;
        g_error_free(error);
      }
      throw CameraError(message);
    }
  }

  // After Aravis said the camera let us go: the stream is restarted under control taken again, or
  // CameraLostError says why not (a restarted camera another client took, a camera gone).
  void take_control_again() {
    stop();
    try {
      ensure_control();
    } catch (const CameraError& e) {
      throw CameraLostError(device() + ": " + kControlLost + "; not taken again: " + e.what());
    }
    control_lost_.store(false);
  }

  void release_control() noexcept {
    ArvGvDevice* gv = camera_ != nullptr ? gv_device() : nullptr;
    if (gv == nullptr || arv_gv_device_is_controller(gv) == 0) return;
    GError* error = nullptr;
    (void)arv_gv_device_leave_control(gv, &error);  // unanswered: the camera times us out itself
    if (error != nullptr) g_clear_error(&error);
  }

  void stop() noexcept {
    if (stream_ == nullptr) return;
    GError* error = nullptr;
    arv_camera_stop_acquisition(camera_, &error);
    if (error != nullptr) g_clear_error(&error);
    g_object_unref(stream_);
    stream_ = nullptr;
  }

  std::string address_;
  GigEOptions options_;
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  bool has_exposure_ = false;
  bool has_gain_ = false;
  bool has_trigger_ = false;
  double exposure_us_ = 0.0;
  std::uint64_t incomplete_ = 0;
  TriggerMode trigger_ = TriggerMode::kFreeRun;
  std::atomic<bool> control_lost_{false};
  gulong control_lost_handler_ = 0;
};

}  // namespace

std::unique_ptr<Camera> open_gige_camera(const std::string& ipv4_address,
                                         const GigEOptions& options) {
  return std::make_unique<GigECamera>(ipv4_address, options);
}

}  // namespace handeye::camera
