// Finding and labelling the mask's points in an image.
//
// detect() returns either every point of the mask, labelled by (row, col) per the rule in
// mask.hpp, with sub-pixel image positions, or a rejection with a status and a reason. It never
// returns a partial or guessed labelling.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "handeye/vision/image.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::vision {

enum class DetectionStatus {
  kOk,
  kNotFound,   ///< no grid of the requested size was found
  kPartial,    ///< a grid like the mask is seen but cut (by the image border or occlusion)
  kAmbiguous,  ///< found, but the labelling cannot be decided (e.g. no distinct origin dot)
  kMirrored,   ///< found, but only a left-handed (mirror-image) labelling fits the pattern
  kInvalidInput,
};

std::string_view to_string(DetectionStatus status);

struct DetectedPoint {
  int row = 0;
  int col = 0;
  /// Image position in pixels, OpenCV convention (see image.hpp).
  double u_px = 0.0;
  double v_px = 0.0;
  /// Dot grids: diameter (px) of the disc with the dot's measured area; 0 for chessboards.
  double diameter_px = 0.0;
};

struct Detection {
  DetectionStatus status = DetectionStatus::kNotFound;
  /// Why a detection was rejected (names the image when the caller gave a name); empty when ok.
  std::string reason;
  MaskSpec mask;
  /// When ok: rows * cols points in row-major order (index row * cols + col). Empty otherwise.
  std::vector<DetectedPoint> points;
  /// True when the labelling is a convention, not read from the pattern (dot_grid, and
  /// chessboards whose colours do not fix the orientation: see mask.hpp).
  bool ambiguous_orientation = false;
  /// Dot grids: the contrast found (true = light dots on a dark background).
  bool light_on_dark = false;

  [[nodiscard]] bool ok() const { return status == DetectionStatus::kOk; }
  /// The point (row, col) of an ok detection.
  [[nodiscard]] const DetectedPoint& at(int row, int col) const {
    return points[static_cast<std::size_t>(row * mask.cols + col)];
  }
};

struct DetectorOptions {
  /// Name used in reasons (e.g. the file name or "frame 12"); may be empty.
  std::string image_name;
  /// Refine dot centres by a background-normalised, intensity-weighted centroid (recommended;
  /// off = the blob detector's centres).
  bool refine_centres = true;
  /// Coarse search on a copy scaled down so its larger side is at most this many pixels
  /// (0 = never scale); the centres (chessboards: the corners) are refined at full resolution
  /// either way. Chessboards are searched for on that copy only: squares under about 8 of its
  /// pixels are not found, so a small or distant board needs a larger value (or 0).
  int coarse_max_side_px = 1024;
};

/// Finds and labels the mask. Never throws for image content; throws std::invalid_argument for
/// an invalid MaskSpec.
Detection detect(const Image& image, const MaskSpec& mask, const DetectorOptions& options = {});

/// RMS distance (px) between the detected points and the best plane-to-image homography of the
/// mask points (a check of the labelling: a wrong label gives tens of pixels). Requires ok().
double homography_rms_px(const Detection& detection);

}  // namespace handeye::vision
