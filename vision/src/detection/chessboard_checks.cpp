#include "chessboard_checks.hpp"

#include <algorithm>
#include <array>
#include <numeric>
#include <utility>
#include <vector>

namespace handeye::vision::detail {

namespace {

/// X-corner score at p with local steps ec, er: |(a + c) - (b + d)| over the four quadrants. An
/// inner chessboard corner scores about twice the square contrast; the T-junction where the outer
/// squares meet the margin scores about once the contrast.
double x_corner_score(const cv::Mat& gray, cv::Point2d p, cv::Point2d ec, cv::Point2d er) {
  double q[4] = {0, 0, 0, 0};
  const std::array<std::pair<int, int>, 4> signs{{{1, 1}, {-1, -1}, {1, -1}, {-1, 1}}};
  for (int k = 0; k < 4; ++k) {
    const cv::Point2d c = p + 0.3 * (signs[k].first * ec + signs[k].second * er);
    for (const double a : {-0.06, 0.0, 0.06}) {
      for (const double b : {-0.06, 0.0, 0.06}) q[k] += sample_bilinear(gray, c + a * ec + b * er);
    }
  }
  return std::abs((q[0] + q[1]) - (q[2] + q[3])) / 9.0;
}

/// Three quarters of the median X-corner score of the board's own inner corners; -1 when the
/// board has no corner with neighbours on every side.
double own_score_threshold(const cv::Mat& gray, const IndexGrid& g) {
  std::vector<double> own;
  for (int i = 1; i + 1 < g.h; ++i) {
    for (int j = 1; j + 1 < g.w; ++j) {
      own.push_back(x_corner_score(gray, g.at(i, j), 0.5 * (g.at(i, j + 1) - g.at(i, j - 1)),
                                   0.5 * (g.at(i + 1, j) - g.at(i - 1, j))));
    }
  }
  if (own.empty()) return -1.0;
  std::sort(own.begin(), own.end());
  return 0.75 * own[own.size() / 2];
}

}  // namespace

CellShades cell_shades(const cv::Mat& gray, const IndexGrid& g) {
  std::vector<double> even;
  std::vector<double> odd;
  std::vector<std::pair<double, int>> cells;
  for (int i = 0; i + 1 < g.h; ++i) {
    for (int j = 0; j + 1 < g.w; ++j) {
      const cv::Point2d a = g.at(i, j), b = g.at(i, j + 1), c = g.at(i + 1, j),
                        d = g.at(i + 1, j + 1);
      const cv::Point2d centre = 0.25 * (a + b + c + d);
      const cv::Point2d ec = 0.5 * ((b - a) + (d - c));
      const cv::Point2d er = 0.5 * ((c - a) + (d - b));
      double sum = 0.0;
      for (const double x : {-0.2, 0.0, 0.2}) {
        for (const double y : {-0.2, 0.0, 0.2})
          sum += sample_bilinear(gray, centre + x * ec + y * er);
      }
      const double v = sum / 9.0;
      const int parity = (i + j) & 1;
      (parity == 0 ? even : odd).push_back(v);
      cells.emplace_back(v, parity);
    }
  }
  CellShades out;
  if (even.empty() || odd.empty()) return out;
  auto mean = [](const std::vector<double>& x) {
    return std::accumulate(x.begin(), x.end(), 0.0) / static_cast<double>(x.size());
  };
  const double me = mean(even);
  const double mo = mean(odd);
  const double mid = 0.5 * (me + mo);
  const bool even_bright = me > mo;
  int wrong = 0;
  for (const auto& [v, parity] : cells) {
    if ((v > mid) != ((parity == 0) == even_bright)) ++wrong;
  }
  out.alternate = wrong * 10 <= static_cast<int>(cells.size());
  out.contrast = std::abs(me - mo);
  out.dark_parity = even_bright ? 1 : 0;
  return out;
}

bool chessboard_continues(const cv::Mat& gray, const IndexGrid& g, std::string* side) {
  const double threshold = own_score_threshold(gray, g);
  if (threshold < 0.0) return false;
  auto inside = [&](cv::Point2d p) {
    return p.x >= 1 && p.y >= 1 && p.x <= gray.cols - 2 && p.y <= gray.rows - 2;
  };
  const std::array<const char*, 4> names{"first row", "last row", "first column", "last column"};
  for (std::size_t s = 0; s < kGridSides.size(); ++s) {
    const GridSide gs = kGridSides[s];
    int hits = 0;
    int checked = 0;
    for (int k = 1; k + 1 < side_length(g, gs); ++k) {
      const auto [edge, inner] = side_point(g, gs, k);
      const cv::Point2d out_step = edge - inner;
      const cv::Point2d q = edge + out_step;
      // Step along the side from the neighbours on the side.
      const cv::Point2d along =
          0.5 * (side_point(g, gs, k + 1).first - side_point(g, gs, k - 1).first);
      if (!inside(q + 0.5 * (out_step + along)) || !inside(q - 0.5 * (out_step + along))) continue;
      ++checked;
      if (x_corner_score(gray, q, along, out_step) > threshold) ++hits;
    }
    if (checked > 0 && 2 * hits > checked) {
      *side = names[s];
      return true;
    }
  }
  return false;
}

}  // namespace handeye::vision::detail
