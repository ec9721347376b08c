// The size of an image file, through the vision library where this build has it.
#include <filesystem>
#include <optional>
#include <string>

#ifdef HANDEYE_HAVE_VISION
#include "handeye/vision/image.hpp"
#endif

namespace handeye::cli::importer {

std::optional<std::pair<int, int>> image_size_of(const std::filesystem::path& image, std::string& reason) {
#ifdef HANDEYE_HAVE_VISION
  try {
    const vision::Image img = vision::load_image(image);
    return std::make_pair(img.width, img.height);
  } catch (const std::exception& e) {
    reason = e.what();
    return std::nullopt;
  }
#else
  reason = "this build cannot read images (" + image.string() + "): give --image-size-px W,H";
  return std::nullopt;
#endif
}

}  // namespace handeye::cli::importer
