#include "handeye/vision/image.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "cv_bridge.hpp"

namespace handeye::vision {

int bytes_per_pixel(PixelFormat format) { return format == PixelFormat::kRgb8 ? 3 : 1; }

void Image::check() const {
  if (width <= 0 || height <= 0) {
    throw std::invalid_argument("image size " + std::to_string(width) + " x " +
                                std::to_string(height) + " is not positive");
  }
  const std::size_t expected = static_cast<std::size_t>(width) * static_cast<std::size_t>(height) *
                               static_cast<std::size_t>(bytes_per_pixel(format));
  if (pixels.size() != expected) {
    throw std::invalid_argument("image " + std::to_string(width) + " x " + std::to_string(height) +
                                " holds " + std::to_string(pixels.size()) + " bytes, expected " +
                                std::to_string(expected));
  }
}

Image make_mono_image(int width, int height) {
  if (width <= 0 || height <= 0) {
    throw std::invalid_argument("make_mono_image: size " + std::to_string(width) + " x " +
                                std::to_string(height) + " is not positive");
  }
  Image image;
  image.width = width;
  image.height = height;
  image.format = PixelFormat::kMono8;
  image.pixels.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height), 0);
  return image;
}

namespace detail {

cv::Mat to_gray_mat(const Image& image) {
  image.check();
  if (image.format == PixelFormat::kMono8) {
    // const_cast is safe: the wrapper is cloned before anyone can write to it.
    cv::Mat wrap(image.height, image.width, CV_8UC1,
                 const_cast<std::uint8_t*>(image.pixels.data()));
    return wrap.clone();
  }
  cv::Mat wrap(image.height, image.width, CV_8UC3, const_cast<std::uint8_t*>(image.pixels.data()));
  cv::Mat gray;
  cv::cvtColor(wrap, gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat to_bgr_mat(const Image& image) {
  image.check();
  cv::Mat bgr;
  if (image.format == PixelFormat::kMono8) {
    cv::Mat wrap(image.height, image.width, CV_8UC1,
                 const_cast<std::uint8_t*>(image.pixels.data()));
    cv::cvtColor(wrap, bgr, cv::COLOR_GRAY2BGR);
  } else {
    cv::Mat wrap(image.height, image.width, CV_8UC3,
                 const_cast<std::uint8_t*>(image.pixels.data()));
    cv::cvtColor(wrap, bgr, cv::COLOR_RGB2BGR);
  }
  return bgr;
}

Image from_mat(const cv::Mat& mat, std::int64_t timestamp_ns) {
  Image image;
  image.width = mat.cols;
  image.height = mat.rows;
  image.timestamp_ns = timestamp_ns;
  cv::Mat src;
  if (mat.type() == CV_8UC1) {
    image.format = PixelFormat::kMono8;
    src = mat.isContinuous() ? mat : mat.clone();
  } else if (mat.type() == CV_8UC3) {
    image.format = PixelFormat::kRgb8;
    cv::cvtColor(mat, src, cv::COLOR_BGR2RGB);
  } else {
    throw std::invalid_argument("from_mat: unsupported cv::Mat type " + std::to_string(mat.type()));
  }
  image.pixels.assign(src.data, src.data + src.total() * src.elemSize());
  return image;
}

}  // namespace detail

Image to_mono(const Image& image) {
  if (image.format == PixelFormat::kMono8) return image;
  Image out = detail::from_mat(detail::to_gray_mat(image), image.timestamp_ns);
  return out;
}

Image load_image(const std::filesystem::path& path) {
  cv::Mat mat = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (mat.empty()) {
    throw std::runtime_error("cannot read image '" + path.string() +
                             "' (missing, unreadable or not an image)");
  }
  if (mat.depth() == CV_16U) mat.convertTo(mat, CV_8U, 1.0 / 257.0);
  if (mat.depth() != CV_8U) {
    throw std::runtime_error("image '" + path.string() + "': unsupported pixel depth");
  }
  if (mat.channels() == 4) cv::cvtColor(mat, mat, cv::COLOR_BGRA2BGR);
  if (mat.channels() != 1 && mat.channels() != 3) {
    throw std::runtime_error("image '" + path.string() + "': unsupported channel count " +
                             std::to_string(mat.channels()));
  }
  return detail::from_mat(mat);
}

std::string encode_png(const Image& image) {
  image.check();
  cv::Mat mat = image.format == PixelFormat::kMono8
                    ? cv::Mat(image.height, image.width, CV_8UC1,
                              const_cast<std::uint8_t*>(image.pixels.data()))
                    : detail::to_bgr_mat(image);
  std::vector<uchar> encoded;
  bool ok = false;
  try {
    ok = cv::imencode(".png", mat, encoded);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(std::string("cannot encode a PNG: ") + e.what());
  }
  if (!ok) throw std::runtime_error("cannot encode a PNG");
  return std::string(encoded.begin(), encoded.end());
}

void save_png(const Image& image, const std::filesystem::path& path) {
  // Encoded in memory, then written here, so that a failed write (a full disk) reports the
  // system's reason and leaves no truncated file.
  std::string encoded;
  try {
    encoded = encode_png(image);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("cannot write PNG '" + path.string() + "': " + e.what());
  }
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot write PNG '" + path.string() + "': " + std::strerror(errno));
  std::size_t done = 0;
  while (done < encoded.size()) {
    const ssize_t n = ::write(fd, encoded.data() + done, encoded.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int saved = errno;
      ::close(fd);
      ::unlink(path.c_str());
      throw std::runtime_error("cannot write PNG '" + path.string() + "': " + std::strerror(saved));
    }
    done += static_cast<std::size_t>(n);
  }
  if (::close(fd) != 0) {
    const int saved = errno;
    ::unlink(path.c_str());
    throw std::runtime_error("cannot write PNG '" + path.string() + "': " + std::strerror(saved));
  }
}

}  // namespace handeye::vision
