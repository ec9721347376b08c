// A stored result in the formats other software reads: ROS (easy_handeye's YAML), URDF, OpenCV
// FileStorage YAML. Each file carries the camera's mount (flange_T_camera; base_T_camera in
// eye_to_hand, with the base frame as its parent and `eye_on_hand: false`), its uncertainty (a covariance block where
// the format has one, a comment where it has not) and the frame names of the cell's
// configuration. YAML is written with yaml-cpp, XML with tinyxml2; neither type is exposed here.
#pragma once

#include <string>

#include "handeye/io/session.hpp"

namespace handeye::io {

enum class ExportFormat { kJson, kRos, kUrdf, kOpenCv };

/// Parses "json", "ros", "urdf", "opencv"; throws std::invalid_argument naming the text.
ExportFormat parse_export_format(const std::string& name);
/// The usual file name of an export: the camera's mount (flange_T_camera, or base_T_camera in
/// eye_to_hand) with .json / .yaml / .urdf / _opencv.yaml.
std::string default_export_name(ExportFormat format, core::Setup setup = core::Setup::kEyeInHand);

/// Frame names the exports use (configuration `export.*_frame`).
struct ExportFrames {
  std::string base = "base";      ///< the robot's base frame
  std::string flange = "flange";  ///< the flange (end effector) frame: the parent
  std::string camera = "camera";  ///< the camera's optical frame: the child
  std::string mask = "mask";      ///< the calibration mask
};

/// Empty when `name` can name a frame in ROS, URDF and OpenCV files alike (1 to 100 of letters,
/// digits, '_', '-', '.', '/', not starting with '/'); otherwise what is wrong with it.
std::string frame_name_problem(const std::string& name);

/// ROS: easy_handeye's calibration YAML (parameters with eye_on_hand and the frame names,
/// transformation x y z qx qy qz qw from robot_effector_frame, or robot_base_frame in eye_to_hand,
/// to tracking_base_frame, the camera), plus `covariance`: 36 numbers, row-major 6 x 6 over (x, y, z, rotation about
/// x, y, z of the flange frame), m^2 and rad^2, as geometry_msgs/PoseWithCovariance orders it.
std::string to_ros_yaml(const StoredResult& result, const ExportFrames& frames = {});
/// URDF: a complete <robot> with the flange (eye_to_hand: base) and camera links and the fixed joint between them
/// (origin xyz, rpy = roll-pitch-yaw about fixed X, Y, Z); the standard deviations in a comment
/// (URDF has no place for them).
std::string to_urdf(const StoredResult& result, const ExportFrames& frames = {});
/// OpenCV FileStorage YAML: setup, flange_frame / camera_frame and flange_T_camera (4 x 4)
/// (eye_to_hand: base_frame, base_T_camera, base_T_camera_covariance), the intrinsics the result used under the
/// names OpenCV's calibration writes (camera_matrix, dist_coeffs as k1 k2 p1 p2 k3, image_width,
/// image_height when the result records the size), flange_T_camera_covariance (6 x 6, as the ROS
/// file) and the standard deviations; cv::FileStorage reads it.
std::string to_opencv_yaml(const StoredResult& result, const ExportFrames& frames = {});

/// The stored result text in `format` (kJson: unchanged). Every format reads it first: a file that
/// is not a handeye-result/1 throws InputError naming `file` and what is wrong.
std::string export_result(const std::string& result_json, const std::string& file, ExportFormat format,
                          const ExportFrames& frames = {});

}  // namespace handeye::io
