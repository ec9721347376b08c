// OpenCV's hand-eye methods on the observations of a synthetic scene: the reference the accuracy
// reports measure the solver against (bench only; OpenCV appears nowhere else in the calibration).
//
// Per view solvePnP with the true intrinsics (f, aspect, principal point and the radial distortion
// k1, k2: the same model as core::CameraModel::project) gives camera_T_mask; then cv::calibrateHandEye (Tsai,
// Park, Horaud, Andreff, Daniilidis) and cv::calibrateRobotWorldHandEye (Shah, Li). Eye-to-hand as
// OpenCV documents it: calibrateHandEye on the inverted flange poses returns base_T_camera; in
// calibrateRobotWorldHandEye the robot base takes the gripper's place (base2gripper = base_T_flange)
// and gripper2cam is camera_T_base.
#pragma once

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "handeye/core/setup.hpp"
#include "handeye/core/synthetic.hpp"

namespace handeye::bench {

using core::CameraModel;
using core::Pose;
using core::SyntheticScene;
using core::View;
using core::eye_in_hand_form;
using core::make_pose;

struct Acc {
  double rot2 = 0, tr2 = 0, f2 = 0;
  int n = 0;
  void add(double rot_deg, double tr_mm, double f_px) {
    rot2 += rot_deg * rot_deg;
    tr2 += tr_mm * tr_mm;
    f2 += f_px * f_px;
    ++n;
  }
  double rot() const { return n ? std::sqrt(rot2 / n) : NAN; }
  double tr() const { return n ? std::sqrt(tr2 / n) : NAN; }
  double f() const { return n ? std::sqrt(f2 / n) : NAN; }
};

inline cv::Mat rot_to_cv(const Eigen::Matrix3d& R) {
  cv::Mat m(3, 3, CV_64F);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m.at<double>(i, j) = R(i, j);
  return m;
}
inline cv::Mat vec_to_cv(const Eigen::Vector3d& t) { return (cv::Mat_<double>(3, 1) << t.x(), t.y(), t.z()); }
inline Pose from_cv(const cv::Mat& R, const cv::Mat& t) {
  Eigen::Matrix3d Re;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Re(i, j) = R.at<double>(i, j);
  return make_pose(Re, Eigen::Vector3d(t.at<double>(0), t.at<double>(1), t.at<double>(2)));
}

// Per-view solvePnP with the true intrinsics, distortion included: camera_T_mask.
inline std::vector<Pose> pnp_poses(const SyntheticScene& s) {
  std::vector<Pose> out;
  const CameraModel& c = s.true_camera;
  cv::Mat K = (cv::Mat_<double>(3, 3) << c.focal_length_px * c.aspect(), 0, c.principal_point_px.x(), 0,
               c.focal_length_px, c.principal_point_px.y(), 0, 0, 1);
  const cv::Mat distortion = (cv::Mat_<double>(4, 1) << c.k1, c.k2, 0, 0);  // OpenCV's (k1, k2, p1, p2)
  for (const View& v : s.problem.views) {
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (const auto& p : v.points) {
      const Eigen::Vector3d P = s.problem.mask.point_m(p.row, p.col);
      obj.emplace_back(P.x(), P.y(), P.z());
      img.emplace_back(p.px.x(), p.px.y());
    }
    cv::Mat rvec, tvec, R;
    cv::solvePnP(obj, img, K, distortion, rvec, tvec, false, cv::SOLVEPNP_ITERATIVE);
    cv::Rodrigues(rvec, R);
    out.push_back(from_cv(R, tvec));
  }
  return out;
}

inline const char* const kHandEyeNames[] = {"Tsai", "Park", "Horaud", "Andreff", "Daniilidis"};
inline const cv::HandEyeCalibrationMethod kHandEye[] = {cv::CALIB_HAND_EYE_TSAI, cv::CALIB_HAND_EYE_PARK,
                                                  cv::CALIB_HAND_EYE_HORAUD, cv::CALIB_HAND_EYE_ANDREFF,
                                                  cv::CALIB_HAND_EYE_DANIILIDIS};

inline std::map<std::string, Pose> opencv_methods(const SyntheticScene& s) {
  std::map<std::string, Pose> out;
  const std::vector<Pose> camera_T_mask = pnp_poses(s);
  std::vector<cv::Mat> Rg2b, tg2b, Rt2c, tt2c, Rb2g, tb2g;
  for (std::size_t k = 0; k < camera_T_mask.size(); ++k) {
    // eye_to_hand: OpenCV's documented use, the inverted poses (base2gripper) in place of gripper2base.
    const Pose A = eye_in_hand_form(s.problem.setup, s.problem.views[k].base_T_flange);
    Rg2b.push_back(rot_to_cv(A.linear()));
    tg2b.push_back(vec_to_cv(A.translation()));
    const Pose Ai = A.inverse();
    Rb2g.push_back(rot_to_cv(Ai.linear()));
    tb2g.push_back(vec_to_cv(Ai.translation()));
    Rt2c.push_back(rot_to_cv(camera_T_mask[k].linear()));
    tt2c.push_back(vec_to_cv(camera_T_mask[k].translation()));
  }
  for (int m = 0; m < 5; ++m) {
    cv::Mat R, t;
    cv::calibrateHandEye(Rg2b, tg2b, Rt2c, tt2c, R, t, kHandEye[m]);
    out[kHandEyeNames[m]] = from_cv(R, t);  // cam2gripper = flange_T_camera (eye_to_hand: cam2base = base_T_camera)
  }
  for (auto [name, method] : {std::pair{"Shah", cv::CALIB_ROBOT_WORLD_HAND_EYE_SHAH},
                              std::pair{"Li", cv::CALIB_ROBOT_WORLD_HAND_EYE_LI}}) {
    cv::Mat Rb2w, tb2w, Rg2c, tg2c;
    cv::calibrateRobotWorldHandEye(Rt2c, tt2c, Rb2g, tb2g, Rb2w, tb2w, Rg2c, tg2c, method);
    out[name] = from_cv(Rg2c, tg2c).inverse();  // gripper2cam = camera_T_flange (eye_to_hand: camera_T_base)
  }
  return out;
}

/// The tables' OpenCV columns, in order.
inline const char* const kOpenCvColumns[] = {"Tsai", "Park", "Horaud", "Andreff", "Daniilidis", "Shah", "Li"};

/// The best (smallest) RMS rotation (deg) and translation (mm) over OpenCV's methods.
struct BestOpenCv {
  double rot = 1e9, tr = 1e9;
};

/// Prints one Markdown cell " rotation / translation |" per OpenCV method (kOpenCvColumns order)
/// and returns the best of them.
inline BestOpenCv print_opencv_cells(const std::map<std::string, Acc>& acc) {
  BestOpenCv best;
  for (const char* name : kOpenCvColumns) {
    const Acc& a = acc.at(name);
    std::printf(" %.5f / %.4f |", a.rot(), a.tr());
    best.rot = std::min(best.rot, a.rot());
    best.tr = std::min(best.tr, a.tr());
  }
  return best;
}

}  // namespace handeye::bench
