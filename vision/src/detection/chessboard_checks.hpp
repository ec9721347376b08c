// Private to vision/: the checks of found chessboard corners before labelling.
//   - The cells between the corners must be squares of alternating shade: OpenCV 4.6 "finds" a
//     4 x 6 board on every second corner of a 6 x 8 one, whose cells then sit on corners and look
//     grey. The same measurement tells which cells are dark, for label_by_colour().
//   - No X corners may continue the board beyond a side: a board larger than specified, of which
//     the finder returned a part.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "common.hpp"

namespace handeye::vision::detail {

struct CellShades {
  /// At most a tenth of the cells on the wrong side of the midpoint between the two shades.
  bool alternate = false;
  /// |mean of the even cells - mean of the odd cells| (grey levels).
  double contrast = 0.0;
  /// (i + j) & 1 of the darker cells (cell (i, j) between points (i, j) and (i + 1, j + 1)).
  int dark_parity = 0;
};

/// The mean of each cell's centre patch, by parity.
CellShades cell_shades(const cv::Mat& gray, const IndexGrid& g);

/// True when X corners continue the board beyond one of its sides (for more than half of the
/// side's points that can be checked inside the image); *side names it ("first row", ...).
bool chessboard_continues(const cv::Mat& gray, const IndexGrid& g, std::string* side);

}  // namespace handeye::vision::detail
