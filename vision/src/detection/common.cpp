#include "common.hpp"

#include <algorithm>

namespace handeye::vision::detail {

double mean_spacing_px(const IndexGrid& g) {
  double sum = 0.0;
  int n = 0;
  for (int i = 0; i < g.h; ++i) {
    for (int j = 0; j + 1 < g.w; ++j) {
      sum += cv::norm(g.at(i, j + 1) - g.at(i, j));
      ++n;
    }
  }
  for (int i = 0; i + 1 < g.h; ++i) {
    for (int j = 0; j < g.w; ++j) {
      sum += cv::norm(g.at(i + 1, j) - g.at(i, j));
      ++n;
    }
  }
  return n > 0 ? sum / n : 0.0;
}

Detection reject(const MaskSpec& mask, const DetectorOptions& options, DetectionStatus status,
                 const std::string& why) {
  Detection d;
  d.mask = mask;
  d.status = status;
  const std::string prefix = options.image_name.empty() ? std::string() : options.image_name + ": ";
  d.reason = prefix + std::string(to_string(status)) + ": " + why;
  return d;
}

double sample_bilinear(const cv::Mat& gray, cv::Point2d p) {
  const double u = std::clamp(p.x, 0.0, gray.cols - 1.001);
  const double v = std::clamp(p.y, 0.0, gray.rows - 1.001);
  const int u0 = static_cast<int>(u);
  const int v0 = static_cast<int>(v);
  const double fu = u - u0;
  const double fv = v - v0;
  const auto* r0 = gray.ptr<std::uint8_t>(v0);
  const auto* r1 = gray.ptr<std::uint8_t>(v0 + 1);
  return (1 - fv) * ((1 - fu) * r0[u0] + fu * r0[u0 + 1]) +
         fv * ((1 - fu) * r1[u0] + fu * r1[u0 + 1]);
}

double coarse_scale(const cv::Mat& gray, const DetectorOptions& options) {
  const int max_side = std::max(gray.cols, gray.rows);
  return options.coarse_max_side_px > 0 && max_side > options.coarse_max_side_px
             ? static_cast<double>(options.coarse_max_side_px) / max_side
             : 1.0;
}

cv::Point2d search_to_full_px(cv::Point2f p, double scale) {
  return {(p.x + 0.5) / scale - 0.5, (p.y + 0.5) / scale - 0.5};
}

int side_length(const IndexGrid& g, GridSide side) {
  return side == GridSide::kFirstRow || side == GridSide::kLastRow ? g.w : g.h;
}

std::pair<cv::Point2d, cv::Point2d> side_point(const IndexGrid& g, GridSide side, int k) {
  switch (side) {
    case GridSide::kFirstRow:
      return {g.at(0, k), g.at(1, k)};
    case GridSide::kLastRow:
      return {g.at(g.h - 1, k), g.at(g.h - 2, k)};
    case GridSide::kFirstColumn:
      return {g.at(k, 0), g.at(k, 1)};
    case GridSide::kLastColumn:
      break;
  }
  return {g.at(k, g.w - 1), g.at(k, g.w - 2)};
}

}  // namespace handeye::vision::detail
