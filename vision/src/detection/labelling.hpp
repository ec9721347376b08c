// Private to vision/: labelling a found grid, i.e. choosing which of its 8 symmetries (transpose,
// flip rows, flip columns) maps the detector's index order onto the mask's (row, col), by the rule
// in mask.hpp and docs/vision.md:
//   - the labelling is right-handed seen from the camera (x to y clockwise in the image), rows run
//     along y, so for rows != cols the grid's shape picks the transposition;
//   - modified circle grid: the larger corner dot is (0, 0) (label_modified);
//   - chessboard with (rows + cols) odd: the corner square at (0, 0) is dark (label_by_colour);
//   - otherwise (dot grid, other chessboards) a convention: (0, 0) nearest the image's top-left
//     pixel, near ties rejected (label_symmetric).
// Each returns an ok Detection with every point labelled, or a rejection naming why.
#pragma once

#include "common.hpp"

namespace handeye::vision::detail {

/// Labels a symmetric pattern: among the right-handed labellings, the one whose (0, 0) is nearest
/// the image's top-left pixel; rejects as ambiguous when the two nearest are within half a grid
/// spacing. Sets Detection::ambiguous_orientation.
Detection label_symmetric(const IndexGrid& g, const MaskSpec& mask, const DetectorOptions& options);

/// Labels a modified circle grid (g.area_px filled): the distinctly larger corner dot is (0, 0),
/// right-handed; rejects as ambiguous (no distinct origin dot, or a second large dot) or mirrored
/// (only a left-handed labelling puts the origin dot at (0, 0)).
Detection label_modified(const IndexGrid& g, const MaskSpec& mask, const DetectorOptions& options);

/// True when the colours of a chessboard fix its orientation: an odd number of squares along one
/// side and an even number along the other, i.e. rows + cols (inner corners) odd. Then a half turn
/// swaps the colours of opposite corner squares; a square board or an even x even / odd x odd one
/// looks the same after some turn.
bool colour_fixes_orientation(const MaskSpec& mask);

/// Labels a chessboard for which colour_fixes_orientation(): the right-handed labelling whose
/// square between (0, 0) and (1, 1) is dark (so is the board's corner square beyond (0, 0)).
/// dark_parity: (i + j) & 1 of the dark cells of the index grid (cell (i, j) lies between points
/// (i, j) and (i + 1, j + 1)).
Detection label_by_colour(const IndexGrid& g, const MaskSpec& mask, int dark_parity,
                          const DetectorOptions& options);

}  // namespace handeye::vision::detail
