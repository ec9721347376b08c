// Private to vision/: the lattice of a dot grid among the blobs, the second stage of dot-grid
// detection. First our own grower (fast, and it sees a lattice larger than the mask), then
// OpenCV's findCirclesGrid (both orientations) on the same blob centres.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "blobs.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::vision::detail {

struct LatticeResult {
  bool found = false;
  /// Rows of `mask.rows` points instead of `mask.cols` (the labelling handles it).
  bool transposed = false;
  /// A lattice larger than the mask was seen (the mask is larger than specified).
  bool larger = false;
  /// When found: rows * cols centres in full-resolution pixels, in the lattice's index order.
  std::vector<cv::Point2d> centres;
};

/// The rows x cols lattice among the blobs (needs at least rows * cols of them).
LatticeResult find_lattice(const BlobSet& blobs, const MaskSpec& mask);

}  // namespace handeye::vision::detail
