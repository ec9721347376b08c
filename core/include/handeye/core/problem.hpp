// What the solver is given: the camera, the mask, the views (flange pose + labelled mask points).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/mask.hpp"
#include "handeye/core/noise.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/setup.hpp"

namespace handeye::core {

/// One detected mask point: its label and its pixel position (OpenCV convention).
struct PointObservation {
  int row = 0;
  int col = 0;
  Eigen::Vector2d px{0.0, 0.0};
};

/// One view: the flange pose read from the controller and the mask points seen.
struct View {
  Pose base_T_flange = Pose::Identity();
  std::vector<PointObservation> points;
};

struct CalibrationProblem {
  /// Camera on the flange (eye_in_hand) or fixed in the cell (eye_to_hand): setup.hpp. In
  /// eye_to_hand, `base_T_mask` holds the taught flange_T_mask (the mask's mount).
  Setup setup = Setup::kEyeInHand;
  CameraModel camera;                ///< nominal intrinsics; focal_length_px is the initial guess
  MaskSpec mask;                     ///< the solver uses its grid (rows, cols, pitch_m)
  std::optional<Pose> base_T_mask;   ///< taught mask mount (base_T_mask; flange_T_mask in eye_to_hand); absent: estimated
  std::vector<View> views;
  /// Declared error of the reported flange poses (a datasheet value): a prior for its estimate
  /// (noise.hpp). Absent: estimated from the data alone.
  std::optional<FlangePoseSigma> flange_pose_sigma;
  /// Image size (width, height); absent: twice the nominal principal point. Sets the plausible
  /// range of the principal point in the camera model choice.
  std::optional<Eigen::Vector2i> image_size_px;
};

/// Why a calibration was refused. Degenerate data gets one of these, never a number.
enum class CalibrationErrorKind {
  kInvalidInput,          ///< malformed numbers (NaN, non-positive pitch, ...)
  kTooFewPoints,          ///< not enough usable points
  kTooFewViews,           ///< not enough usable views for what is estimated
  kCollinearPoints,       ///< every usable view has its points on one line
  kParallelTranslations,  ///< translation-only plan whose translations are all parallel
  kPlanarTranslations,    ///< translation-only plan with every translation in the mask plane
  kNoRotation,            ///< mask pose unknown but the flange never rotates: flange_T_camera.tx, ty, tz
  kSingleRotationAxis,    ///< mask pose unknown and every rotation is about one axis: the translation along it
  kMaskBehindCamera,      ///< no consistent solution with the mask in front of the camera
  kNotConverged,          ///< the refinement did not converge
  kNotDetermined,         ///< the data cannot determine an estimated parameter (zero or infinite stddev)
};

class CalibrationError : public std::runtime_error {
 public:
  CalibrationError(CalibrationErrorKind kind, const std::string& what, std::vector<std::string> parameters = {})
      : std::runtime_error(what), kind_(kind), parameters_(std::move(parameters)) {}
  [[nodiscard]] CalibrationErrorKind kind() const { return kind_; }
  /// The unknowns the views cannot determine, by their covariance names ("flange_T_camera.tz"),
  /// when the refusal is about observability (kNoRotation, kSingleRotationAxis); the message
  /// names them too.
  [[nodiscard]] const std::vector<std::string>& parameters() const { return parameters_; }

 private:
  CalibrationErrorKind kind_;
  std::vector<std::string> parameters_;
};

}  // namespace handeye::core
