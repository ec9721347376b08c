// Private to vision/: sub-pixel chessboard corners at full resolution, the second stage of
// chessboard detection.
//
// Each corner is first brought to within a few hundredths of a pixel by cv::cornerSubPix (window
// about 0.3 of a square), then fitted by least squares with a model of a blurred X-junction in a
// disc of radius 0.35 of its shortest neighbour distance (at most kMaxFitRadiusPx):
//
//     I(p) = m + h * s(a1 . (p - q)) * s(a2 . (p - q)) + g . (p - q)
//
// q is the corner; a1, a2 are the normals of the two edges through it divided by their blur
// width (perspective makes them non-orthogonal, defocus and pixel area widen them); s is a
// smooth step (tanh-like, exactly +-1 beyond 3 widths); m, h the mean grey and half the contrast;
// g a linear lighting gradient. The fit runs on the image smoothed by a 1 px Gaussian
// (SmoothedArea). Levenberg-Marquardt over the 10 parameters, from a blur width chosen among a few
// by linear least squares; the disc is re-centred once when the corner moved by a quarter pixel.
//
// Why a model fit: the image of a chessboard corner through a symmetric blur is point-symmetric
// about the corner for any perspective (lines through the corner stay lines through it), and so is
// the model, so the fitted q is unbiased; the fit uses every pixel of the disc with its proper
// weight. cornerSubPix (gradients orthogonal to p - q) has a bias of 0.01 - 0.04 px on sharp,
// anti-aliased corners and uses the edge pixels less efficiently (docs/vision.md has the figures).
//
// A fit that does not converge, leaves its window, or ends implausibly (contrast under 8 grey
// levels, degenerate edges, moved more than kMaxFitShiftPx from the cornerSubPix start) is refused
// and the corner keeps its cornerSubPix position.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "common.hpp"

namespace handeye::vision::detail {

inline constexpr double kMaxFitRadiusPx = 16.0;
inline constexpr double kMaxFitShiftPx = 0.75;
inline constexpr double kSmoothingSigmaPx = 1.0;

/// The image smoothed by a Gaussian of kSmoothingSigmaPx, as floats, over the part the fits need.
/// Smoothing makes a sharp, aliased edge (a pixel-wide ramp whose phase is the same all along an
/// edge parallel to the pixel grid) look like the model's smooth step; it costs little precision.
struct SmoothedArea {
  cv::Mat image;     ///< CV_32F
  cv::Point origin;  ///< full-image position of image(0, 0)
  cv::Rect valid;    ///< full-image pixels whose smoothed value is exact
};

/// Smooths the bounding box of the points, grown by margin_px.
SmoothedArea smooth_area(const cv::Mat& gray, const std::vector<cv::Point2d>& points,
                         double margin_px);

struct CornerFit {
  cv::Point2d corner;
  bool ok = false;
};

/// Fits one corner from `start` in a disc of radius_px; step_col and step_row are the grid's local
/// steps to the next column and row (they give the edges' directions).
CornerFit fit_x_corner(const SmoothedArea& smooth, cv::Point2d start, cv::Point2d step_col,
                       cv::Point2d step_row, double radius_px);

/// Refines every corner of g in place: cornerSubPix, then fit_x_corner (a corner whose fit is
/// refused keeps the cornerSubPix position). The fits run in parallel on OpenCV's thread pool,
/// serially in a ThreadSanitizer build (HANDEYE_VISION_SERIAL), where the pool's synchronisation
/// is invisible.
void refine_corners(const cv::Mat& gray, IndexGrid& g);

}  // namespace handeye::vision::detail
