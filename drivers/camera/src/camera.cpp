#include "handeye/camera/camera.hpp"

#include <algorithm>
#include <cctype>
#include <thread>

namespace handeye::camera {

std::int64_t system_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string_view to_string(CameraState state) {
  switch (state) {
    case CameraState::kOk: return "ok";
    case CameraState::kStalled: return "stalled";
    case CameraState::kLost: return "lost";
    case CameraState::kReopening: return "reopening";
  }
  return "unknown";
}

void Camera::set_exposure_us(double) {
  throw CameraError(device() + ": exposure control not supported");
}
void Camera::set_gain_db(double) { throw CameraError(device() + ": gain control not supported"); }
void Camera::set_trigger(TriggerMode) {
  throw CameraError(device() + ": trigger control not supported");
}

bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0;
  std::size_t j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])) != 0;
    const bool db = std::isdigit(static_cast<unsigned char>(b[j])) != 0;
    if (da && db) {
      std::size_t ie = i;
      std::size_t je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie])) != 0) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je])) != 0) ++je;
      // Compare as numbers: strip leading zeros, then length, then digits.
      std::size_t is = i;
      std::size_t js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      if (ie - is != je - js) return ie - is < je - js;
      const int c = a.compare(is, ie - is, b, js, je - js);
      if (c != 0) return c < 0;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

namespace {

class FileCamera final : public Camera {
 public:
  FileCamera(std::filesystem::path dir, const FileCameraOptions& options)
      : dir_(std::move(dir)), options_(options) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir_, ec)) {
      throw CameraError(device() + ": not a directory");
    }
    for (const auto& entry : std::filesystem::directory_iterator(dir_, ec)) {
      if (!entry.is_regular_file()) continue;
      std::string ext = entry.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(),
                     [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
      static const std::vector<std::string> kExt{".png", ".jpg",  ".jpeg", ".bmp",
                                                 ".tif", ".tiff", ".pgm",  ".ppm"};
      if (std::find(kExt.begin(), kExt.end(), ext) != kExt.end()) files_.push_back(entry.path());
    }
    if (ec) throw CameraError(device() + ": cannot list: " + ec.message());
    if (files_.empty()) throw CameraError(device() + ": no images in the directory");
    std::sort(files_.begin(), files_.end(), [](const auto& a, const auto& b) {
      return natural_less(a.filename().string(), b.filename().string());
    });
  }

  [[nodiscard]] std::string device() const override { return "files:" + dir_.string(); }

  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) override {
    if (next_ >= files_.size()) {
      if (!options_.loop) {
        throw CameraError(device() + ": no more images after " + std::to_string(files_.size()) +
                          " frames");
      }
      next_ = 0;
    }
    // A file has no exposure time: it is "exposed" when grabbed, not before not_before_ns.
    const std::int64_t wait_ns = not_before_ns - system_now_ns();
    if (wait_ns > 0) {
      if (std::chrono::nanoseconds(wait_ns) > timeout) {
        throw CameraError(device() + ": timeout of " + std::to_string(timeout.count()) +
                          " ms ends before the requested exposure time");
      }
      std::this_thread::sleep_for(std::chrono::nanoseconds(wait_ns));
    }
    const auto& path = files_[next_++];
    vision::Image image;
    try {
      image = vision::load_image(path);
    } catch (const std::exception& e) {
      throw CameraError(device() + ": frame " + std::to_string(next_ - 1) + ": " + e.what());
    }
    image.timestamp_ns = std::max(system_now_ns(), not_before_ns);
    return image;
  }

 private:
  std::filesystem::path dir_;
  FileCameraOptions options_;
  std::vector<std::filesystem::path> files_;
  std::size_t next_ = 0;
};

}  // namespace

std::unique_ptr<Camera> open_file_camera(const std::filesystem::path& directory,
                                         const FileCameraOptions& options) {
  return std::make_unique<FileCamera>(directory, options);
}

}  // namespace handeye::camera
