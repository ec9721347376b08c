// Private to vision/: the corners of a chessboard, the first stage of chessboard detection:
// findChessboardCornersSB (NORMALIZE, EXHAUSTIVE, ACCURACY), falling back to findChessboardCorners
// (adaptive threshold, normalise) with cornerSubPix 11 x 11.
#pragma once

#include <opencv2/core.hpp>
#include <variant>

#include "common.hpp"

namespace handeye::vision::detail {

/// rows x cols inner corners in OpenCV's order (rows of cols points), or a rejection (not found;
/// OpenCV's exception text when it threw).
std::variant<IndexGrid, Detection> find_chessboard_corners(const cv::Mat& gray,
                                                           const MaskSpec& mask,
                                                           const DetectorOptions& options);

}  // namespace handeye::vision::detail
