// Private to vision/: labelling a found grid, i.e. choosing which of its 8 symmetries (transpose,
// flip rows, flip columns) maps the detector's index order onto the mask's (row, col), by the rule
// in mask.hpp and docs/vision.md:
//   - the labelling is right-handed seen from the camera (x to y clockwise in the image), rows run
//     along y, so for rows != cols the grid's shape picks the transposition;
//   - modified circle grid: the larger corner dot is (0, 0) (label_modified);
//   - dot grid, chessboard: a convention: (0, 0) nearest the image's top-left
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

}  // namespace handeye::vision::detail
