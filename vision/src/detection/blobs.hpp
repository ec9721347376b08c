// Private to vision/: the dot-like blobs of an image, the first stage of dot-grid detection.
// cv::SimpleBlobDetector over 9 thresholds, on a copy scaled down for large images (or lightly
// blurred at full size), with an area limit that admits a modified grid's larger origin dot.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "common.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::vision::detail {

struct BlobSet {
  /// Scale of the search image relative to the full-resolution one (1 = full size).
  double scale = 1.0;
  /// Blob centres in the search image's pixels.
  std::vector<cv::Point2f> search_px;
  /// The same blobs in full-resolution pixels (centre and diameter).
  std::vector<cv::KeyPoint> full_px;
};

/// Blobs darker (dark = true) or lighter than their surroundings, searched at `scale` (<= 1).
BlobSet find_blobs(const cv::Mat& gray, const MaskSpec& mask, bool dark, double scale);

}  // namespace handeye::vision::detail
