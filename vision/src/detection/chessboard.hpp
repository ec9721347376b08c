// Private to vision/: chessboard detection, by stage: coarse corners (chessboard_corners.hpp),
// outliers repaired from their neighbours (checks.hpp), sub-pixel corners
// (chessboard_refinement.hpp), no outlier left, alternating squares and no board beyond a side
// (chessboard_checks.hpp), labelling (labelling.hpp: by the colours where they fix the
// orientation, else by the convention).
#pragma once

#include <opencv2/core.hpp>

#include "handeye/vision/detection.hpp"

namespace handeye::vision::detail {

/// Finds and labels a chessboard's inner corners in a CV_8UC1 image of at least 16 x 16 pixels.
Detection detect_chessboard(const cv::Mat& gray, const MaskSpec& mask,
                            const DetectorOptions& options);

}  // namespace handeye::vision::detail
