// The pinhole camera with two radial distortion terms, the mask pose from a detection, and the
// perspective bias of dot centres.
//
// Projection of a camera-frame point (X, Y, Z), Z > 0: x = X/Z, y = Y/Z, r2 = x^2 + y^2,
// d = 1 + k1 r2 + k2 r2^2, u = fx d x + cx, v = fy d y + cy (OpenCV's model with p1 = p2 = k3 = 0).
//
// Perspective bias: a circle on a tilted plane projects to an ellipse whose centre is not the
// projection of the circle's centre. Centroid-based dot detectors measure the ellipse centre;
// correct_perspective_bias() fits the pose, predicts each dot's offset from the projected conic and
// subtracts it.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/problem.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::vision {

struct PinholeIntrinsics {
  double fx_px = 0.0;
  double fy_px = 0.0;
  double cx_px = 0.0;
  double cy_px = 0.0;
  double k1 = 0.0;
  double k2 = 0.0;

  /// Throws std::invalid_argument unless fx, fy > 0 and all values finite.
  void validate() const;
};

/// Projects a camera-frame point (m) to pixels; Z must be > 0 (returns NaN otherwise).
Eigen::Vector2d project(const PinholeIntrinsics& intrinsics, const Eigen::Vector3d& p_camera_m);

/// Pixel to undistorted normalised image coordinates (x/z, y/z) by fixed-point iteration.
Eigen::Vector2d unproject_normalised(const PinholeIntrinsics& intrinsics,
                                     const Eigen::Vector2d& uv_px);

struct MaskPoseFit {
  core::Pose camera_T_mask = core::Pose::Identity();
  /// RMS reprojection error (px) of the detected points under the fitted pose.
  double rms_px = 0.0;
};

/// Fits camera_T_mask to an ok detection (iterative PnP). Throws std::invalid_argument if the
/// detection is not ok.
MaskPoseFit fit_mask_pose(const Detection& detection, const PinholeIntrinsics& intrinsics);

/// Offset (px) of the centre of the image ellipse of a circle (centre c_mask_m in the mask plane,
/// radius_m) from the projection of its centre, under camera_T_mask; distortion is applied to
/// both as a local linear map at the centre.
Eigen::Vector2d ellipse_centre_offset_px(const PinholeIntrinsics& intrinsics,
                                         const core::Pose& camera_T_mask,
                                         const Eigen::Vector2d& c_mask_m, double radius_m);

/// Corrects an ok dot-grid detection for the perspective bias: fits the pose, subtracts each dot's
/// predicted ellipse-centre offset, refits, `iterations` times. Needs mask.dot_diameter_m > 0
/// (and origin_dot_diameter_m for the origin dot of a modified_circle_grid; 0 = use
/// dot_diameter_m). Returns the final pose fit. Throws std::invalid_argument naming what is
/// missing.
MaskPoseFit correct_perspective_bias(Detection& detection, const PinholeIntrinsics& intrinsics,
                                     int iterations = 2);

/// The one detector of the project, online (the daemon's procedure) and offline (`handeyectl
/// solve` on a session's images): detect(), then, for an ok dot-grid detection whose mask gives
/// the dot diameter, correct_perspective_bias() with `intrinsics`. A correction that cannot be made
/// leaves the points as detected and says why in `correction_note`.
/// The pinhole and radial distortion of a core camera model (fx = f x aspect, fy = f).
PinholeIntrinsics intrinsics_of(const core::CameraModel& camera);
/// An ok detection's points as the solver's observations.
std::vector<core::PointObservation> to_observations(const Detection& detection);

struct CorrectedDetection {
  Detection detection;
  bool corrected = false;
  std::string correction_note;  ///< empty when corrected, or when there is nothing to correct
};
CorrectedDetection detect_corrected(const Image& image, const MaskSpec& mask, const PinholeIntrinsics& intrinsics,
                                    const DetectorOptions& options = {});

}  // namespace handeye::vision
