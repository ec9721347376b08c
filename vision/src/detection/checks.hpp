// Private to vision/: the checks of a found lattice. Outliers are repaired from their neighbours
// (SimpleBlobDetector can merge a dot with a spurious blob of another threshold and shift its
// centre by pixels; the classic chessboard finder can put a corner of a blurred board a square
// off), and a refined chessboard must have no outlier left; a dot lattice that continues beyond a
// side means the mask is larger than specified, and labelling a part of it would be a silent
// mislabel.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "common.hpp"

namespace handeye::vision::detail {

/// The prediction of point (i, j) of the row-major h x w grid q from its neighbours (the
/// component-wise median of midpoint and extrapolation estimates along rows and columns) and the
/// tolerance, 0.2 of the spacing they imply. False when the point has too few neighbours.
bool lattice_prediction(const std::vector<cv::Point2d>& q, int h, int w, int i, int j,
                        cv::Point2d* prediction, double* tolerance_px);

/// Replaces each point of the h x w grid farther than the tolerance from its neighbours'
/// prediction (made from the points as they were) by that prediction. Returns the number of
/// points replaced.
int repair_outliers(std::vector<cv::Point2d>& p, int h, int w);

/// Replaces the point farthest from its neighbours' prediction (relative to the tolerance) by that
/// prediction, and again with the predictions made afresh, until none is beyond the tolerance, at
/// most max_repairs times. A bad point spoils its neighbours' predictions, so the worst goes first.
/// Returns the number of points replaced, or max_repairs + 1 when more were beyond the tolerance.
int repair_worst_outliers(std::vector<cv::Point2d>& p, int h, int w, int max_repairs);

/// The index of the first point farther than the tolerance from its neighbours' prediction.
std::optional<std::size_t> first_lattice_outlier(const std::vector<cv::Point2d>& p, int h, int w);

/// True when blobs like the grid's (diameter within x0.5 - x2 of the median) continue beyond one
/// of its sides for at least half of that side's points; *side names it ("first detector row",
/// ...).
bool grid_continues(const IndexGrid& g, const std::vector<cv::KeyPoint>& blobs,
                    double median_diameter_px, std::string* side);

}  // namespace handeye::vision::detail
