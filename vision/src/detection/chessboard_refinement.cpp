#include "chessboard_refinement.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace handeye::vision::detail {

void refine_corners(const cv::Mat& gray, IndexGrid& g) {
  const double spacing = mean_spacing_px(g);
  const int half = std::clamp(static_cast<int>(std::lround(0.3 * spacing)), 2, 12);
  std::vector<cv::Point2f> corners(g.p.begin(), g.p.end());
  std::vector<cv::Point2f> refined = corners;
  cv::cornerSubPix(gray, refined, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
  for (std::size_t k = 0; k < refined.size(); ++k) {
    if (cv::norm(refined[k] - corners[k]) < 0.25 * spacing) {
      g.p[k] = cv::Point2d(refined[k].x, refined[k].y);
    }
  }
}

}  // namespace handeye::vision::detail
