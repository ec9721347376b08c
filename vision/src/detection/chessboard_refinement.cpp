#include "chessboard_refinement.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <utility>
#include <vector>

namespace handeye::vision::detail {

namespace {

constexpr int kParams = 10;  // qx, qy, a1x, a1y, a2x, a2y, m, h, gx, gy
using Params = Eigen::Matrix<double, kParams, 1>;
using Normal = Eigen::Matrix<double, kParams, kParams>;
/// The smooth step: the (3, 2) Pade approximant of tanh, t (27 + t^2) / (27 + 9 t^2), with t
/// clamped to [-3, 3], where it reaches +-1 with zero slope. *ds is its derivative.
inline void smooth_step(double t, double* s, double* ds) {
  t = std::clamp(t, -3.0, 3.0);
  const double t2 = t * t;
  const double num = t * (27.0 + t2);
  const double den = 27.0 + 9.0 * t2;
  *s = num / den;
  *ds = ((27.0 + 3.0 * t2) * den - 18.0 * t * num) / (den * den);
}

/// The pixels of a disc: offsets from its centre and smoothed grey values.
struct Disc {
  cv::Point2d centre;
  std::vector<double> dx, dy, grey;
};

/// False when the disc does not lie inside the smoothed area's valid part, or holds fewer than 20
/// pixels.
bool take_disc(const SmoothedArea& smooth, cv::Point2d c, double radius_px, Disc* disc) {
  const int u0 = static_cast<int>(std::floor(c.x - radius_px));
  const int u1 = static_cast<int>(std::ceil(c.x + radius_px));
  const int v0 = static_cast<int>(std::floor(c.y - radius_px));
  const int v1 = static_cast<int>(std::ceil(c.y + radius_px));
  const cv::Rect& valid = smooth.valid;
  if (u0 < valid.x || v0 < valid.y || u1 >= valid.br().x || v1 >= valid.br().y) return false;
  disc->centre = c;
  disc->dx.clear();
  disc->dy.clear();
  disc->grey.clear();
  const double r2 = radius_px * radius_px;
  for (int v = v0; v <= v1; ++v) {
    const float* row = smooth.image.ptr<float>(v - smooth.origin.y) - smooth.origin.x;
    for (int u = u0; u <= u1; ++u) {
      const double x = u - c.x;
      const double y = v - c.y;
      if (x * x + y * y > r2) continue;
      disc->dx.push_back(x);
      disc->dy.push_back(y);
      disc->grey.push_back(row[u]);
    }
  }
  return disc->dx.size() >= 20;
}

/// Sum of squared residuals of the model with parameters p (q relative to the disc's centre);
/// the Gauss-Newton normal equations J^T J and J^T r when H and g are given.
double evaluate(const Disc& d, const Params& p, Normal* H, Params* g) {
  double cost = 0.0;
  std::array<double, kParams*(kParams + 1) / 2> upper{};  // J^T J, upper triangle, row by row
  std::array<double, kParams> jtr{};
  for (std::size_t k = 0; k < d.dx.size(); ++k) {
    const double x = d.dx[k] - p[0];
    const double y = d.dy[k] - p[1];
    double s1, d1, s2, d2;
    smooth_step(p[2] * x + p[3] * y, &s1, &d1);
    smooth_step(p[4] * x + p[5] * y, &s2, &d2);
    const double r = p[6] + p[7] * s1 * s2 + p[8] * x + p[9] * y - d.grey[k];
    cost += r * r;
    if (H == nullptr) continue;
    const double a = p[7] * d1 * s2;  // d model / d (a1 . (p - q))
    const double c = p[7] * s1 * d2;  // d model / d (a2 . (p - q))
    const std::array<double, kParams> J{-(a * p[2] + c * p[4]) - p[8],
                                        -(a * p[3] + c * p[5]) - p[9],
                                        a * x,
                                        a * y,
                                        c * x,
                                        c * y,
                                        1.0,
                                        s1 * s2,
                                        x,
                                        y};
    std::size_t t = 0;
    for (std::size_t i = 0; i < kParams; ++i) {
      jtr[i] += J[i] * r;
      for (std::size_t j = i; j < kParams; ++j) upper[t++] += J[i] * J[j];
    }
  }
  if (H != nullptr) {
    std::size_t t = 0;
    for (int i = 0; i < kParams; ++i) {
      (*g)[i] = jtr[static_cast<std::size_t>(i)];
      for (int j = i; j < kParams; ++j) (*H)(i, j) = (*H)(j, i) = upper[t++];
    }
  }
  return cost;
}

/// The linear parameters (m, h, gx, gy) for the q and edge normals in p, by least squares; returns
/// the cost.
double fit_linear(const Disc& d, Params* p) {
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Vector4d atb = Eigen::Vector4d::Zero();
  double btb = 0.0;
  for (std::size_t k = 0; k < d.dx.size(); ++k) {
    const double x = d.dx[k] - (*p)[0];
    const double y = d.dy[k] - (*p)[1];
    double s1, s2, unused;
    smooth_step((*p)[2] * x + (*p)[3] * y, &s1, &unused);
    smooth_step((*p)[4] * x + (*p)[5] * y, &s2, &unused);
    const Eigen::Vector4d f(1.0, s1 * s2, x, y);
    ata.selfadjointView<Eigen::Upper>().rankUpdate(f);
    atb += f * d.grey[k];
    btb += d.grey[k] * d.grey[k];
  }
  const Eigen::LDLT<Eigen::Matrix4d> ldlt(ata.selfadjointView<Eigen::Upper>());
  if (ldlt.info() != Eigen::Success) return HUGE_VAL;
  const Eigen::Vector4d lin = ldlt.solve(atb);
  p->tail<4>() = lin;
  return btb - lin.dot(atb);  // the residual sum of squares at the least-squares solution
}

/// The starting parameters at q = the disc's centre: edge normals from the grid steps, the blur
/// width among a few candidates by the linear fit's cost (the smoothing makes it at least 1.2 px).
Params initial_params(const Disc& d, cv::Point2d step_col, cv::Point2d step_row) {
  const cv::Point2d n1 = cv::Point2d(-step_col.y, step_col.x) * (1.0 / cv::norm(step_col));
  const cv::Point2d n2 = cv::Point2d(-step_row.y, step_row.x) * (1.0 / cv::norm(step_row));
  Params best = Params::Zero();
  double best_cost = HUGE_VAL;
  for (const double width : {1.3, 2.2, 3.6}) {
    Params p;
    p << 0.0, 0.0, n1.x / width, n1.y / width, n2.x / width, n2.y / width, 0.0, 0.0, 0.0, 0.0;
    const double cost = fit_linear(d, &p);
    if (cost < best_cost) {
      best_cost = cost;
      best = p;
    }
  }
  return best;
}

/// Levenberg-Marquardt from p; false when it does not converge (a corner step under 1e-3 px).
bool levenberg_marquardt(const Disc& d, Params* p) {
  Normal H;
  Params g;
  double cost = evaluate(d, *p, &H, &g);
  double lambda = 1e-4;
  for (int pass = 0; pass < 30; ++pass) {
    Normal damped = H;
    damped.diagonal() *= 1.0 + lambda;
    const Eigen::LDLT<Normal> ldlt(damped);
    if (ldlt.info() != Eigen::Success) return false;
    const Params step = -ldlt.solve(g);
    const Params trial = *p + step;
    Normal H_trial;
    Params g_trial;
    const double trial_cost = evaluate(d, trial, &H_trial, &g_trial);
    if (trial_cost < cost) {
      *p = trial;
      H = H_trial;
      g = g_trial;
      cost = trial_cost;
      lambda = std::max(1e-7, 0.3 * lambda);
      if (std::hypot(step[0], step[1]) < 1e-3) return true;
    } else {
      lambda *= 10.0;
      if (lambda > 1e4) return std::hypot(step[0], step[1]) < 1e-2;
    }
  }
  return false;
}

/// A fit that ended like a chessboard corner: contrast of 8 grey levels or more, edge widths
/// inside the disc, edges not near parallel.
bool plausible(const Params& p, double radius_px) {
  const double w1 = 1.0 / std::hypot(p[2], p[3]);
  const double w2 = 1.0 / std::hypot(p[4], p[5]);
  const double sine = std::abs(p[2] * p[5] - p[3] * p[4]) * w1 * w2;
  return std::abs(p[7]) >= 4.0 && w1 > 0.1 && w2 > 0.1 && w1 < 0.5 * radius_px &&
         w2 < 0.5 * radius_px && sine > 0.3;
}

/// The local steps to the next column and row at (i, j), and the shortest neighbour distance.
void local_steps(const IndexGrid& g, int i, int j, cv::Point2d* col, cv::Point2d* row,
                 double* shortest) {
  const int j0 = std::max(j - 1, 0), j1 = std::min(j + 1, g.w - 1);
  const int i0 = std::max(i - 1, 0), i1 = std::min(i + 1, g.h - 1);
  *col = (g.at(i, j1) - g.at(i, j0)) * (1.0 / (j1 - j0));
  *row = (g.at(i1, j) - g.at(i0, j)) * (1.0 / (i1 - i0));
  *shortest = HUGE_VAL;
  for (const auto& [a, b] :
       {std::pair{i, j0}, std::pair{i, j1}, std::pair{i0, j}, std::pair{i1, j}}) {
    if (a != i || b != j) *shortest = std::min(*shortest, cv::norm(g.at(a, b) - g.at(i, j)));
  }
}

/// cornerSubPix on every corner from its coarse position, with a window about a third of a
/// square; a corner it moves by a quarter square or more keeps the coarse position.
void corner_sub_pix(const cv::Mat& gray, IndexGrid& g) {
  const double spacing = mean_spacing_px(g);
  const int half = std::clamp(static_cast<int>(std::lround(0.3 * spacing)), 2, 12);
  const std::vector<cv::Point2f> start(g.p.begin(), g.p.end());
  std::vector<cv::Point2f> refined = start;
  cv::cornerSubPix(gray, refined, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 30, 1e-3));
  for (std::size_t k = 0; k < refined.size(); ++k) {
    if (cv::norm(refined[k] - start[k]) < 0.25 * spacing) g.p[k] = refined[k];
  }
}

}  // namespace

SmoothedArea smooth_area(const cv::Mat& gray, const std::vector<cv::Point2d>& points,
                         double margin_px) {
  // The 1 px Gaussian's kernel reaches 4 px: pixels that near the computed area's edge see its
  // replicated border, so they are not valid.
  constexpr int kBorder = 5;
  cv::Rect area = cv::boundingRect(std::vector<cv::Point2f>(points.begin(), points.end()));
  const int grow = static_cast<int>(std::ceil(margin_px)) + 2 * kBorder;
  area = cv::Rect(area.x - grow, area.y - grow, area.width + 2 * grow, area.height + 2 * grow) &
         cv::Rect(0, 0, gray.cols, gray.rows);
  SmoothedArea out;
  out.origin = area.tl();
  gray(area).convertTo(out.image, CV_32F);
  cv::GaussianBlur(out.image, out.image, cv::Size(0, 0), kSmoothingSigmaPx, kSmoothingSigmaPx,
                   cv::BORDER_REPLICATE);
  out.valid = cv::Rect(area.x + kBorder, area.y + kBorder, std::max(0, area.width - 2 * kBorder),
                       std::max(0, area.height - 2 * kBorder));
  return out;
}

CornerFit fit_x_corner(const SmoothedArea& smooth, cv::Point2d start, cv::Point2d step_col,
                       cv::Point2d step_row, double radius_px) {
  CornerFit out{start, false};
  Disc disc;
  if (!take_disc(smooth, start, radius_px, &disc)) return out;
  Params p = initial_params(disc, step_col, step_row);
  for (int round = 0; round < 2; ++round) {
    if (!levenberg_marquardt(disc, &p)) return out;
    const cv::Point2d q = disc.centre + cv::Point2d(p[0], p[1]);
    if (cv::norm(q - start) > kMaxFitShiftPx || !plausible(p, radius_px)) return out;
    out.corner = q;
    // Once more on a disc centred on q, unless it is centred within a quarter pixel already.
    if (round == 1 || std::hypot(p[0], p[1]) < 0.25 || !take_disc(smooth, q, radius_px, &disc)) {
      break;
    }
    p[0] = 0.0;
    p[1] = 0.0;
  }
  out.ok = true;
  return out;
}

void refine_corners(const cv::Mat& gray, IndexGrid& g) {
  corner_sub_pix(gray, g);
  const IndexGrid start = g;
  const SmoothedArea smooth = smooth_area(gray, g.p, kMaxFitRadiusPx);
  // Each corner writes its own slot of g.p and reads only `start` and `smooth`.
  const auto fit_range = [&](const cv::Range& range) {
    for (int k = range.start; k < range.end; ++k) {
      cv::Point2d col, row;
      double shortest = 0.0;
      local_steps(start, k / g.w, k % g.w, &col, &row, &shortest);
      const double radius = std::min(kMaxFitRadiusPx, 0.35 * shortest);
      const auto index = static_cast<std::size_t>(k);
      const CornerFit fit = fit_x_corner(smooth, start.p[index], col, row, radius);
      if (fit.ok) g.p[index] = fit.corner;
    }
  };
#ifdef HANDEYE_VISION_SERIAL
  fit_range(cv::Range(0, g.h * g.w));
#else
  cv::parallel_for_(cv::Range(0, g.h * g.w), fit_range);
#endif
}

}  // namespace handeye::vision::detail
