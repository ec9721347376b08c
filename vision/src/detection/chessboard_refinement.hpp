// Private to vision/: sub-pixel chessboard corners, the second stage of chessboard detection:
// cornerSubPix with a window about a third of a square (findChessboardCornersSB's own estimate is
// good to a few tenths of a pixel under perspective).
#pragma once

#include <opencv2/core.hpp>

#include "common.hpp"

namespace handeye::vision::detail {

/// Refines every corner of g in place; a corner cornerSubPix moves by a quarter square or more
/// keeps its position.
void refine_corners(const cv::Mat& gray, IndexGrid& g);

}  // namespace handeye::vision::detail
