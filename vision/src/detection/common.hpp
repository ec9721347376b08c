// Private to vision/: what every stage of detect() shares. A grid of image points in the
// detector's own index order, the rejection helper that names the image, and bilinear sampling.
// Never include from a public header (OpenCV types).
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "handeye/vision/detection.hpp"

namespace handeye::vision::detail {

/// A grid in the detector's own index order: h rows of w points, row-major. Its labels (row, col)
/// are decided later (labelling.hpp).
struct IndexGrid {
  int h = 0;
  int w = 0;
  std::vector<cv::Point2d> p;
  /// Dot areas (px^2), one per point; empty for chessboards.
  std::vector<double> area_px;
  [[nodiscard]] const cv::Point2d& at(int i, int j) const {
    return p[static_cast<std::size_t>(i * w + j)];
  }
};

/// Mean distance (px) between horizontally and vertically adjacent grid points; 0 for a grid of
/// one point.
double mean_spacing_px(const IndexGrid& g);

/// A rejected detection: status, and a reason "<image_name>: <status>: <why>".
Detection reject(const MaskSpec& mask, const DetectorOptions& options, DetectionStatus status,
                 const std::string& why);

/// Bilinear grey value of a CV_8UC1 image at p (pixel centres at integers), clamped to the image.
double sample_bilinear(const cv::Mat& gray, cv::Point2d p);

/// Scale of the coarse search image: its larger side at most options.coarse_max_side_px (1 when
/// the image is no larger, or when that option is 0).
double coarse_scale(const cv::Mat& gray, const DetectorOptions& options);

/// A position in an image scaled by `scale`, in full-resolution pixels (pixel centres at integers
/// in both).
cv::Point2d search_to_full_px(cv::Point2f p, double scale);

/// The four sides of an index grid.
enum class GridSide { kFirstRow, kLastRow, kFirstColumn, kLastColumn };
inline constexpr std::array<GridSide, 4> kGridSides{GridSide::kFirstRow, GridSide::kLastRow,
                                                    GridSide::kFirstColumn, GridSide::kLastColumn};

/// Number of points along a side (w for a row, h for a column).
int side_length(const IndexGrid& g, GridSide side);

/// Point k along a side, and its neighbour one step into the grid. Needs h, w >= 2.
std::pair<cv::Point2d, cv::Point2d> side_point(const IndexGrid& g, GridSide side, int k);

}  // namespace handeye::vision::detail
