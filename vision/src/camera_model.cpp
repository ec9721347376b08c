#include "handeye/vision/camera_model.hpp"

#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <sstream>
#include <stdexcept>

#include "handeye/core/rotation.hpp"

namespace handeye::vision {

void PinholeIntrinsics::validate() const {
  auto fail = [](const char* field, double v, const char* rule) {
    std::ostringstream os;
    os << "intrinsics." << field << " = " << v << ": " << rule;
    throw std::invalid_argument(os.str());
  };
  if (!(fx_px > 0.0) || !std::isfinite(fx_px)) fail("fx_px", fx_px, "must be > 0");
  if (!(fy_px > 0.0) || !std::isfinite(fy_px)) fail("fy_px", fy_px, "must be > 0");
  if (!std::isfinite(cx_px)) fail("cx_px", cx_px, "must be finite");
  if (!std::isfinite(cy_px)) fail("cy_px", cy_px, "must be finite");
  if (!std::isfinite(k1)) fail("k1", k1, "must be finite");
  if (!std::isfinite(k2)) fail("k2", k2, "must be finite");
}

namespace {

Eigen::Vector2d distort_to_pixel(const PinholeIntrinsics& k, const Eigen::Vector2d& xy) {
  const double r2 = xy.squaredNorm();
  const double d = 1.0 + k.k1 * r2 + k.k2 * r2 * r2;
  return {k.fx_px * d * xy.x() + k.cx_px, k.fy_px * d * xy.y() + k.cy_px};
}

cv::Matx33d camera_matrix(const PinholeIntrinsics& k) {
  return {k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0};
}

}  // namespace

Eigen::Vector2d project(const PinholeIntrinsics& intrinsics, const Eigen::Vector3d& p_camera_m) {
  if (!(p_camera_m.z() > 0.0)) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan};
  }
  return distort_to_pixel(intrinsics, p_camera_m.head<2>() / p_camera_m.z());
}

Eigen::Vector2d unproject_normalised(const PinholeIntrinsics& k, const Eigen::Vector2d& uv_px) {
  const Eigen::Vector2d xd((uv_px.x() - k.cx_px) / k.fx_px, (uv_px.y() - k.cy_px) / k.fy_px);
  Eigen::Vector2d xy = xd;
  if (k.k1 == 0.0 && k.k2 == 0.0) return xy;
  for (int i = 0; i < 20; ++i) {
    const double r2 = xy.squaredNorm();
    const double d = 1.0 + k.k1 * r2 + k.k2 * r2 * r2;
    const Eigen::Vector2d next = xd / d;
    if ((next - xy).squaredNorm() < 1e-24) {
      xy = next;
      break;
    }
    xy = next;
  }
  return xy;
}

MaskPoseFit fit_mask_pose(const Detection& detection, const PinholeIntrinsics& intrinsics) {
  if (!detection.ok()) {
    throw std::invalid_argument("fit_mask_pose: detection is not ok (" + detection.reason + ")");
  }
  intrinsics.validate();
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  for (const auto& p : detection.points) {
    const Eigen::Vector3d m = detection.mask.point_m(p.row, p.col);
    object.emplace_back(m.x(), m.y(), m.z());
    image.emplace_back(p.u_px, p.v_px);
  }
  const cv::Mat dist = (cv::Mat_<double>(1, 4) << intrinsics.k1, intrinsics.k2, 0.0, 0.0);
  cv::Mat rvec;
  cv::Mat tvec;
  const cv::Mat k(camera_matrix(intrinsics));
  cv::solvePnP(object, image, k, dist, rvec, tvec, false, cv::SOLVEPNP_IPPE);
  cv::solvePnPRefineLM(object, image, k, dist, rvec, tvec);
  std::vector<cv::Point2d> projected;
  cv::projectPoints(object, rvec, tvec, k, dist, projected);
  double sum = 0.0;
  for (std::size_t i = 0; i < image.size(); ++i) {
    const cv::Point2d e = projected[i] - image[i];
    sum += e.dot(e);
  }
  MaskPoseFit fit;
  fit.rms_px = std::sqrt(sum / static_cast<double>(image.size()));
  const Eigen::Vector3d rv(rvec.at<double>(0), rvec.at<double>(1), rvec.at<double>(2));
  const Eigen::Vector3d t(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  fit.camera_T_mask = core::pose_from_translation_rotvec(t, rv);
  return fit;
}

Eigen::Vector2d ellipse_centre_offset_px(const PinholeIntrinsics& intrinsics,
                                         const core::Pose& camera_T_mask,
                                         const Eigen::Vector2d& c_mask_m, double radius_m) {
  // Homography from the mask plane (x, y, 1) to normalised image coordinates.
  Eigen::Matrix3d h;
  h.col(0) = camera_T_mask.linear().col(0);
  h.col(1) = camera_T_mask.linear().col(1);
  h.col(2) = camera_T_mask.translation();
  // The circle as a conic in the plane, mapped to the image: C' = H^-T C H^-1.
  Eigen::Matrix3d c;
  c << 1.0, 0.0, -c_mask_m.x(), 0.0, 1.0, -c_mask_m.y(), -c_mask_m.x(), -c_mask_m.y(),
      c_mask_m.squaredNorm() - radius_m * radius_m;
  const Eigen::Matrix3d hinv = h.inverse();
  const Eigen::Matrix3d ci = hinv.transpose() * c * hinv;
  // Centre of the conic: the point where the gradient of x^T C x vanishes.
  const Eigen::Vector2d centre = -ci.topLeftCorner<2, 2>().inverse() * ci.topRightCorner<2, 1>();
  const Eigen::Vector3d pc = h * Eigen::Vector3d(c_mask_m.x(), c_mask_m.y(), 1.0);
  const Eigen::Vector2d projected = pc.head<2>() / pc.z();
  // Map the normalised offset through the local Jacobian of distortion and focal length.
  const double eps = 1e-6;
  Eigen::Matrix2d jac;
  const Eigen::Vector2d p0 = distort_to_pixel(intrinsics, projected);
  jac.col(0) = (distort_to_pixel(intrinsics, projected + Eigen::Vector2d(eps, 0.0)) - p0) / eps;
  jac.col(1) = (distort_to_pixel(intrinsics, projected + Eigen::Vector2d(0.0, eps)) - p0) / eps;
  return jac * (centre - projected);
}

MaskPoseFit correct_perspective_bias(Detection& detection, const PinholeIntrinsics& intrinsics,
                                     int iterations) {
  if (!detection.ok()) {
    throw std::invalid_argument("correct_perspective_bias: detection is not ok (" +
                                detection.reason + ")");
  }
  const MaskSpec& mask = detection.mask;
  if (mask.type == MaskType::kChessboard) {
    throw std::invalid_argument("correct_perspective_bias: a chessboard has no dots to correct");
  }
  if (!(mask.dot_diameter_m > 0.0)) {
    throw std::invalid_argument(
        "correct_perspective_bias: mask.dot_diameter_m is 0 (unknown); the correction needs it");
  }
  const double origin_d =
      mask.origin_dot_diameter_m > 0.0 ? mask.origin_dot_diameter_m : mask.dot_diameter_m;
  const std::vector<DetectedPoint> measured = detection.points;
  MaskPoseFit fit = fit_mask_pose(detection, intrinsics);
  for (int it = 0; it < iterations; ++it) {
    for (std::size_t k = 0; k < measured.size(); ++k) {
      const auto& m = measured[k];
      const bool origin = mask.type == MaskType::kModifiedCircleGrid && m.row == 0 && m.col == 0;
      const double radius = 0.5 * (origin ? origin_d : mask.dot_diameter_m);
      const Eigen::Vector3d c = mask.point_m(m.row, m.col);
      const Eigen::Vector2d off =
          ellipse_centre_offset_px(intrinsics, fit.camera_T_mask, c.head<2>(), radius);
      detection.points[k].u_px = m.u_px - off.x();
      detection.points[k].v_px = m.v_px - off.y();
    }
    fit = fit_mask_pose(detection, intrinsics);
  }
  return fit;
}

PinholeIntrinsics intrinsics_of(const core::CameraModel& camera) {
  return {camera.focal_length_px * camera.aspect(), camera.focal_length_px, camera.principal_point_px.x(),
          camera.principal_point_px.y(), camera.k1, camera.k2};
}

std::vector<core::PointObservation> to_observations(const Detection& detection) {
  std::vector<core::PointObservation> out;
  out.reserve(detection.points.size());
  for (const auto& p : detection.points) out.push_back({p.row, p.col, {p.u_px, p.v_px}});
  return out;
}

CorrectedDetection detect_corrected(const Image& image, const MaskSpec& mask, const PinholeIntrinsics& intrinsics,
                                    const DetectorOptions& options) {
  CorrectedDetection out;
  out.detection = detect(image, mask, options);
  if (!out.detection.ok() || mask.type == MaskType::kChessboard || !(mask.dot_diameter_m > 0)) return out;
  try {
    Detection d = out.detection;  // the points as detected stay if the correction fails half-way
    (void)correct_perspective_bias(d, intrinsics);
    out.detection = std::move(d);
    out.corrected = true;
  } catch (const std::exception& e) {
    out.correction_note = std::string("perspective bias not corrected: ") + e.what();
  }
  return out;
}

}  // namespace handeye::vision
