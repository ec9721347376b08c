// An 8-bit image as it comes off a camera or out of a file: mono (one byte a pixel) or RGB (three
// bytes a pixel, R first), rows top to bottom without padding, and the time it was exposed.
//
// Pixel convention (OpenCV's): u to the right, v downward, (0, 0) is the centre of the top-left
// pixel, so pixel (i, j) covers [i - 0.5, i + 0.5] x [j - 0.5, j + 0.5].
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace handeye::vision {

enum class PixelFormat { kMono8, kRgb8 };

/// Bytes per pixel of a format.
int bytes_per_pixel(PixelFormat format);

struct Image {
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::kMono8;
  /// width * height * bytes_per_pixel(format) bytes, row-major, no padding.
  std::vector<std::uint8_t> pixels;
  /// When the exposure started: nanoseconds since the Unix epoch (system clock); 0 if unknown.
  std::int64_t timestamp_ns = 0;

  [[nodiscard]] bool empty() const { return width <= 0 || height <= 0; }
  /// Throws std::invalid_argument if the buffer size does not match width, height and format.
  void check() const;
  /// Mono pixel at column u, row v. Precondition (unchecked): kMono8, 0 <= u < width, 0 <= v <
  /// height.
  [[nodiscard]] std::uint8_t at(int u, int v) const {
    return pixels[static_cast<std::size_t>(v) * static_cast<std::size_t>(width) +
                  static_cast<std::size_t>(u)];
  }
};

/// A black mono image of the given size (throws std::invalid_argument on a size <= 0).
Image make_mono_image(int width, int height);

/// Converts to mono (ITU-R BT.601 luma); a mono image is returned unchanged.
Image to_mono(const Image& image);

/// Loads a PNG (or any format OpenCV reads): grey files become kMono8, colour files kRgb8 (alpha
/// dropped, 16-bit scaled to 8). Throws std::runtime_error naming the file when it cannot be read.
Image load_image(const std::filesystem::path& path);

/// The image encoded as a PNG file's bytes (for a caller that writes them itself, such as the
/// daemon's confined state directory). Throws std::runtime_error when it cannot be encoded.
std::string encode_png(const Image& image);

/// Writes a PNG. Throws std::runtime_error naming the file when it cannot be written.
void save_png(const Image& image, const std::filesystem::path& path);

}  // namespace handeye::vision
