// The calibration mask (target): its kind, size and spacing, and the mask frame. The one
// definition of the mask: the solver (core::CalibrationProblem), the session and result files
// (io), detection (vision, which names it vision::MaskSpec), the configuration and the simulator
// all use this type; point_m() is the one formula for a point's position.
//
// Mask frame (fixed by the handeye-session/1 format): origin at point (row 0, col 0), +x along
// increasing col, +y along increasing row, z = x cross y; point (r, c) lies at
// (c * pitch_m, r * pitch_m, 0). A dot grid's points are the dot centres; a chessboard's points are
// its inner corners (rows x cols inner corners, so (rows + 1) x (cols + 1) squares).
//
// Labelling rule (detection's; see docs/vision.md): the labels are chosen so that, seen from the
// camera, the mask frame is right-handed like the image axes: z points away from the camera (camera_T_mask
// has the mask's z along the viewing direction, as OpenCV's calibration targets). Rows run along
// y, so when rows != cols the grid's shape fixes which way is which.
//   - modified_circle_grid: the one larger dot is point (0, 0). Fully determined; a view that can
//     only be labelled left-handed is rejected as mirrored.
//   - chessboard with an odd number of squares along one side and an even number along the other
//     (rows + cols odd, e.g. 17 x 28 inner corners = 18 x 29 squares): the colours fix the
//     orientation. The square between points (0, 0) and (1, 1) is dark (so is the board's corner
//     square beyond (0, 0)); of the two dark corners the labelling is the right-handed one. Such a
//     board is its own mirror image, so a mirrored view is labelled right-handed too.
//   - dot_grid, other chessboards (even x even or odd x odd squares, square boards): the pattern is
//     symmetric, so the labelling is a convention: (0, 0) is the corner nearest the image's
//     top-left pixel among the right-handed labellings, and the result says so
//     (Detection::ambiguous_orientation). When two candidate corners are about equally near the
//     top-left, the view is rejected as ambiguous instead of guessed.
#pragma once

#include <Eigen/Core>
#include <string>
#include <string_view>

namespace handeye::core {

enum class MaskType { kDotGrid, kModifiedCircleGrid, kChessboard };

/// "dot_grid", "modified_circle_grid", "chessboard" (the session format's names).
std::string_view to_string(MaskType type);
/// Parses the session format's names; throws std::invalid_argument naming the text.
MaskType parse_mask_type(std::string_view name);

/// Contrast of the dots against the background.
enum class Polarity { kDarkOnLight, kLightOnDark, kAuto };

/// What the solver uses is the grid (rows, cols, pitch_m); the type, the dot diameters and the
/// polarity are for detection, the renderer and the files.
struct MaskSpec {
  MaskType type = MaskType::kModifiedCircleGrid;
  int rows = 0;
  int cols = 0;
  double pitch_m = 0.0;
  /// Dot diameter (m); only needed for the perspective bias correction. 0 = unknown.
  double dot_diameter_m = 0.0;
  /// Diameter of the larger origin dot of a modified_circle_grid (m); 0 = unknown.
  double origin_dot_diameter_m = 0.0;
  /// Dot grids: which contrast to look for (kAuto tries dark on light first). Ignored for
  /// chessboards.
  Polarity polarity = Polarity::kAuto;

  /// Throws std::invalid_argument naming the field, its value and the rule: rows, cols >= 2
  /// (chessboard: >= 3 inner corners per side), pitch_m > 0, diameters >= 0 and < pitch_m
  /// (origin dot < 2 * pitch_m).
  void validate() const;

  /// Position of point (row, col) in the mask frame (metres).
  [[nodiscard]] Eigen::Vector3d point_m(int row, int col) const {
    return {col * pitch_m, row * pitch_m, 0.0};
  }
  [[nodiscard]] int point_count() const { return rows * cols; }
};

}  // namespace handeye::core
