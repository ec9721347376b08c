// detect(): the entry point. The stages live in detection/: dot grids in dots.cpp (blobs, grid,
// checks, refinement), chessboards in chessboard.cpp (corners, refinement, checks), and the
// labelling both share in labelling.cpp.
#include "handeye/vision/detection.hpp"

#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <vector>

#include "cv_bridge.hpp"
#include "detection/chessboard.hpp"
#include "detection/common.hpp"
#include "detection/dots.hpp"

namespace handeye::vision {

std::string_view to_string(DetectionStatus status) {
  switch (status) {
    case DetectionStatus::kOk:
      return "ok";
    case DetectionStatus::kNotFound:
      return "not found";
    case DetectionStatus::kPartial:
      return "partial";
    case DetectionStatus::kAmbiguous:
      return "ambiguous";
    case DetectionStatus::kMirrored:
      return "mirrored";
    case DetectionStatus::kInvalidInput:
      return "invalid input";
  }
  return "unknown";
}

Detection detect(const Image& image, const MaskSpec& mask, const DetectorOptions& options) {
  mask.validate();
  cv::Mat gray;
  try {
    gray = detail::to_gray_mat(image);
  } catch (const std::invalid_argument& e) {
    return detail::reject(mask, options, DetectionStatus::kInvalidInput, e.what());
  }
  if (gray.cols < 16 || gray.rows < 16) {
    return detail::reject(mask, options, DetectionStatus::kInvalidInput,
                          "image smaller than 16 x 16");
  }
  return mask.type == MaskType::kChessboard ? detail::detect_chessboard(gray, mask, options)
                                            : detail::detect_dots(gray, mask, options);
}

double homography_rms_px(const Detection& detection) {
  if (!detection.ok()) {
    throw std::invalid_argument("homography_rms_px: detection is not ok (" + detection.reason +
                                ")");
  }
  std::vector<cv::Point2d> plane;
  std::vector<cv::Point2d> image;
  for (const auto& p : detection.points) {
    plane.emplace_back(p.col * detection.mask.pitch_m, p.row * detection.mask.pitch_m);
    image.emplace_back(p.u_px, p.v_px);
  }
  const cv::Mat h = cv::findHomography(plane, image, 0);
  if (h.empty()) return std::numeric_limits<double>::infinity();
  std::vector<cv::Point2d> projected;
  cv::perspectiveTransform(plane, projected, h);
  double sum = 0.0;
  for (std::size_t k = 0; k < image.size(); ++k) {
    const cv::Point2d e = projected[k] - image[k];
    sum += e.dot(e);
  }
  return std::sqrt(sum / static_cast<double>(image.size()));
}

}  // namespace handeye::vision
