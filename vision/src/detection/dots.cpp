#include "dots.hpp"

#include <algorithm>
#include <sstream>
#include <variant>

#include "blobs.hpp"
#include "checks.hpp"
#include "common.hpp"
#include "grid.hpp"
#include "labelling.hpp"
#include "refinement.hpp"

namespace handeye::vision::detail {

namespace {

struct Coarse {
  BlobSet blobs;
  LatticeResult lattice;
  bool dark = true;
  /// The most blobs seen by any search that found no lattice.
  std::size_t most_blobs = 0;
};

/// Blobs and lattice for each polarity the mask allows (dark first), at the coarse scale and then
/// at full size; stops at the first lattice found. A rejection when a lattice larger than the mask
/// is seen.
std::variant<Coarse, Detection> coarse_search(const cv::Mat& gray, const MaskSpec& mask,
                                              const DetectorOptions& options) {
  const double scale = coarse_scale(gray, options);
  std::vector<bool> polarities;
  if (mask.polarity != Polarity::kLightOnDark) polarities.push_back(true);
  if (mask.polarity != Polarity::kDarkOnLight) polarities.push_back(false);
  Coarse out;
  for (const bool dark : polarities) {
    std::vector<double> scales{scale};
    if (scale < 1.0) scales.push_back(1.0);
    for (const double s : scales) {
      BlobSet blobs = find_blobs(gray, mask, dark, s);
      LatticeResult lattice = find_lattice(blobs, mask);
      if (lattice.larger) {
        std::ostringstream os;
        os << "the dots form a lattice larger than " << mask.rows << " x " << mask.cols
           << ": the mask is larger than specified (or the spec is wrong); labelling a part of "
              "it would be a guess";
        return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
      }
      if (lattice.found) {
        out.blobs = std::move(blobs);
        out.lattice = std::move(lattice);
        out.dark = dark;
        return out;
      }
      out.most_blobs = std::max(out.most_blobs, blobs.full_px.size());
    }
  }
  return out;
}

Detection no_grid(const MaskSpec& mask, const DetectorOptions& options, std::size_t most_blobs) {
  std::ostringstream os;
  os << "no complete " << mask.rows << " x " << mask.cols << " grid of dots";
  if (most_blobs >= static_cast<std::size_t>(mask.point_count()) / 3) {
    os << " among " << most_blobs
       << " dot-like blobs: the mask may be cut by the image border, occluded or too oblique";
    return reject(mask, options, DetectionStatus::kPartial, os.str());
  }
  os << " (" << most_blobs << " dot-like blobs)";
  return reject(mask, options, DetectionStatus::kNotFound, os.str());
}

/// Each grid point's diameter: the size of the nearest blob.
std::vector<double> blob_diameters(const std::vector<cv::Point2d>& points,
                                   const std::vector<cv::KeyPoint>& blobs) {
  std::vector<double> diameters;
  for (const auto& c : points) {
    double best_d = 1e30;
    double size = 0.0;
    for (const auto& kp : blobs) {
      const double d = cv::norm(cv::Point2d(kp.pt.x, kp.pt.y) - c);
      if (d < best_d) {
        best_d = d;
        size = kp.size;
      }
    }
    diameters.push_back(size);
  }
  return diameters;
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

/// Checks, refines and labels a found lattice.
Detection measure_and_label(const cv::Mat& gray, const MaskSpec& mask,
                            const DetectorOptions& options, const Coarse& coarse) {
  IndexGrid g;
  g.h = coarse.lattice.transposed ? mask.cols : mask.rows;
  g.w = coarse.lattice.transposed ? mask.rows : mask.cols;
  g.p = coarse.lattice.centres;
  if (repair_outliers(g.p, g.h, g.w) > std::max(2, mask.point_count() / 10)) {
    return reject(mask, options, DetectionStatus::kNotFound,
                  "the dots found do not form a regular grid (too many outliers)");
  }
  const std::vector<double> diameters = blob_diameters(g.p, coarse.blobs.full_px);
  const double median_diameter = median(diameters);
  std::string side;
  if (grid_continues(g, coarse.blobs.full_px, median_diameter, &side)) {
    std::ostringstream os;
    os << "more dots continue the " << g.h << " x " << g.w << " grid beyond its " << side
       << ": the mask is larger than specified (or rows and cols are swapped)";
    return reject(mask, options, DetectionStatus::kAmbiguous, os.str());
  }
  std::vector<cv::Point2d> refined;
  if (const auto bad = refine_dots(gray, g, diameters, median_diameter, coarse.dark, &refined)) {
    const auto k = static_cast<int>(*bad);
    const cv::Point2d p = g.p[*bad];
    std::ostringstream os;
    os << "dot (" << k / g.w << ", " << k % g.w << ") of the detector grid near (" << p.x << ", "
       << p.y << ") px could not be measured (cut by the border or too little contrast)";
    return reject(mask, options, DetectionStatus::kPartial, os.str());
  }
  if (options.refine_centres) g.p = refined;
  Detection d = mask.type == MaskType::kModifiedCircleGrid ? label_modified(g, mask, options)
                                                           : label_symmetric(g, mask, options);
  d.light_on_dark = !coarse.dark;
  return d;
}

}  // namespace

Detection detect_dots(const cv::Mat& gray, const MaskSpec& mask, const DetectorOptions& options) {
  auto coarse = coarse_search(gray, mask, options);
  if (auto* rejected = std::get_if<Detection>(&coarse)) return std::move(*rejected);
  const Coarse& found = std::get<Coarse>(coarse);
  if (!found.lattice.found) return no_grid(mask, options, found.most_blobs);
  return measure_and_label(gray, mask, options, found);
}

}  // namespace handeye::vision::detail
