#include "chessboard_corners.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <vector>

namespace handeye::vision::detail {

std::variant<IndexGrid, Detection> find_chessboard_corners(const cv::Mat& gray,
                                                           const MaskSpec& mask,
                                                           const DetectorOptions& options) {
  std::vector<cv::Point2f> corners;
  const cv::Size size(mask.cols, mask.rows);
  bool found = false;
  try {
    found = cv::findChessboardCornersSB(
        gray, size, corners,
        cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_EXHAUSTIVE | cv::CALIB_CB_ACCURACY);
    if (!found) {
      found = cv::findChessboardCorners(
          gray, size, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
      if (found) {
        cv::cornerSubPix(
            gray, corners, cv::Size(5, 5), cv::Size(-1, -1),
            cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 40, 0.001));
      }
    }
  } catch (const cv::Exception& e) {
    return reject(mask, options, DetectionStatus::kNotFound,
                  std::string("OpenCV chessboard search failed: ") + e.what());
  }
  if (!found || static_cast<int>(corners.size()) != mask.point_count()) {
    std::ostringstream os;
    os << "no complete chessboard with " << mask.rows << " x " << mask.cols << " inner corners";
    return reject(mask, options, DetectionStatus::kNotFound, os.str());
  }
  IndexGrid g;
  g.h = mask.rows;
  g.w = mask.cols;
  for (const auto& c : corners) g.p.emplace_back(c.x, c.y);
  return g;
}

}  // namespace handeye::vision::detail
