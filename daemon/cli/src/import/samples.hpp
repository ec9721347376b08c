// What `handeyectl import` takes from another tool's files before deciding anything: per view the
// robot pose as written and what the camera saw (labelled pixels, an image, or the camera pose the
// other tool recorded), and what the format itself states about its conventions and its camera.
// One reader per format (readers.cpp); each throws io::InputError naming the file, the key (and
// the line where known) and the problem, or UnreadableInput for a file it cannot open.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "handeye/cli/import.hpp"
#include "handeye/cli/import_conventions.hpp"
#include "handeye/core/problem.hpp"

namespace handeye::cli::importer {

struct Observation {
  std::optional<std::vector<core::PointObservation>> points;  ///< labelled pixels as the file holds them
  std::optional<std::filesystem::path> image;                 ///< the source image
  std::optional<core::Pose> camera_T_target;                  ///< recorded by the other tool, metres
};

struct SampleView {
  RawPose robot;
  Observation seen;
  std::string label;  ///< "pose_fPe_3.yaml", "samples[2]", "line 7"
};

/// Intrinsics a sample file (or a --camera file) carries.
struct CameraHints {
  std::optional<double> fx_px, fy_px;
  std::optional<Eigen::Vector2d> principal_point_px;
  std::optional<std::pair<int, int>> image_size_px;
  std::optional<Eigen::Vector2d> distortion_k1_k2;  ///< not carried by handeye-session/1
  std::string source;                               ///< where they came from, for the report
};

struct Samples {
  std::vector<SampleView> views;
  ConventionConstraints stated;          ///< what the format fixes
  std::vector<std::string> stated_why;   ///< why, for the report ("ViSP vpPoseVector: ...")
  /// What the file's key names say about the direction (opencv layouts); reported, not imposed.
  std::optional<PoseDirection> named_direction;
  CameraHints camera;
  std::vector<std::string> notes;        ///< files ignored, units chosen, ...
  /// What the format states of where the camera is (easy_handeye2's calibration_type); unset:
  /// not stated (eye_in_hand unless --setup says otherwise).
  std::optional<core::Setup> setup;
};

struct ReaderOptions {
  core::MaskSpec mask;                           ///< labels points given in grid order
  std::optional<std::filesystem::path> images_dir;   ///< csv without an image column
};

Samples read_samples(SampleFormat format, const std::filesystem::path& source, const ReaderOptions& options);

/// Intrinsics from an OpenCV calibration file (camera_matrix, distortion_coefficients,
/// image_width, image_height; YAML, FileStorage or JSON).
CameraHints read_camera_file(const std::filesystem::path& file);

}  // namespace handeye::cli::importer
