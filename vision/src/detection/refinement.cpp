#include "refinement.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

namespace handeye::vision::detail {

namespace {

/// A square window of pixels around a centre, clamped to the image.
struct Window {
  int u0, u1, v0, v1;
};

Window window_at(const cv::Mat& gray, cv::Point2d c, double radius_px) {
  return {std::max(0, static_cast<int>(std::floor(c.x - radius_px))),
          std::min(gray.cols - 1, static_cast<int>(std::ceil(c.x + radius_px))),
          std::max(0, static_cast<int>(std::floor(c.y - radius_px))),
          std::min(gray.rows - 1, static_cast<int>(std::ceil(c.y + radius_px)))};
}

/// The background plane a + b dx + c dy (least squares over the ring between window_px - ring_px
/// and window_px from c) and the dot level (median of the core, within radius_px / 2). False when
/// either cannot be computed.
bool background_and_level(const cv::Mat& gray, const Window& win, cv::Point2d c, double radius_px,
                          double window_px, double ring_px, cv::Vec3d* plane, double* level) {
  cv::Matx33d ata = cv::Matx33d::zeros();
  cv::Vec3d atb(0, 0, 0);
  std::vector<double> core;
  const double w2 = window_px * window_px;
  const double ring_in2 = (window_px - ring_px) * (window_px - ring_px);
  const double core2 = 0.25 * radius_px * radius_px;
  for (int v = win.v0; v <= win.v1; ++v) {
    const auto* row = gray.ptr<std::uint8_t>(v);
    for (int u = win.u0; u <= win.u1; ++u) {
      const double dx = u - c.x;
      const double dy = v - c.y;
      const double d2 = dx * dx + dy * dy;
      const double val = row[u];
      if (d2 <= w2 && d2 >= ring_in2) {
        const cv::Vec3d a(1.0, dx, dy);
        ata += a * a.t();
        atb += a * val;
      } else if (d2 <= core2) {
        core.push_back(val);
      }
    }
  }
  if (core.empty() || cv::determinant(ata) <= 1e-9) return false;
  *plane = ata.solve(atb, cv::DECOMP_CHOLESKY);
  std::nth_element(core.begin(), core.begin() + static_cast<long>(core.size() / 2), core.end());
  *level = core[core.size() / 2];
  return true;
}

/// Sums of the clamped "dot fraction" weights and their first moments about c over the disc of
/// window_px; false when the contrast to the background drops under 4 grey levels anywhere.
bool weighted_moments(const cv::Mat& gray, const Window& win, cv::Point2d c, double window_px,
                      const cv::Vec3d& bg, double fg, bool dark, cv::Vec3d* sums) {
  const double w2 = window_px * window_px;
  double sw = 0.0;
  double su = 0.0;
  double sv = 0.0;
  for (int v = win.v0; v <= win.v1; ++v) {
    const auto* row = gray.ptr<std::uint8_t>(v);
    for (int u = win.u0; u <= win.u1; ++u) {
      const double dx = u - c.x;
      const double dy = v - c.y;
      if (dx * dx + dy * dy > w2) continue;
      const double b = bg[0] + bg[1] * dx + bg[2] * dy;
      const double contrast = dark ? b - fg : fg - b;
      if (contrast < 4.0) return false;
      const double frac = (dark ? b - row[u] : row[u] - b) / contrast;
      const double w = std::clamp(frac, 0.0, 1.0);
      sw += w;
      su += w * dx;
      sv += w * dy;
    }
  }
  *sums = cv::Vec3d(sw, su, sv);
  return true;
}

}  // namespace

DotEstimate refine_dot(const cv::Mat& gray, cv::Point2d start, double radius_px, double window_px,
                       bool dark) {
  DotEstimate est;
  est.centre = start;
  const double ring = std::max(1.5, 0.25 * (window_px - radius_px));
  for (int iter = 0; iter < 4; ++iter) {
    const Window win = window_at(gray, est.centre, window_px);
    if (win.u1 - win.u0 < 2 || win.v1 - win.v0 < 2) return est;
    cv::Vec3d bg;
    double fg = 0.0;
    if (!background_and_level(gray, win, est.centre, radius_px, window_px, ring, &bg, &fg)) {
      return est;
    }
    cv::Vec3d sums;
    if (!weighted_moments(gray, win, est.centre, window_px, bg, fg, dark, &sums)) return est;
    if (sums[0] <= 0.0) return est;
    const cv::Point2d step(sums[1] / sums[0], sums[2] / sums[0]);
    est.centre += step;
    est.area_px = sums[0];
    est.valid = true;
    if (cv::norm(step) < 1e-4) break;
  }
  return est;
}

std::optional<std::size_t> refine_dots(const cv::Mat& gray, IndexGrid& g,
                                       const std::vector<double>& diameters_px,
                                       double median_diameter_px, bool dark,
                                       std::vector<cv::Point2d>* refined) {
  // A window reaching halfway into the gap to the nearest neighbour.
  const double median_radius = 0.5 * median_diameter_px;
  g.area_px.assign(g.p.size(), 0.0);
  *refined = g.p;
  for (int i = 0; i < g.h; ++i) {
    for (int j = 0; j < g.w; ++j) {
      const std::size_t k = static_cast<std::size_t>(i * g.w + j);
      double spacing = 1e30;
      const std::array<std::pair<int, int>, 4> nb{{{i - 1, j}, {i + 1, j}, {i, j - 1}, {i, j + 1}}};
      for (const auto& [a, b] : nb) {
        if (a < 0 || b < 0 || a >= g.h || b >= g.w) continue;
        spacing = std::min(spacing, cv::norm(g.at(a, b) - g.p[k]));
      }
      const double radius = std::max(1.5, 0.5 * diameters_px[k]);
      const double gap = std::max(2.0, spacing - radius - median_radius);
      const double window = radius + 0.5 * gap;
      const DotEstimate e = refine_dot(gray, g.p[k], radius, window, dark);
      if (!e.valid || cv::norm(e.centre - g.p[k]) > 0.5 * radius + 1.0) return k;
      g.area_px[k] = e.area_px;
      (*refined)[k] = e.centre;
    }
  }
  return std::nullopt;
}

}  // namespace handeye::vision::detail
