// V4L2 capture with memory-mapped streaming: open, pick a format, REQBUFS/QUERYBUF/mmap,
// QBUF all, STREAMON; grab = poll + DQBUF + copy the luma + QBUF.
#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>

#include "handeye/camera/camera.hpp"

namespace handeye::camera {

std::optional<std::uint32_t> choose_v4l2_format(const std::vector<std::uint32_t>& offered) {
  for (const std::uint32_t preferred :
       {fourcc('G', 'R', 'E', 'Y'), fourcc('Y', 'U', 'Y', 'V'), fourcc('U', 'Y', 'V', 'Y')}) {
    if (std::find(offered.begin(), offered.end(), preferred) != offered.end()) return preferred;
  }
  return std::nullopt;
}

std::string fourcc_name(std::uint32_t code) {
  std::string s;
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((code >> (8 * i)) & 0xffU);
    s += (c >= 32 && c < 127) ? c : '?';
  }
  return s;
}

namespace {

int xioctl(int fd, unsigned long request, void* arg) {
  int r = 0;
  do {
    r = ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}

class V4l2Camera final : public Camera {
 public:
  V4l2Camera(std::string path, const V4l2Options& options) : path_(std::move(path)) {
    if (options.buffer_count < 1 || options.buffer_count > 32) {
      throw CameraError(device() + ": buffer_count " + std::to_string(options.buffer_count) +
                        " must be in [1, 32]");
    }
    fd_ = ::open(path_.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) fail("cannot open the device");
    try {
      setup(options);
    } catch (...) {
      release();
      throw;
    }
  }
  ~V4l2Camera() override { release(); }

  [[nodiscard]] std::string device() const override { return "v4l2:" + path_; }

  // An unplugged device answers every ioctl with ENODEV: it must be opened again.
  void check() override {
    v4l2_capability cap{};
    if (xioctl(fd_, VIDIOC_QUERYCAP, &cap) < 0) {
      const int e = errno;
      const std::string what = device() + ": VIDIOC_QUERYCAP: " + std::strerror(e);
      if (e == ENODEV || e == EIO || e == EBADF) throw CameraLostError(what + " (unplugged?)");
      throw CameraError(what);
    }
  }

  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) {
        throw CameraError(device() + ": no frame exposed after the requested time within " +
                          std::to_string(timeout.count()) + " ms");
      }
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, static_cast<int>(left.count()));
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) fail("poll");
      if (r == 0) continue;
      v4l2_buffer buf{};
      buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      buf.memory = V4L2_MEMORY_MMAP;
      if (xioctl(fd_, VIDIOC_DQBUF, &buf) < 0) {
        if (errno == EAGAIN) continue;
        fail("VIDIOC_DQBUF");
      }
      const std::int64_t ts = to_system_ns(buf);
      vision::Image image;
      const bool use = ts >= not_before_ns && (buf.flags & V4L2_BUF_FLAG_ERROR) == 0;
      if (use) image = convert(buffers_[buf.index], buf.bytesused);
      if (xioctl(fd_, VIDIOC_QBUF, &buf) < 0) fail("VIDIOC_QBUF");
      if (use) {
        image.timestamp_ns = ts;
        return image;
      }
    }
  }

 private:
  struct Mapped {
    void* start = nullptr;
    std::size_t length = 0;
  };

  [[noreturn]] void fail(const std::string& what) const {
    throw CameraError(device() + ": " + what + ": " + std::strerror(errno));
  }

  void setup(const V4l2Options& options) {
    v4l2_capability cap{};
    if (xioctl(fd_, VIDIOC_QUERYCAP, &cap) < 0) fail("VIDIOC_QUERYCAP (not a V4L2 device?)");
    const std::uint32_t caps =
        (cap.capabilities & V4L2_CAP_DEVICE_CAPS) != 0 ? cap.device_caps : cap.capabilities;
    if ((caps & V4L2_CAP_VIDEO_CAPTURE) == 0) {
      throw CameraError(device() + ": not a video capture device");
    }
    if ((caps & V4L2_CAP_STREAMING) == 0) {
      throw CameraError(device() + ": no streaming I/O");
    }
    std::vector<std::uint32_t> offered;
    for (std::uint32_t i = 0; i < 64; ++i) {
      v4l2_fmtdesc d{};
      d.index = i;
      d.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      if (xioctl(fd_, VIDIOC_ENUM_FMT, &d) < 0) break;
      offered.push_back(d.pixelformat);
    }
    const auto chosen = choose_v4l2_format(offered);
    if (!chosen) {
      std::string list;
      for (const auto f : offered) {
        list += ' ';
        list += fourcc_name(f);
      }
      throw CameraError(device() + ": none of the offered formats (" + list +
                        " ) is GREY, YUYV or UYVY");
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_FMT, &fmt) < 0) fail("VIDIOC_G_FMT");
    fmt.fmt.pix.pixelformat = *chosen;
    if (options.width_px > 0) fmt.fmt.pix.width = static_cast<std::uint32_t>(options.width_px);
    if (options.height_px > 0) fmt.fmt.pix.height = static_cast<std::uint32_t>(options.height_px);
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(fd_, VIDIOC_S_FMT, &fmt) < 0) fail("VIDIOC_S_FMT " + fourcc_name(*chosen));
    format_ = fmt.fmt.pix.pixelformat;
    width_ = static_cast<int>(fmt.fmt.pix.width);
    height_ = static_cast<int>(fmt.fmt.pix.height);
    stride_ = static_cast<int>(fmt.fmt.pix.bytesperline);
    if (choose_v4l2_format({format_}) != format_) {
      throw CameraError(device() + ": driver switched to unsupported format " +
                        fourcc_name(format_));
    }
    v4l2_requestbuffers req{};
    req.count = static_cast<std::uint32_t>(options.buffer_count);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (xioctl(fd_, VIDIOC_REQBUFS, &req) < 0) fail("VIDIOC_REQBUFS");
    if (req.count < 1) throw CameraError(device() + ": the driver granted no buffers");
    for (std::uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer buf{};
      buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      buf.memory = V4L2_MEMORY_MMAP;
      buf.index = i;
      if (xioctl(fd_, VIDIOC_QUERYBUF, &buf) < 0) fail("VIDIOC_QUERYBUF");
      void* start = ::mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_,
                           static_cast<off_t>(buf.m.offset));
      if (start == MAP_FAILED) fail("mmap");
      buffers_.push_back({start, buf.length});
      if (xioctl(fd_, VIDIOC_QBUF, &buf) < 0) fail("VIDIOC_QBUF");
    }
    v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_STREAMON, &type) < 0) fail("VIDIOC_STREAMON");
    streaming_ = true;
  }

  vision::Image convert(const Mapped& m, std::uint32_t bytes_used) const {
    const int bpp = format_ == fourcc('G', 'R', 'E', 'Y') ? 1 : 2;
    const std::size_t needed =
        static_cast<std::size_t>(stride_) * static_cast<std::size_t>(height_);
    if (bytes_used < needed || m.length < needed) {
      throw CameraError(device() + ": short frame (" + std::to_string(bytes_used) + " of " +
                        std::to_string(needed) + " bytes)");
    }
    vision::Image image = vision::make_mono_image(width_, height_);
    const auto* src = static_cast<const std::uint8_t*>(m.start);
    // Luma: GREY every byte, YUYV the even bytes, UYVY the odd bytes.
    const int offset = format_ == fourcc('U', 'Y', 'V', 'Y') ? 1 : 0;
    for (int v = 0; v < height_; ++v) {
      const std::uint8_t* row =
          src + static_cast<std::size_t>(v) * static_cast<std::size_t>(stride_);
      std::uint8_t* out =
          image.pixels.data() + static_cast<std::size_t>(v) * static_cast<std::size_t>(width_);
      for (int u = 0; u < width_; ++u) out[u] = row[u * bpp + offset];
    }
    return image;
  }

  /// Buffer timestamps are CLOCK_MONOTONIC (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC): map them to the
  /// system clock. The driver stamps the start of the frame where it can (TSTAMP_SRC_SOE).
  static std::int64_t to_system_ns(const v4l2_buffer& buf) {
    timespec mono{};
    clock_gettime(CLOCK_MONOTONIC, &mono);
    const std::int64_t now_mono =
        static_cast<std::int64_t>(mono.tv_sec) * 1000000000LL + mono.tv_nsec;
    const std::int64_t stamp = static_cast<std::int64_t>(buf.timestamp.tv_sec) * 1000000000LL +
                               static_cast<std::int64_t>(buf.timestamp.tv_usec) * 1000LL;
    return system_now_ns() - (now_mono - stamp);
  }

  void release() noexcept {
    if (streaming_) {
      v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      xioctl(fd_, VIDIOC_STREAMOFF, &type);
      streaming_ = false;
    }
    for (const auto& m : buffers_) ::munmap(m.start, m.length);
    buffers_.clear();
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  std::string path_;
  int fd_ = -1;
  bool streaming_ = false;
  std::uint32_t format_ = 0;
  int width_ = 0;
  int height_ = 0;
  int stride_ = 0;
  std::vector<Mapped> buffers_;
};

}  // namespace

std::unique_ptr<Camera> open_v4l2_camera(const std::string& device_path,
                                         const V4l2Options& options) {
  return std::make_unique<V4l2Camera>(device_path, options);
}

}  // namespace handeye::camera
