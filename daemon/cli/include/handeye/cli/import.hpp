// `handeyectl import FORMAT SRC DIR`: another tool's hand-eye samples as a handeye-session/1.
//
// Reads SRC in one of the layouts below, finds each view's camera pose (from the points given or
// detected in the images, or as the other tool recorded it), decides the robot poses' convention
// from the data where the format does not state it (import_conventions.hpp), and writes
// DIR/session.json. Formats (docs/formats.md, "Importing"):
//   opencv         one YAML / OpenCV FileStorage / JSON file of per-view lists as people feed
//                  cv::calibrateHandEye (R_gripper2base + t_gripper2base, or 4 x 4 robot_pose),
//                  with images, image_points, or R_target2cam + t_target2cam per view
//   matrices       a directory of one 4 x 4 matrix text file per view next to numbered images
//   csv            one text file, a line per view: x y z + 3, 4 or 9 rotation numbers [+ image]
//   easy_handeye2  its saved .samples YAML (robot and tracking transforms per sample)
//   moveit         MoveIt Calibration's saved samples YAML (effector_wrt_world, object_wrt_sensor)
//   visp           a directory of pose_fPe_N.yaml with image-N.png and/or pose_cPo_N.yaml
// Views that hold only the other tool's camera pose get their points by projecting the mask with
// that pose (they are marked "reconstructed" in their comment: see the docs for what that means
// for the noise model).
//
// Contract: on success DIR/session.json is replaced atomically (images, when copied, are in a new
// DIR/images-STAMP/ directory complete before the session names it) and the exit status is 0. On
// any failure nothing in DIR changes. Errors name the file, the key (and line) and the problem;
// an ambiguous or inconsistent convention is refused with the competing figures.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "handeye/cli/commands.hpp"
#include "handeye/cli/import_conventions.hpp"

namespace handeye::cli {

enum class SampleFormat { kOpenCv, kMatrices, kCsv, kEasyHandeye2, kMoveIt, kVisp };
/// "opencv", "matrices", "csv", "easy_handeye2", "moveit", "visp"; nullopt otherwise.
std::optional<SampleFormat> parse_sample_format(std::string_view name);
std::string to_string(SampleFormat format);

struct ImportArgs {
  SampleFormat format = SampleFormat::kOpenCv;
  std::filesystem::path source;     ///< file or directory, as the format says
  std::filesystem::path directory;  ///< written: session.json (and images-STAMP/)

  // The mask (always needed: it labels points, is detected in images, is projected for poses).
  std::string mask_type = "modified_circle_grid";
  int rows = 0;
  int cols = 0;
  double pitch_m = 0.0;

  // The camera: a calibration file, flags, or what the samples carry; flags win.
  std::optional<std::filesystem::path> camera_file;
  std::optional<double> focal_length_px;
  std::optional<Eigen::Vector2d> principal_point_px;
  std::optional<std::pair<int, int>> image_size_px;

  std::optional<std::filesystem::path> images_dir;  ///< csv without an image column
  /// The robot's pose noise per axis (translation m, rotation deg), written as flange_pose_sigma:
  /// the solve's standard deviations then include it. Other tools' files do not say it.
  std::optional<std::pair<double, double>> flange_pose_sigma;

  /// Conventions fixed on the command line (--quaternion-order, --euler, --units, ...); they
  /// override what the format states.
  importer::ConventionConstraints forced;
  /// --setup: where the camera is, overriding what the format states (easy_handeye2's
  /// calibration_type); unset and not stated: eye_in_hand. In eye_to_hand the session is written
  /// with setup = "eye_to_hand" and the convention is decided on base_T_camera * camera_T_mask =
  /// base_T_flange * flange_T_mask.
  std::optional<core::Setup> setup;
  importer::DetectionOptions detection;
  bool copy_images = true;  ///< false: the session references the images where they are
  ImageDetector detector;   ///< for views with an image; empty: such views are refused
};

/// What the import decided, for the caller (the program prints it; tests check it).
struct ImportOutcome {
  int exit_status = kExitSoftware;
  std::optional<importer::ConventionDecision> decision;
  std::optional<importer::Convention> chosen;  ///< when a session was written
  core::Setup setup = core::Setup::kEyeInHand;  ///< the set-up decided on (--setup, the format, the default)
  std::filesystem::path session_file;
  int views_read = 0;
  int views_written = 0;
  int views_reconstructed = 0;  ///< points projected from a recorded camera pose
  std::vector<std::string> notes;
};

/// Runs the import: the report on `out`, errors on `err`.
ImportOutcome import_samples(const ImportArgs& args, std::ostream& out, std::ostream& err);
/// The same, returning only the exit status (ExitStatus).
int run_import(const ImportArgs& args, std::ostream& out, std::ostream& err);

}  // namespace handeye::cli
