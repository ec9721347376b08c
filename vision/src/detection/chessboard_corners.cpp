#include "chessboard_corners.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <vector>

namespace handeye::vision::detail {

namespace {

/// Adaptive threshold only: with CALIB_CB_NORMALIZE_IMAGE as well, OpenCV 4.6 takes 1 - 3 s of CPU
/// to give up on a 640 x 480 view of a board cut by the border or larger than asked (50 - 90 ms
/// without it), and minutes on such a 2 MP view.
bool classic(const cv::Mat& image, cv::Size size, std::vector<cv::Point2f>* corners) {
  return cv::findChessboardCorners(image, size, *corners, cv::CALIB_CB_ADAPTIVE_THRESH);
}

/// Exhaustive, without CALIB_CB_NORMALIZE_IMAGE: histogram equalisation under uneven lighting lost
/// boards (strongly blurred, tilted) that the plain search finds in a tenth of the time.
bool sector(const cv::Mat& image, cv::Size size, std::vector<cv::Point2f>* corners) {
  return cv::findChessboardCornersSB(image, size, *corners, cv::CALIB_CB_EXHAUSTIVE);
}

/// The finders in order, until one returns all corners; *used names it. Throws cv::Exception.
bool run_finders(const cv::Mat& coarse, cv::Size size, std::vector<cv::Point2f>* corners,
                 ChessboardFinder* used) {
  const auto complete = [&] {
    return static_cast<int>(corners->size()) == size.width * size.height;
  };
  *used = ChessboardFinder::kClassic;
  if (classic(coarse, size, corners) && complete()) return true;
  *used = ChessboardFinder::kSectorBased;
  return sector(coarse, size, corners) && complete();
}

}  // namespace

std::variant<CoarseCorners, Detection> find_chessboard_corners(const cv::Mat& gray,
                                                               const MaskSpec& mask,
                                                               const DetectorOptions& options) {
  const double scale = coarse_scale(gray, options);
  const cv::Size size(mask.cols, mask.rows);
  std::vector<cv::Point2f> corners;
  CoarseCorners out;
  bool found = false;
  try {
    cv::Mat coarse = gray;
    if (scale < 1.0) cv::resize(gray, coarse, cv::Size(), scale, scale, cv::INTER_AREA);
    found = run_finders(coarse, size, &corners, &out.finder);
  } catch (const cv::Exception& e) {
    return reject(mask, options, DetectionStatus::kNotFound,
                  std::string("OpenCV chessboard search failed: ") + e.what());
  }
  if (!found) {
    std::ostringstream os;
    os << "no complete chessboard with " << mask.rows << " x " << mask.cols << " inner corners";
    return reject(mask, options, DetectionStatus::kNotFound, os.str());
  }
  out.grid.h = mask.rows;
  out.grid.w = mask.cols;
  for (const auto& c : corners) {
    out.grid.p.push_back(scale < 1.0 ? search_to_full_px(c, scale) : cv::Point2d(c.x, c.y));
  }
  return out;
}

}  // namespace handeye::vision::detail
