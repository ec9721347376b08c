// Sample files of other tools written from a synthetic scene, in the layouts those tools use, for
// the `handeyectl import` tests. Nothing here is copied from the tools: every number comes from
// core::make_synthetic_scene (ground truth known), every layout from the tools' documented save
// formats.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "handeye/cli/import_conventions.hpp"
#include "handeye/core/synthetic.hpp"

namespace fixtures {

namespace fs = std::filesystem;
using handeye::cli::importer::Convention;
using handeye::core::Pose;

/// A fresh empty directory under the system's temporary directory.
fs::path fresh_dir(const std::string& name);

/// Robot pose numbers as a tool writing in `c` would: the inverse of apply_convention.
struct Encoded {
  Eigen::Vector3d translation;
  std::vector<double> rotation;  ///< 3, 4 or 9 numbers (9: row by row of what the file holds)
};
Encoded encode(const Pose& base_T_flange, const Convention& c);

/// Scene options with realistic noise: 0.3 px pixel noise, undeclared flange error (0.05 mm,
/// 0.005 deg), the principal point 5 px right and 3 px up of the image centre, k1 = -0.03.
handeye::core::SyntheticSceneOptions realistic_options(handeye::core::SyntheticSceneOptions::Plan plan, int views,
                                                       std::uint64_t seed);

/// camera_T_target as another tool estimates it from the noisy points of view k (single-view
/// pose at the true focal length: a PnP-like estimate with the scene's noise).
Pose estimated_camera_T_mask(const handeye::core::SyntheticScene& scene, std::size_t view);

/// The scene's points of view k as {row, col, px} JSON text.
std::string points_json(const handeye::core::View& view);

// ---- layouts -----------------------------------------------------------------------------

/// opencv: JSON lists R_gripper2base (rotation as `c` says) + t_gripper2base, image_points
/// ({row, col, px} per point), image_width / image_height.
void write_opencv_json(const fs::path& file, const handeye::core::SyntheticScene& scene, const Convention& c,
                       int width_px, int height_px);
/// opencv: cv::FileStorage YAML: R_gripper2base as 3 x 1 rvecs or 3 x 3 matrices, t as 3 x 1,
/// image_points as N x 1 two-channel matrices in grid order (needs every point visible),
/// camera_matrix, image_width, image_height.
void write_opencv_storage(const fs::path& file, const handeye::core::SyntheticScene& scene, const Convention& c,
                          int width_px, int height_px);
/// opencv: plain YAML per-view records {robot_pose: [x y z r...], points: [...]} under samples.
void write_opencv_yaml_records(const fs::path& file, const handeye::core::SyntheticScene& scene, const Convention& c);
/// opencv: JSON lists of the robot poses and of R_target2cam / t_target2cam (pose only).
void write_opencv_target_poses(const fs::path& file, const handeye::core::SyntheticScene& scene, const Convention& c,
                               double target_length_scale);

/// easy_handeye2 .samples: parameters (calibration_type) + samples of robot / tracking transforms.
/// eye_on_base writes effector_T_base as the robot transform, as the tool does.
void write_easy_handeye2(const fs::path& file, const handeye::core::SyntheticScene& scene, const std::string& calibration_type);
/// MoveIt Calibration samples: a list of {effector_wrt_world, object_wrt_sensor} 16 numbers row by row.
void write_moveit(const fs::path& file, const std::vector<Pose>& base_T_effector, const std::vector<Pose>& camera_T_object);
/// ViSP: pose_fPe_N.yaml (N from 1) and pose_cPo_N.yaml as vpPoseVector YAML.
void write_visp_pose(const fs::path& file, const Pose& pose);

/// The scene's views rendered as images (modified circle grid of the scene's mask, 8 mm dots,
/// 13 mm origin dot), files named by `name(k)`; returns the paths. Needs the scene's camera to
/// match (see image_scene_options).
std::vector<fs::path> render_views(const handeye::core::SyntheticScene& scene, int width_px, int height_px,
                                   const fs::path& dir, const std::function<std::string(std::size_t)>& name);
/// Scene options for rendered images: 800 x 600, f 900 px, a 7 x 9 grid at 20 mm, 0.4 m away.
handeye::core::SyntheticSceneOptions image_scene_options(int views, std::uint64_t seed);

}  // namespace fixtures
