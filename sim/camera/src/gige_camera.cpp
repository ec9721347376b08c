#include "handeye/sim/gige_camera.hpp"

#include <arv.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace handeye::sim {

namespace {
/// The GigE Vision bootstrap register for the serial number is 16 bytes, NUL included.
constexpr std::size_t kSerialNumberSize = 16;
/// GigE Vision bootstrap register SCPS0 (stream channel 0 packet size): size in the low 16 bits.
constexpr guint32 kStreamChannel0PacketSize = 0x0d04;
/// Longer exposures are served after this long: the camera's thread also answers control packets.
constexpr guint32 kMaxModelledExposureUs = 1'000'000;
}  // namespace

struct SimGigECamera::Impl {
  std::string address;
  std::string serial;
  int lock_fd = -1;
  int width = 0;
  int height = 0;
  mutable std::mutex gv_mutex;  ///< the fake camera's lifetime (go_offline, come_back)
  ArvGvFakeCamera* gv = nullptr;
  std::mutex mutex;
  vision::Image frame;
  FrameSource source;
  std::atomic<std::uint64_t> served{0};
  std::atomic<double> packet_loss{0.0};

  // Aravis's fill-pattern hook: copies the current frame into the buffer. arv_buffer_get_data
  // reports size 0 here (see docs/NOTES), so the size comes from the buffer's image geometry.
  // The exposure starts when the hook is called (the trigger, or the free-running frame clock);
  // the hook returns, and the first packet leaves, no sooner than the ExposureTime register says,
  // as a sensor integrates before it reads out (Aravis's own fake camera sends at once).
  static void fill(ArvBuffer* buffer, void* user, guint32 exposure_us, guint32 /*gain*/,
                   ArvPixelFormat format) {
    const auto exposed_until = std::chrono::steady_clock::now() +
                               std::chrono::microseconds(std::min<guint32>(exposure_us, kMaxModelledExposureUs));
    auto* self = static_cast<Impl*>(user);
    if (format != ARV_PIXEL_FORMAT_MONO_8) return;
    const int w = arv_buffer_get_image_width(buffer);
    const int h = arv_buffer_get_image_height(buffer);
    std::size_t size = 0;
    auto* data = static_cast<std::uint8_t*>(const_cast<void*>(arv_buffer_get_data(buffer, &size)));
    if (data == nullptr || w <= 0 || h <= 0) return;
    vision::Image produced;
    FrameSource source;
    {
      std::lock_guard<std::mutex> lock(self->mutex);
      source = self->source;
    }
    if (source) {
      try {
        produced = vision::to_mono(source());
      } catch (...) {
        produced = {};
      }
    }
    std::lock_guard<std::mutex> lock(self->mutex);
    const vision::Image& f = produced.empty() ? self->frame : produced;
    const int cw = std::min(w, f.width);
    const int ch = std::min(h, f.height);
    for (int v = 0; v < h; ++v) {
      std::uint8_t* row = data + static_cast<std::size_t>(v) * static_cast<std::size_t>(w);
      if (v < ch) {
        std::memcpy(
            row, f.pixels.data() + static_cast<std::size_t>(v) * static_cast<std::size_t>(f.width),
            static_cast<std::size_t>(cw));
        if (cw < w) std::memset(row + cw, 0, static_cast<std::size_t>(w - cw));
      } else {
        std::memset(row, 0, static_cast<std::size_t>(w));
      }
    }
    self->served.fetch_add(1);
    std::this_thread::sleep_until(exposed_until);
  }

  // Starts a fake camera on the address (gv_mutex held): a fresh device, no controller.
  void start_fake() {
    gv = arv_gv_fake_camera_new(address.c_str(), serial.c_str());
    if (gv == nullptr || arv_gv_fake_camera_is_running(gv) == 0) {
      if (gv != nullptr) g_object_unref(gv);
      gv = nullptr;
      throw std::runtime_error("sim camera " + address + ": the fake GigE Vision camera did not " +
                               "start (is another one serving " + address + "?)");
    }
    ArvFakeCamera* fake = arv_gv_fake_camera_get_fake_camera(gv);
    arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_WIDTH, static_cast<guint32>(width));
    arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_HEIGHT, static_cast<guint32>(height));
    arv_fake_camera_set_fill_pattern(fake, &Impl::fill, this);
    // In trigger mode the fake camera looks for a trigger at this rate (default 25 Hz: up to 40 ms
    // from a software trigger to the exposure; a real camera starts within microseconds). Its
    // thread polls its sockets until the next look, which costs CPU for as long as a daemon holds
    // the camera: measured with a connected, idle handeyed, 12 % of a core at 200 Hz, 3.6 % at
    // 50 Hz (at 1 kHz it took 60 %). 50 Hz: at most 20 ms to the exposure, a few tenths of a
    // second over a calibration; every system test runs one of these cameras.
    arv_fake_camera_set_trigger_frequency(fake, 50.0);
    g_object_set(G_OBJECT(gv), "gvsp-lost-ratio", packet_loss.load(), nullptr);
  }

  // Stops it (gv_mutex held): its sockets close, its threads end.
  void stop_fake() {
    if (gv == nullptr) return;
    ArvFakeCamera* fake = arv_gv_fake_camera_get_fake_camera(gv);
    if (fake != nullptr) arv_fake_camera_set_fill_pattern(fake, nullptr, nullptr);
    g_object_unref(gv);
    gv = nullptr;
  }
};

SimGigECamera::SimGigECamera(int width_px, int height_px, const std::string& serial,
                             const std::string& address)
    : impl_(std::make_unique<Impl>()) {
  if (width_px < 16 || height_px < 16 || width_px > ARV_FAKE_CAMERA_SENSOR_WIDTH ||
      height_px > ARV_FAKE_CAMERA_SENSOR_HEIGHT) {
    throw std::invalid_argument("sim camera " + address + ": size " + std::to_string(width_px) +
                                " x " + std::to_string(height_px) + " outside 16..2048");
  }
  if (serial.empty() || serial.size() >= kSerialNumberSize) {
    throw std::invalid_argument("sim camera " + address + ": serial '" + serial +
                                "' must have 1 to " + std::to_string(kSerialNumberSize - 1) +
                                " characters");
  }
  impl_->address = address;
  impl_->serial = serial;
  impl_->width = width_px;
  impl_->height = height_px;
  impl_->frame = vision::make_mono_image(width_px, height_px);
  // Aravis binds the GVCP port with address reuse, so a second fake camera on the same address
  // would start and share the port silently. A lock file per address makes that an error.
  // Per network namespace: a test in a namespace of its own has a loopback of its own.
  struct stat ns {};
  const std::string net = ::stat("/proc/self/ns/net", &ns) == 0 ? "net" + std::to_string(ns.st_ino) + "-" : std::string();
  const std::filesystem::path lock =
      std::filesystem::temp_directory_path() / ("handeye-sim-gige-" + net + address + ".lock");
  impl_->lock_fd = ::open(lock.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
  if (impl_->lock_fd < 0 || ::flock(impl_->lock_fd, LOCK_EX | LOCK_NB) != 0) {
    if (impl_->lock_fd >= 0) ::close(impl_->lock_fd);
    throw std::runtime_error("sim camera " + address + ": another simulated camera serves " +
                             address + " (lock " + lock.string() + " is held)");
  }
  try {
    std::lock_guard<std::mutex> guard(impl_->gv_mutex);
    impl_->start_fake();
  } catch (...) {
    ::close(impl_->lock_fd);
    throw;
  }
}

SimGigECamera::~SimGigECamera() {
  if (impl_) {
    std::lock_guard<std::mutex> lock(impl_->gv_mutex);
    impl_->stop_fake();  // stops the camera's threads
  }
  if (impl_ && impl_->lock_fd >= 0) ::close(impl_->lock_fd);  // releases the flock
}

void SimGigECamera::go_offline() {
  std::lock_guard<std::mutex> lock(impl_->gv_mutex);
  impl_->stop_fake();
}

void SimGigECamera::come_back() {
  std::lock_guard<std::mutex> lock(impl_->gv_mutex);
  if (impl_->gv == nullptr) impl_->start_fake();
}

void SimGigECamera::restart() {
  go_offline();
  come_back();
}

bool SimGigECamera::online() const {
  std::lock_guard<std::mutex> lock(impl_->gv_mutex);
  return impl_->gv != nullptr;
}

void SimGigECamera::set_frame(const vision::Image& frame) {
  vision::Image mono = vision::to_mono(frame);
  if (mono.width != impl_->width || mono.height != impl_->height) {
    throw std::invalid_argument("sim camera " + impl_->address + ": frame " +
                                std::to_string(mono.width) + " x " + std::to_string(mono.height) +
                                " does not match the camera's " + std::to_string(impl_->width) +
                                " x " + std::to_string(impl_->height));
  }
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->frame = std::move(mono);
}

void SimGigECamera::set_frame_source(FrameSource source) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->source = std::move(source);
}

void SimGigECamera::set_packet_loss(double ratio) {
  if (!(ratio >= 0.0 && ratio <= 1.0)) {
    throw std::invalid_argument("sim camera " + impl_->address + ": packet loss " + std::to_string(ratio) +
                                " must be in [0, 1]");
  }
  // Read by the fake camera's thread per packet (a plain double on its side).
  std::lock_guard<std::mutex> lock(impl_->gv_mutex);
  impl_->packet_loss = ratio;
  if (impl_->gv != nullptr) g_object_set(G_OBJECT(impl_->gv), "gvsp-lost-ratio", ratio, nullptr);
}

double SimGigECamera::packet_loss() const { return impl_->packet_loss.load(); }

std::uint32_t SimGigECamera::stream_packet_size() const {
  guint32 value = 0;
  std::lock_guard<std::mutex> lock(impl_->gv_mutex);
  if (impl_->gv == nullptr) return 0;
  arv_fake_camera_read_register(arv_gv_fake_camera_get_fake_camera(impl_->gv), kStreamChannel0PacketSize, &value);
  return value & 0xffffu;
}

bool SimGigECamera::has_controller() const {
  return arv_fake_camera_get_control_channel_privilege(arv_gv_fake_camera_get_fake_camera(impl_->gv)) != 0;
}

void SimGigECamera::drop_controller() {
  // The camera's thread forgets the controller's address at the next control packet it handles.
  arv_fake_camera_set_control_channel_privilege(arv_gv_fake_camera_get_fake_camera(impl_->gv), 0);
}

const std::string& SimGigECamera::address() const { return impl_->address; }
int SimGigECamera::width_px() const { return impl_->width; }
int SimGigECamera::height_px() const { return impl_->height; }
std::uint64_t SimGigECamera::frames_served() const { return impl_->served.load(); }

}  // namespace handeye::sim
