// A camera that delivers 8-bit frames with their exposure time, behind one small interface.
//
// Three back-ends: a directory of images replayed in order (open_file_camera), a GigE Vision
// camera through Aravis opened by its address (open_gige_camera; never by network discovery), and
// a V4L2 device with memory-mapped streaming (open_v4l2_camera). Errors are CameraError; the
// message always starts with the device ("files:DIR", "gige:ADDRESS", "v4l2:PATH") and says what
// failed. watched_camera.hpp watches any of them (state, reason, reopening with backoff).
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "handeye/vision/image.hpp"

namespace handeye::camera {

class CameraError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The camera is gone for this connection and must be opened again: its control channel is lost
/// (the camera restarted, or dropped us after its heartbeat timeout). Waiting will not bring it back.
class CameraLostError : public CameraError {
 public:
  using CameraError::CameraError;
};

/// How a camera stands, as handeyed's status reports it (see WatchedCamera).
enum class CameraState {
  kOk,         ///< frames arrive; the last grab or check succeeded
  kStalled,    ///< the last grab or check failed; the camera is still open and tried again
  kLost,       ///< closed after repeated failures or a lost control channel; it is reopened with backoff
  kReopening,  ///< being opened again right now
};
std::string_view to_string(CameraState state);

struct CameraHealth {
  CameraState state = CameraState::kOk;
  std::string reason;              ///< the last failure; empty while kOk
  std::uint64_t reopens = 0;       ///< times the camera was opened again successfully
  std::uint64_t failed_grabs = 0;  ///< grabs that failed since start
};

enum class TriggerMode { kFreeRun, kSoftware };

/// Nanoseconds since the Unix epoch on the system clock (the clock frame timestamps use).
std::int64_t system_now_ns();

class Camera {
 public:
  virtual ~Camera() = default;
  Camera() = default;
  Camera(const Camera&) = delete;
  Camera& operator=(const Camera&) = delete;

  /// The device as errors name it, e.g. "gige:127.0.0.1".
  [[nodiscard]] virtual std::string device() const = 0;

  /// Returns the first frame whose exposure started at or after not_before_ns (system clock,
  /// ns since the Unix epoch; Image::timestamp_ns holds that start), waiting at most `timeout`.
  /// In software-trigger mode the camera is triggered as needed. Throws CameraError on timeout or
  /// failure.
  virtual vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) = 0;

  /// Controls where the camera has them; the set_* throw CameraError where it has not.
  /// set_trigger(kSoftware) may arm the acquisition at once (GigE does: nothing flows until a
  /// grab triggers), so that the first grab costs a frame rather than the stream's setup.
  [[nodiscard]] virtual bool has_exposure() const { return false; }
  [[nodiscard]] virtual bool has_gain() const { return false; }
  [[nodiscard]] virtual bool has_trigger() const { return false; }
  virtual void set_exposure_us(double exposure_us);
  virtual void set_gain_db(double gain_db);
  virtual void set_trigger(TriggerMode mode);

  /// Frames that arrived incomplete (lost packets) and were discarded by grab, since the camera
  /// was opened. 0 for cameras that cannot lose part of a frame.
  [[nodiscard]] virtual std::uint64_t incomplete_frames() const { return 0; }

  /// Checks, without taking a frame, that the camera still answers (GigE: the control channel is
  /// held and answers a register read, bounded by Aravis's GVCP timeout and retries). Throws
  /// CameraLostError when the camera must be opened again, CameraError for any other failure.
  /// Cameras with nothing to check (files) do nothing.
  virtual void check() {}
  /// How the camera stands. A camera that nothing watches reports kOk; WatchedCamera tracks it.
  [[nodiscard]] virtual CameraHealth health() const { return {}; }
};

// ---- files -------------------------------------------------------------------------------------

struct FileCameraOptions {
  /// Start again at the first image after the last (otherwise grab throws "no more images").
  bool loop = false;
};

/// Replays the images of a directory (png, jpg, jpeg, bmp, tif, tiff, pgm, ppm) in natural name
/// order ("2.png" before "10.png"). Throws CameraError if the directory is missing or has none.
std::unique_ptr<Camera> open_file_camera(const std::filesystem::path& directory,
                                         const FileCameraOptions& options = {});

/// The natural-order sort used by the file camera (digit runs compare as numbers).
bool natural_less(const std::string& a, const std::string& b);

// ---- GigE Vision (Aravis) ----------------------------------------------------------------------

struct GigEOptions {
  /// Stream buffers queued to the driver.
  int buffer_count = 4;
};

/// Opens the GigE Vision camera at an IPv4 address (e.g. "127.0.0.1"). Only a dotted-quad address
/// is accepted: a camera is never looked for by broadcast discovery. Mono8 frames only.
std::unique_ptr<Camera> open_gige_camera(const std::string& ipv4_address,
                                         const GigEOptions& options = {});

// ---- V4L2 --------------------------------------------------------------------------------------

/// A V4L2 pixel format code (fourcc) from its four characters.
constexpr std::uint32_t fourcc(char a, char b, char c, char d) {
  return static_cast<std::uint32_t>(static_cast<unsigned char>(a)) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(b)) << 8) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(c)) << 16) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(d)) << 24);
}

/// The format to stream among those a device offers, in order of preference: GREY (8-bit mono),
/// YUYV, UYVY (their luma is taken), then nothing (compressed and colour-only formats are not
/// supported). nullopt when none fits.
std::optional<std::uint32_t> choose_v4l2_format(const std::vector<std::uint32_t>& offered);

/// The four characters of a fourcc, for messages.
std::string fourcc_name(std::uint32_t code);

struct V4l2Options {
  int width_px = 0;  ///< 0 = the device's current size
  int height_px = 0;
  int buffer_count = 4;
};

/// Opens a V4L2 capture device (e.g. "/dev/video0") for memory-mapped streaming.
std::unique_ptr<Camera> open_v4l2_camera(const std::string& device_path,
                                         const V4l2Options& options = {});

}  // namespace handeye::camera
