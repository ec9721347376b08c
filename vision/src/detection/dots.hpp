// Private to vision/: dot-grid detection (dot_grid, modified_circle_grid), by stage: blobs
// (blobs.hpp), lattice (grid.hpp), checks (checks.hpp), centre refinement (refinement.hpp),
// labelling (labelling.hpp).
#pragma once

#include <opencv2/core.hpp>

#include "handeye/vision/detection.hpp"

namespace handeye::vision::detail {

/// Finds and labels a dot grid in a CV_8UC1 image of at least 16 x 16 pixels.
Detection detect_dots(const cv::Mat& gray, const MaskSpec& mask, const DetectorOptions& options);

}  // namespace handeye::vision::detail
