// The session and result files (docs/formats.md): reading handeye-session/1, writing
// handeye-result/1. JSON stays inside io/: nothing here exposes a JSON type.
#pragma once

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/problem.hpp"

namespace handeye::io {

inline constexpr const char* kSessionFormat = "handeye-session/1";
inline constexpr const char* kResultFormat = "handeye-result/1";

/// A malformed input file. what() reads "FILE: JSON.PATH: what is wrong".
class InputError : public std::runtime_error {
 public:
  InputError(std::string file, std::string json_path, const std::string& problem);
  [[nodiscard]] const std::string& file() const { return file_; }
  [[nodiscard]] const std::string& json_path() const { return json_path_; }

 private:
  std::string file_;
  std::string json_path_;
};

enum class MaskType { kDotGrid, kModifiedCircleGrid, kChessboard };
std::string to_string(MaskType type);

struct SessionView {
  core::Pose base_T_flange = core::Pose::Identity();
  std::optional<std::vector<core::PointObservation>> points;  ///< absent: detect in `image`
  std::optional<std::filesystem::path> image;                 ///< resolved against the session dir
};

struct Session {
  std::filesystem::path file;            ///< the session.json read
  int image_width_px = 0;
  int image_height_px = 0;
  core::CameraModel camera;              ///< focal_length_px is the initial guess
  MaskType mask_type = MaskType::kDotGrid;
  core::MaskGeometry mask;
  std::optional<core::Pose> base_T_mask;
  /// Noise of the reported flange poses (optional key flange_pose_sigma), per axis.
  double flange_translation_sigma_m = 0.0;
  double flange_rotation_sigma_deg = 0.0;
  std::vector<SessionView> views;
};

/// Reads DIR/session.json (or the file itself when given a file). Throws InputError naming the
/// file, the JSON path and what is wrong; unknown keys are refused.
Session load_session(const std::filesystem::path& dir_or_file);
/// Parses session text; `file` is used in messages and to resolve image paths.
Session parse_session(const std::string& text, const std::filesystem::path& file);

/// Writes a session (e.g. a recorded calibration) as handeye-session/1 text.
std::string session_to_json(const Session& session);

/// Extra facts about a solve that the result file carries.
struct ResultContext {
  /// Views the solver never saw (detection failed), by session index, with reasons.
  std::vector<core::ViewRejection> views_rejected_before_solve;
  /// Session index of each view passed to the solver (core indices map through this).
  std::vector<int> session_index;
  /// Leave-one-out stability, when it was checked (written as validation.leave_one_out).
  std::optional<core::LeaveOneOut> leave_one_out;
};

/// The result as handeye-result/1 JSON text (pretty-printed).
std::string result_to_json(const core::CalibrationResult& result, const ResultContext& context);

/// flange_T_camera of a handeye-result/1 text (for exports); throws InputError.
core::Pose result_flange_T_camera(const std::string& result_json, const std::string& file);

}  // namespace handeye::io
