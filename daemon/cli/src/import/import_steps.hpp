// The steps of `handeyectl import` between reading the samples and writing the session: the camera
// model, each view's points and camera pose, and the written session. Private to import*.cpp.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "handeye/io/session.hpp"
#include "samples.hpp"

namespace handeye::cli::importer {

/// The camera the session starts from, and where each number came from.
struct CameraSetup {
  core::CameraModel camera;
  int width_px = 0;
  int height_px = 0;
  bool focal_known = false;          ///< given (flag, camera file, sample file); else estimated
  std::vector<std::string> report;   ///< one line per decision
};

/// What the import made of one view.
struct ViewResult {
  std::optional<std::vector<core::PointObservation>> points;
  std::optional<core::Pose> mask_T_camera;  ///< for the convention decision
  bool reconstructed = false;               ///< points projected from the recorded camera pose
  std::string note;                         ///< why it has no camera pose / how its points came
};

/// Image size, principal point and focal length: flags, then the --camera file, then the samples'
/// own hints, then the first image (size) and its centre (principal point). Throws
/// std::invalid_argument with the missing item when the views cannot do without it.
CameraSetup resolve_camera(const ImportArgs& args, const Samples& samples);

/// Points and camera poses of every view; estimates the focal length from the views when it is
/// not known (and updates `setup`).
std::vector<ViewResult> observe_views(const ImportArgs& args, const Samples& samples, const io::Session& mask_session,
                                      CameraSetup& setup);

/// The mask's corners and centre (mask frame), where the consistency is measured.
std::vector<Eigen::Vector3d> mask_probe_points(const core::MaskSpec& mask);

/// Writes DIR/session.json (and the copied images) or nothing; returns the session file. Throws
/// std::runtime_error naming what could not be written.
std::filesystem::path write_session(const ImportArgs& args, io::Session session,
                                    const std::vector<std::string>& view_comments, const std::string& comment,
                                    bool& images_copied);

}  // namespace handeye::cli::importer
