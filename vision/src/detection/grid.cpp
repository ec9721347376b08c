#include "grid.hpp"

#include <algorithm>
#include <array>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <utility>

namespace handeye::vision::detail {

namespace {

enum class GrowResult { kFound, kLarger, kIncomplete };

/// Grows a lattice from a seed blob: each cell predicts its neighbours (linear extrapolation when
/// the cell behind is known, the local basis otherwise) and takes the nearest free blob within
/// 0.3 of the local spacing.
class LatticeGrower {
 public:
  LatticeGrower(const std::vector<cv::Point2d>& pts, int rows, int cols)
      : pts_(pts), n_(static_cast<int>(pts.size())), span_(rows + cols + 2), side_(2 * span_ + 1) {}

  /// Grows from `seed` with the local steps e1 (along +j) and e2 (along +i). Returns false when
  /// the lattice ran past +-span cells (far larger than any mask of this size).
  bool grow(int seed, cv::Point2d e1, cv::Point2d e2);
  [[nodiscard]] int grown() const { return static_cast<int>(queue_.size()); }
  [[nodiscard]] int height() const { return imax_ - imin_ + 1; }
  [[nodiscard]] int width() const { return jmax_ - jmin_ + 1; }
  /// The grown points, row-major over the bounding rectangle (which must be full).
  [[nodiscard]] std::vector<cv::Point2d> points() const;

 private:
  struct Cell {
    int point = -1;
    cv::Point2d ec, er;  // local steps along +j and +i
  };
  Cell& cell(int i, int j) {
    return cells_[static_cast<std::size_t>((i + span_) * side_ + (j + span_))];
  }
  [[nodiscard]] const Cell& cell(int i, int j) const {
    return cells_[static_cast<std::size_t>((i + span_) * side_ + (j + span_))];
  }
  [[nodiscard]] const cv::Point2d& pt(int k) const { return pts_[static_cast<std::size_t>(k)]; }
  /// The nearest free blob within tol of pred, or -1.
  int nearest_free(cv::Point2d pred, double tol) const;
  /// Tries to fill the neighbour (i + di, j + dj) of the grown cell (i, j).
  void extend(int i, int j, int di, int dj);

  const std::vector<cv::Point2d>& pts_;
  int n_;
  int span_;  // cell offsets from the seed stay within +-span
  int side_;
  std::vector<Cell> cells_;
  std::vector<char> used_;
  std::vector<std::pair<int, int>> queue_;
  int imin_ = 0, imax_ = 0, jmin_ = 0, jmax_ = 0;
};

bool LatticeGrower::grow(int seed, cv::Point2d e1, cv::Point2d e2) {
  cells_.assign(static_cast<std::size_t>(side_ * side_), Cell{});
  used_.assign(static_cast<std::size_t>(n_), 0);
  queue_.assign(1, {0, 0});
  cell(0, 0) = {seed, e1, e2};
  used_[static_cast<std::size_t>(seed)] = 1;
  imin_ = imax_ = jmin_ = jmax_ = 0;
  const std::array<std::pair<int, int>, 4> dirs{{{0, 1}, {0, -1}, {1, 0}, {-1, 0}}};
  for (std::size_t q = 0; q < queue_.size(); ++q) {
    const auto [i, j] = queue_[q];
    for (const auto& [di, dj] : dirs) {
      if (std::abs(i + di) >= span_ || std::abs(j + dj) >= span_) return false;
      if (cell(i + di, j + dj).point < 0) extend(i, j, di, dj);
    }
  }
  return true;
}

int LatticeGrower::nearest_free(cv::Point2d pred, double tol) const {
  int best = -1;
  double best_d = tol;
  for (int k = 0; k < n_; ++k) {
    if (used_[static_cast<std::size_t>(k)] != 0) continue;
    const double d = cv::norm(pt(k) - pred);
    if (d < best_d) {
      best_d = d;
      best = k;
    }
  }
  return best;
}

void LatticeGrower::extend(int i, int j, int di, int dj) {
  const Cell c = cell(i, j);
  const cv::Point2d p = pt(c.point);
  const cv::Point2d step = dj != 0 ? dj * c.ec : di * c.er;
  cv::Point2d pred = p + step;
  if (std::abs(i - di) < span_ && std::abs(j - dj) < span_ && cell(i - di, j - dj).point >= 0) {
    pred = 2.0 * p - pt(cell(i - di, j - dj).point);
  }
  const int best = nearest_free(pred, 0.3 * std::min(cv::norm(c.ec), cv::norm(c.er)));
  if (best < 0) return;
  used_[static_cast<std::size_t>(best)] = 1;
  const cv::Point2d actual = pt(best) - p;
  Cell nc{best, c.ec, c.er};
  if (dj != 0) {
    nc.ec = dj * actual;
  } else {
    nc.er = di * actual;
  }
  const int ni = i + di;
  const int nj = j + dj;
  cell(ni, nj) = nc;
  queue_.emplace_back(ni, nj);
  imin_ = std::min(imin_, ni);
  imax_ = std::max(imax_, ni);
  jmin_ = std::min(jmin_, nj);
  jmax_ = std::max(jmax_, nj);
}

std::vector<cv::Point2d> LatticeGrower::points() const {
  std::vector<cv::Point2d> out;
  for (int i = imin_; i <= imax_; ++i) {
    for (int j = jmin_; j <= jmax_; ++j) out.push_back(pt(cell(i, j).point));
  }
  return out;
}

/// Blob indices by distance from the centroid of all blobs (seeds near the middle first).
std::vector<int> seeds_from_centre(const std::vector<cv::Point2d>& pts) {
  const int n = static_cast<int>(pts.size());
  cv::Point2d centroid(0, 0);
  for (const auto& p : pts) centroid += p;
  centroid *= 1.0 / n;
  std::vector<int> seeds(static_cast<std::size_t>(n));
  std::iota(seeds.begin(), seeds.end(), 0);
  std::sort(seeds.begin(), seeds.end(), [&](int a, int b) {
    return cv::norm(pts[static_cast<std::size_t>(a)] - centroid) <
           cv::norm(pts[static_cast<std::size_t>(b)] - centroid);
  });
  return seeds;
}

/// Local basis at a seed: the nearest blob, then the nearest one off that direction (within twice
/// the first's distance). False when there is none.
bool local_basis(const std::vector<cv::Point2d>& pts, int seed, cv::Point2d* e1, cv::Point2d* e2) {
  const int n = static_cast<int>(pts.size());
  const cv::Point2d ps = pts[static_cast<std::size_t>(seed)];
  std::vector<int> order(static_cast<std::size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  std::partial_sort(order.begin(), order.begin() + std::min(n, 9), order.end(), [&](int a, int b) {
    return cv::norm(pts[static_cast<std::size_t>(a)] - ps) <
           cv::norm(pts[static_cast<std::size_t>(b)] - ps);
  });
  *e1 = pts[static_cast<std::size_t>(order[1])] - ps;
  *e2 = cv::Point2d(0, 0);
  for (int k = 2; k < std::min(n, 9); ++k) {
    const cv::Point2d d = pts[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])] - ps;
    const double cosang = std::abs(d.dot(*e1)) / (cv::norm(d) * cv::norm(*e1) + 1e-12);
    if (cosang < 0.5 && cv::norm(d) < 2.0 * cv::norm(*e1)) {
      *e2 = d;
      break;
    }
  }
  return cv::norm(*e2) != 0.0;
}

/// Our grower from up to 8 seeds near the centre: kFound when the grown cells fill exactly a
/// rows x cols (or cols x rows) rectangle; kLarger when a lattice of at least the mask's point
/// count is bigger than the mask in either direction.
GrowResult grow_lattice(const std::vector<cv::Point2d>& pts, int rows, int cols, int* out_h,
                        int* out_w, std::vector<cv::Point2d>* out) {
  const int n = static_cast<int>(pts.size());
  if (n < rows * cols || n < 3) return GrowResult::kIncomplete;
  const std::vector<int> seeds = seeds_from_centre(pts);
  LatticeGrower grower(pts, rows, cols);
  GrowResult worst = GrowResult::kIncomplete;
  for (int attempt = 0; attempt < std::min(n, 8); ++attempt) {
    const int seed = seeds[static_cast<std::size_t>(attempt)];
    cv::Point2d e1, e2;
    if (!local_basis(pts, seed, &e1, &e2)) continue;
    const bool bounded = grower.grow(seed, e1, e2);
    const int h = grower.height();
    const int w = grower.width();
    if (!bounded || std::max(h, w) > std::max(rows, cols) ||
        std::min(h, w) > std::min(rows, cols)) {
      // Only a lattice of the mask's dot count can be trusted to be the mask.
      if (grower.grown() >= rows * cols) worst = GrowResult::kLarger;
      continue;
    }
    if (h * w != grower.grown() || !((h == rows && w == cols) || (h == cols && w == rows))) {
      continue;
    }
    *out = grower.points();
    *out_h = h;
    *out_w = w;
    return GrowResult::kFound;
  }
  return worst;
}

/// OpenCV's findCirclesGrid on the blob centres (no second image search), both orientations.
LatticeResult circles_grid(const BlobSet& blobs, const MaskSpec& mask) {
  LatticeResult out;
  std::vector<cv::Point2f> centres;
  bool found = false;
  try {
    found = cv::findCirclesGrid(blobs.search_px, cv::Size(mask.cols, mask.rows), centres,
                                cv::CALIB_CB_SYMMETRIC_GRID, cv::Ptr<cv::FeatureDetector>());
  } catch (const cv::Exception&) {
    found = false;
  }
  if (!found && mask.rows != mask.cols) {
    // OpenCV may only find a rectangular grid in one orientation: try rows and cols swapped
    // (the result then has `rows` points a row; the labelling handles the transposition).
    try {
      found = cv::findCirclesGrid(blobs.search_px, cv::Size(mask.rows, mask.cols), centres,
                                  cv::CALIB_CB_SYMMETRIC_GRID, cv::Ptr<cv::FeatureDetector>());
    } catch (const cv::Exception&) {
      found = false;
    }
    out.transposed = found;
  }
  if (!found || static_cast<int>(centres.size()) != mask.point_count()) return out;
  out.found = true;
  for (const auto& c : centres) out.centres.push_back(search_to_full_px(c, blobs.scale));
  return out;
}

}  // namespace

LatticeResult find_lattice(const BlobSet& blobs, const MaskSpec& mask) {
  LatticeResult out;
  if (static_cast<int>(blobs.full_px.size()) < mask.point_count()) return out;
  std::vector<cv::Point2d> pts;
  pts.reserve(blobs.full_px.size());
  for (const auto& kp : blobs.full_px) pts.emplace_back(kp.pt.x, kp.pt.y);
  int h = 0;
  int w = 0;
  std::vector<cv::Point2d> grid;
  const GrowResult g = grow_lattice(pts, mask.rows, mask.cols, &h, &w, &grid);
  if (g == GrowResult::kFound) {
    out.found = true;
    out.transposed = h != mask.rows;
    out.centres = std::move(grid);
    return out;
  }
  if (g == GrowResult::kLarger) {
    out.larger = true;
    return out;
  }
  return circles_grid(blobs, mask);
}

}  // namespace handeye::vision::detail
