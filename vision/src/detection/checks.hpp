// Private to vision/: the checks of a found dot lattice before its centres are refined. Outliers
// are repaired from their neighbours (SimpleBlobDetector can merge a dot with a spurious blob of
// another threshold and shift its centre by pixels); a lattice that continues beyond a side means
// the mask is larger than specified, and labelling a part of it would be a silent mislabel.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "common.hpp"

namespace handeye::vision::detail {

/// Replaces each point of the h x w grid that lies more than 0.2 spacing from its neighbours'
/// prediction (component-wise median of midpoint and extrapolation estimates) by that prediction.
/// Returns the number of points replaced.
int repair_outliers(std::vector<cv::Point2d>& p, int h, int w);

/// True when blobs like the grid's (diameter within x0.5 - x2 of the median) continue beyond one
/// of its sides for at least half of that side's points; *side names it ("first detector row",
/// ...).
bool grid_continues(const IndexGrid& g, const std::vector<cv::KeyPoint>& blobs,
                    double median_diameter_px, std::string* side);

}  // namespace handeye::vision::detail
