#include "chessboard.hpp"

#include <algorithm>
#include <sstream>
#include <variant>

#include "checks.hpp"
#include "chessboard_checks.hpp"
#include "chessboard_corners.hpp"
#include "chessboard_refinement.hpp"
#include "common.hpp"
#include "labelling.hpp"

namespace handeye::vision::detail {

Detection detect_chessboard(const cv::Mat& gray, const MaskSpec& mask,
                            const DetectorOptions& options) {
  auto coarse = find_chessboard_corners(gray, mask, options);
  if (auto* rejected = std::get_if<Detection>(&coarse)) return std::move(*rejected);
  IndexGrid g = std::move(std::get<CoarseCorners>(coarse).grid);
  const int max_repairs = std::max(2, mask.point_count() / 10);
  if (repair_worst_outliers(g.p, g.h, g.w, max_repairs) > max_repairs) {
    return reject(mask, options, DetectionStatus::kNotFound,
                  "the corners found do not form a regular grid (too many outliers)");
  }
  refine_corners(gray, g);
  if (const auto k = first_lattice_outlier(g.p, g.h, g.w)) {
    const cv::Point2d p = g.p[*k];
    std::ostringstream os;
    os << "corner (" << *k / static_cast<std::size_t>(g.w) << ", "
       << *k % static_cast<std::size_t>(g.w) << ") of the detector grid near (" << p.x << ", "
       << p.y << ") px is off the lattice of its neighbours after refinement (occluded, a "
       << "reflection, or too little contrast)";
    return reject(mask, options, DetectionStatus::kPartial, os.str());
  }
  const CellShades shades = cell_shades(gray, g);
  if (!shades.alternate || shades.contrast < 20.0) {
    std::ostringstream os;
    os << "the " << mask.rows << " x " << mask.cols
       << " corners found do not bound alternating squares (contrast " << shades.contrast
       << " grey levels): a false detection, e.g. on every second corner of a larger board";
    return reject(mask, options, DetectionStatus::kNotFound, os.str());
  }
  std::string side;
  if (chessboard_continues(gray, g, &side)) {
    std::ostringstream os;
    os << "more chessboard corners continue the " << mask.rows << " x " << mask.cols
       << " corners found beyond their " << side
       << ": the board is larger than specified; labelling a part of it would be a guess";
    return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
  }
  return colour_fixes_orientation(mask) ? label_by_colour(g, mask, shades.dark_parity, options)
                                        : label_symmetric(g, mask, options);
}

}  // namespace handeye::vision::detail
