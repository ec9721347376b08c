// Private to vision/: dot centres at full resolution, the last stage of dot-grid detection before
// labelling. Each dot: a background-normalised, intensity-weighted centroid in a circular window
// reaching halfway into the gap to its nearest neighbour. The background is a plane fitted to the
// window's outer ring (uneven lighting), the dot level the median of its core; weights are the
// fraction of "dot" in each pixel, clamped to [0, 1]; the window is re-centred up to 4 times. For
// an anti-aliased ellipse this is the ellipse's centre; symmetric blur does not move it.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "common.hpp"

namespace handeye::vision::detail {

struct DotEstimate {
  cv::Point2d centre;
  /// Sum of the weights: the dot's area in pixels.
  double area_px = 0.0;
  bool valid = false;
};

/// Refines one dot from `start` (radius_px: its blob radius; window_px: the window's radius).
DotEstimate refine_dot(const cv::Mat& gray, cv::Point2d start, double radius_px, double window_px,
                       bool dark);

/// Refines every dot of g (diameters_px: blob diameters, one per point; median_diameter_px their
/// median). On success returns nothing and fills *refined and g.area_px; otherwise the index of
/// the first dot that could not be measured (invalid, or moved more than half its radius + 1 px).
std::optional<std::size_t> refine_dots(const cv::Mat& gray, IndexGrid& g,
                                       const std::vector<double>& diameters_px,
                                       double median_diameter_px, bool dark,
                                       std::vector<cv::Point2d>* refined);

}  // namespace handeye::vision::detail
