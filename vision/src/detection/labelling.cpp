#include "labelling.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <utility>

namespace handeye::vision::detail {

namespace {

/// One of the 8 symmetries of the index grid onto (row, col).
struct Labelling {
  bool transpose = false;
  bool flip_rows = false;
  bool flip_cols = false;
};

/// Index (i, j) of the detector grid that gets label (r, c).
std::pair<int, int> source_index(const Labelling& l, const IndexGrid& g, int r, int c) {
  const int rows = l.transpose ? g.w : g.h;
  const int cols = l.transpose ? g.h : g.w;
  const int a = l.flip_rows ? rows - 1 - r : r;
  const int b = l.flip_cols ? cols - 1 - c : c;
  return l.transpose ? std::pair{b, a} : std::pair{a, b};
}

cv::Point2d labelled(const Labelling& l, const IndexGrid& g, int r, int c) {
  const auto [i, j] = source_index(l, g, r, c);
  return g.at(i, j);
}

/// > 0 when the labelling is right-handed as seen from the camera (x to y clockwise in the image,
/// whose v axis points down), i.e. the mask's z points away from the camera.
double handedness(const Labelling& l, const IndexGrid& g, int rows, int cols) {
  cv::Point2d x_dir(0, 0);
  cv::Point2d y_dir(0, 0);
  for (int r = 0; r < rows; ++r) x_dir += labelled(l, g, r, cols - 1) - labelled(l, g, r, 0);
  for (int c = 0; c < cols; ++c) y_dir += labelled(l, g, rows - 1, c) - labelled(l, g, 0, c);
  return x_dir.x * y_dir.y - x_dir.y * y_dir.x;
}

std::vector<Labelling> labellings_fitting(const IndexGrid& g, int rows, int cols) {
  std::vector<Labelling> out;
  for (int t = 0; t < 2; ++t) {
    const bool transpose = t == 1;
    const int lr = transpose ? g.w : g.h;
    const int lc = transpose ? g.h : g.w;
    if (lr != rows || lc != cols) continue;
    for (int fr = 0; fr < 2; ++fr) {
      for (int fc = 0; fc < 2; ++fc) out.push_back({transpose, fr == 1, fc == 1});
    }
  }
  return out;
}

std::vector<Labelling> right_handed_labellings(const IndexGrid& g, const MaskSpec& mask) {
  std::vector<Labelling> out;
  for (const Labelling& l : labellings_fitting(g, mask.rows, mask.cols)) {
    if (handedness(l, g, mask.rows, mask.cols) > 0.0) out.push_back(l);
  }
  return out;
}

Detection accept(const MaskSpec& mask, const IndexGrid& g, const Labelling& l) {
  Detection d;
  d.mask = mask;
  d.status = DetectionStatus::kOk;
  d.points.reserve(static_cast<std::size_t>(mask.point_count()));
  for (int r = 0; r < mask.rows; ++r) {
    for (int c = 0; c < mask.cols; ++c) {
      const auto [i, j] = source_index(l, g, r, c);
      const cv::Point2d p = g.at(i, j);
      const double area =
          g.area_px.empty() ? 0.0 : g.area_px[static_cast<std::size_t>(i * g.w + j)];
      d.points.push_back({r, c, p.x, p.y, 2.0 * std::sqrt(area / M_PI)});
    }
  }
  return d;
}

/// Index of the corner dot with the largest area (0: (0, 0), 1: (0, w-1), 2: (h-1, 0), 3: last).
std::pair<int, int> largest_corner(const IndexGrid& g, double* area) {
  const std::array<std::pair<int, int>, 4> corners{
      {{0, 0}, {0, g.w - 1}, {g.h - 1, 0}, {g.h - 1, g.w - 1}}};
  std::pair<int, int> best{-1, -1};
  *area = 0.0;
  for (const auto& [i, j] : corners) {
    const double a = g.area_px[static_cast<std::size_t>(i * g.w + j)];
    if (a > *area) {
      *area = a;
      best = {i, j};
    }
  }
  return best;
}

}  // namespace

Detection label_symmetric(const IndexGrid& g, const MaskSpec& mask,
                          const DetectorOptions& options) {
  std::vector<std::pair<double, Labelling>> candidates;
  for (const Labelling& l : right_handed_labellings(g, mask)) {
    candidates.emplace_back(cv::norm(labelled(l, g, 0, 0)), l);
  }
  if (candidates.empty()) {
    return reject(mask, options, DetectionStatus::kNotFound,
                  "internal: no right-handed labelling of the found grid");
  }
  std::sort(candidates.begin(), candidates.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  const double margin = 0.5 * mean_spacing_px(g);
  if (candidates.size() > 1 && candidates[1].first - candidates[0].first < margin) {
    std::ostringstream os;
    os << "two corners of the symmetric " << to_string(mask.type)
       << " are about equally near the image's top-left (" << candidates[0].first << " and "
       << candidates[1].first << " px, margin " << margin
       << " px): the origin would be a guess; turn the mask or the camera";
    return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
  }
  Detection d = accept(mask, g, candidates[0].second);
  d.ambiguous_orientation = true;
  return d;
}

Detection label_modified(const IndexGrid& g, const MaskSpec& mask, const DetectorOptions& options) {
  std::vector<double> sorted = g.area_px;
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted[sorted.size() / 2];
  double big_area = 0.0;
  const auto [bi, bj] = largest_corner(g, &big_area);
  const double kBigRatio = 1.6;
  if (!(median > 0.0) || big_area < kBigRatio * median) {
    std::ostringstream os;
    os << "no corner dot is distinctly larger (largest corner dot " << big_area
       << " px^2, median dot " << median << " px^2, need x" << kBigRatio
       << "): cannot tell the origin of the modified circle grid";
    return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
  }
  // Any other dot as large makes the origin doubtful (an occlusion, a blot, a merged blob).
  const auto big_index = static_cast<std::size_t>(bi * g.w + bj);
  for (std::size_t k = 0; k < g.area_px.size(); ++k) {
    if (k != big_index && g.area_px[k] > 0.5 * (big_area + median)) {
      std::ostringstream os;
      os << "more than one large dot (dot " << k << " of the grid: " << g.area_px[k]
         << " px^2, origin candidate " << big_area << " px^2)";
      return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
    }
  }
  bool have_left_handed = false;
  for (const Labelling& l : labellings_fitting(g, mask.rows, mask.cols)) {
    if (source_index(l, g, 0, 0) != std::pair{bi, bj}) continue;
    if (handedness(l, g, mask.rows, mask.cols) > 0.0) return accept(mask, g, l);
    have_left_handed = true;
  }
  if (have_left_handed) {
    return reject(mask, options, DetectionStatus::kMirrored,
                  "with the larger dot as (0, 0) and rows along y the grid is left-handed: the "
                  "image is mirrored or the mask is seen from behind");
  }
  return reject(mask, options, DetectionStatus::kNotFound, "internal: no labelling fits");
}

bool colour_fixes_orientation(const MaskSpec& mask) {
  return mask.type == MaskType::kChessboard && (mask.rows + mask.cols) % 2 == 1;
}

Detection label_by_colour(const IndexGrid& g, const MaskSpec& mask, int dark_parity,
                          const DetectorOptions& options) {
  std::vector<Labelling> dark_origin;
  for (const Labelling& l : right_handed_labellings(g, mask)) {
    const auto [i0, j0] = source_index(l, g, 0, 0);
    const auto [i1, j1] = source_index(l, g, 1, 1);
    const int cell_parity = (std::min(i0, i1) + std::min(j0, j1)) & 1;
    if (cell_parity == dark_parity) dark_origin.push_back(l);
  }
  if (dark_origin.size() != 1) {
    std::ostringstream os;
    os << "internal: " << dark_origin.size()
       << " right-handed labellings of the chessboard have a dark square at (0, 0)";
    return reject(mask, options, DetectionStatus::kNotFound, os.str());
  }
  return accept(mask, g, dark_origin.front());
}

}  // namespace handeye::vision::detail
