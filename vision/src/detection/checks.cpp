#include "checks.hpp"

#include <algorithm>
#include <array>
#include <optional>
#include <utility>

namespace handeye::vision::detail {

namespace {

/// The component-wise median of points.
cv::Point2d median_point(const std::vector<cv::Point2d>& est) {
  std::vector<double> xs;
  std::vector<double> ys;
  for (const auto& e : est) {
    xs.push_back(e.x);
    ys.push_back(e.y);
  }
  std::sort(xs.begin(), xs.end());
  std::sort(ys.begin(), ys.end());
  const std::size_t m = xs.size() / 2;
  return xs.size() % 2 == 1 ? cv::Point2d(xs[m], ys[m])
                            : cv::Point2d(0.5 * (xs[m - 1] + xs[m]), 0.5 * (ys[m - 1] + ys[m]));
}

/// Estimates of point (i, j) from its neighbours along rows and columns: midpoints of the two
/// neighbours either side, and linear extrapolations from two neighbours on one side. The spacings
/// those neighbours imply are summed into *spacing_sum, *spacing_count of them.
std::vector<cv::Point2d> neighbour_estimates(const std::vector<cv::Point2d>& q, int h, int w, int i,
                                             int j, double* spacing_sum, int* spacing_count) {
  auto at = [&](int a, int b) { return q[static_cast<std::size_t>(a * w + b)]; };
  auto inside = [&](int a, int b) { return a >= 0 && b >= 0 && a < h && b < w; };
  std::vector<cv::Point2d> est;
  double sum = 0.0;
  int n = 0;
  const std::array<std::pair<int, int>, 2> dirs{{{1, 0}, {0, 1}}};
  for (const auto& [di, dj] : dirs) {
    if (inside(i - di, j - dj) && inside(i + di, j + dj)) {
      est.push_back(0.5 * (at(i - di, j - dj) + at(i + di, j + dj)));
      sum += 0.5 * cv::norm(at(i + di, j + dj) - at(i - di, j - dj));
      ++n;
    }
    for (const int sgn : {-1, 1}) {
      if (inside(i + sgn * di, j + sgn * dj) && inside(i + 2 * sgn * di, j + 2 * sgn * dj)) {
        const cv::Point2d a = at(i + sgn * di, j + sgn * dj);
        const cv::Point2d b = at(i + 2 * sgn * di, j + 2 * sgn * dj);
        est.push_back(2.0 * a - b);
        sum += cv::norm(a - b);
        ++n;
      }
    }
  }
  *spacing_sum = sum;
  *spacing_count = n;
  return est;
}

}  // namespace

bool lattice_prediction(const std::vector<cv::Point2d>& q, int h, int w, int i, int j,
                        cv::Point2d* prediction, double* tolerance_px) {
  double spacing = 0.0;
  int n_spacing = 0;
  const std::vector<cv::Point2d> est = neighbour_estimates(q, h, w, i, j, &spacing, &n_spacing);
  if (est.size() < 2 || n_spacing == 0) return false;
  *prediction = median_point(est);
  *tolerance_px = 0.2 * spacing / n_spacing;
  return true;
}

int repair_outliers(std::vector<cv::Point2d>& p, int h, int w) {
  const std::vector<cv::Point2d> q = p;
  int replaced = 0;
  for (int i = 0; i < h; ++i) {
    for (int j = 0; j < w; ++j) {
      cv::Point2d median;
      double tolerance = 0.0;
      if (!lattice_prediction(q, h, w, i, j, &median, &tolerance)) continue;
      const std::size_t k = static_cast<std::size_t>(i * w + j);
      if (cv::norm(q[k] - median) > tolerance) {
        p[k] = median;
        ++replaced;
      }
    }
  }
  return replaced;
}

int repair_worst_outliers(std::vector<cv::Point2d>& p, int h, int w, int max_repairs) {
  for (int repaired = 0;; ++repaired) {
    double worst_ratio = 1.0;
    std::optional<std::size_t> worst;
    cv::Point2d worst_prediction;
    for (int i = 0; i < h; ++i) {
      for (int j = 0; j < w; ++j) {
        cv::Point2d prediction;
        double tolerance = 0.0;
        if (!lattice_prediction(p, h, w, i, j, &prediction, &tolerance)) continue;
        const std::size_t k = static_cast<std::size_t>(i * w + j);
        const double ratio = cv::norm(p[k] - prediction) / tolerance;
        if (ratio > worst_ratio) {
          worst_ratio = ratio;
          worst = k;
          worst_prediction = prediction;
        }
      }
    }
    if (!worst || repaired == max_repairs) return worst ? repaired + 1 : repaired;
    p[*worst] = worst_prediction;
  }
}

std::optional<std::size_t> first_lattice_outlier(const std::vector<cv::Point2d>& p, int h, int w) {
  for (int i = 0; i < h; ++i) {
    for (int j = 0; j < w; ++j) {
      cv::Point2d median;
      double tolerance = 0.0;
      if (!lattice_prediction(p, h, w, i, j, &median, &tolerance)) continue;
      const std::size_t k = static_cast<std::size_t>(i * w + j);
      if (cv::norm(p[k] - median) > tolerance) return k;
    }
  }
  return std::nullopt;
}

bool grid_continues(const IndexGrid& g, const std::vector<cv::KeyPoint>& blobs,
                    double median_diameter_px, std::string* side) {
  auto blob_near = [&](cv::Point2d p, double tol) {
    for (const auto& kp : blobs) {
      if (kp.size < 0.5 * median_diameter_px || kp.size > 2.0 * median_diameter_px) continue;
      if (cv::norm(cv::Point2d(kp.pt.x, kp.pt.y) - p) < tol) return true;
    }
    return false;
  };
  const std::array<const char*, 4> names{"first detector row", "last detector row",
                                         "first detector column", "last detector column"};
  for (std::size_t s = 0; s < kGridSides.size(); ++s) {
    const int n = side_length(g, kGridSides[s]);
    int hits = 0;
    for (int k = 0; k < n; ++k) {
      const auto [edge, inner] = side_point(g, kGridSides[s], k);
      if (blob_near(2.0 * edge - inner, 0.3 * cv::norm(edge - inner))) ++hits;
    }
    if (2 * hits >= n) {
      *side = names[s];
      return true;
    }
  }
  return false;
}

}  // namespace handeye::vision::detail
