// Private to vision/: the coarse corners of a chessboard, the first stage of chessboard
// detection. Two OpenCV finders on the coarse copy (larger side at most
// DetectorOptions::coarse_max_side_px; the full image when smaller, or when that option is 0), the
// second only when the first found no complete board:
//   1. findChessboardCorners, the classic quad finder, adaptive threshold: a few milliseconds when
//      it finds the board; 50 - 300 ms to give up;
//   2. findChessboardCornersSB, sector based (normalised, exhaustive): 0.1 - 0.5 s on a 1024 px
//      copy, but it copes with strong blur and with boards printed to their edge (no white
//      margin), where the quad finder loses the outer squares; about 0.1 s to give up.
// Squares under about 8 px in the coarse copy are not found: a small or distant board needs a
// larger coarse_max_side_px. (The classic finder at full resolution was a third step; it took
// 2 - 3 s of CPU to give up on a 2 MP frame with the board cut by the border.)
// The corners come back to within about a pixel; chessboard_refinement.hpp makes them sub-pixel.
#pragma once

#include <opencv2/core.hpp>
#include <variant>

#include "common.hpp"

namespace handeye::vision::detail {

/// The finder that found the corners (for tests and benchmarks).
enum class ChessboardFinder { kClassic, kSectorBased };

struct CoarseCorners {
  /// rows x cols inner corners in full-resolution pixels, OpenCV's order (rows of cols points).
  IndexGrid grid;
  ChessboardFinder finder = ChessboardFinder::kClassic;
};

/// The coarse corners, or a rejection (not found; OpenCV's exception text when it threw).
std::variant<CoarseCorners, Detection> find_chessboard_corners(const cv::Mat& gray,
                                                               const MaskSpec& mask,
                                                               const DetectorOptions& options);

}  // namespace handeye::vision::detail
