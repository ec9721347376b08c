// Building blocks the format readers share: robot poses, camera poses, points and image paths
// out of document nodes, each failing with the file, key and line.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "document.hpp"
#include "samples.hpp"

namespace handeye::cli::importer {

/// "FILE: KEY (line N)".
Origin origin_of(const DocNode& n);

/// A robot pose from a rotation node (3 x 3 / 9, 3 or 4 numbers) and a translation node (3).
RawPose raw_pose_from_rt(const DocNode& rotation, const DocNode& translation);
/// A robot pose from one node: a homogeneous matrix (4 x 4, 16 numbers either order, 3 x 4 row
/// by row) or x y z followed by 3, 4 or 9 rotation numbers.
RawPose raw_pose_from_node(const DocNode& node);
/// The same from numbers already read (`rows_known`: the text showed the rows).
RawPose raw_pose_from_numbers(const std::vector<double>& v, bool rows_known, const Origin& origin);

/// A camera pose as the other tool wrote it (camera_T_target): rotation 3 x 3 / 9 numbers row by
/// row, 3 (rotation vector, radians, as cv::solvePnP gives) or 4 (quaternion x y z w); the
/// translation in the file's unit (scaled later).
core::Pose camera_pose_from_rt(const DocNode& rotation, const DocNode& translation);
core::Pose camera_pose_from_matrix(const DocNode& node);

/// Points of one view: a list of {row, col, px: [u, v]}, or rows x cols pixel pairs in grid order
/// (row by row from point (0, 0): OpenCV's corner order), as nested or flat numbers.
std::vector<core::PointObservation> points_from_node(const DocNode& node, const core::MaskSpec& mask);

/// An image path (relative to `base_dir` unless absolute) that must exist.
std::filesystem::path image_path(const DocNode& node, const std::filesystem::path& base_dir);

/// Recorded camera poses in millimetres are recognised by their distance to the target (median
/// above 20 units: no camera sees its target from 20 m); scales them to metres and says so.
void scale_camera_poses_to_metres(Samples& samples, const std::string& what);

/// Image files of a directory in natural order of their names (image-2 before image-10).
std::vector<std::filesystem::path> image_files(const std::filesystem::path& dir);
/// The last run of digits in a file's stem (pose_fPe_12 -> 12), or -1.
long trailing_number(const std::filesystem::path& file);
bool is_image_file(const std::filesystem::path& file);

/// One reader per format (read_samples dispatches).
Samples read_opencv(const std::filesystem::path& file, const ReaderOptions& options);
Samples read_matrices(const std::filesystem::path& dir, const ReaderOptions& options);
Samples read_csv(const std::filesystem::path& file, const ReaderOptions& options);
Samples read_easy_handeye2(const std::filesystem::path& file, const ReaderOptions& options);
Samples read_moveit(const std::filesystem::path& file, const ReaderOptions& options);
Samples read_visp(const std::filesystem::path& dir, const ReaderOptions& options);

}  // namespace handeye::cli::importer
