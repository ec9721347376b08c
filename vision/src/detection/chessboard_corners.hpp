// Private to vision/: the coarse corners of a chessboard, the first stage of chessboard
// detection. OpenCV's finders, fastest first, each tried only when the one before found nothing:
//   1. findChessboardCorners (the classic quad finder, adaptive threshold) on the coarse image
//      (larger side at most DetectorOptions::coarse_max_side_px; the full image when smaller):
//      a few milliseconds when it finds the board, 50 - 100 ms when it does not;
//   2. findChessboardCornersSB (sector based, normalised, exhaustive) on the same image: slower
//      (0.1 - 0.5 s on a 1024 px image), but it copes with strong blur and with boards printed to
//      their edge (no white margin), where the quad finder loses the outer squares;
//   3. when the coarse image was scaled: findChessboardCorners at full resolution, for squares too
//      small for the coarse image.
// The corners come back to within about a pixel; chessboard_refinement.hpp makes them sub-pixel.
#pragma once

#include <opencv2/core.hpp>
#include <variant>

#include "common.hpp"

namespace handeye::vision::detail {

/// The finder that found the corners (for tests and benchmarks).
enum class ChessboardFinder { kClassicCoarse, kSectorCoarse, kClassicFull };

struct CoarseCorners {
  /// rows x cols inner corners in full-resolution pixels, OpenCV's order (rows of cols points).
  IndexGrid grid;
  ChessboardFinder finder = ChessboardFinder::kClassicCoarse;
};

/// The coarse corners, or a rejection (not found; OpenCV's exception text when it threw).
std::variant<CoarseCorners, Detection> find_chessboard_corners(const cv::Mat& gray,
                                                               const MaskSpec& mask,
                                                               const DetectorOptions& options);

}  // namespace handeye::vision::detail
