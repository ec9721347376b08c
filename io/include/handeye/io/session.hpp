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

/// A malformed input file, or one that cannot be read. what() reads "FILE: JSON.PATH: what is
/// wrong" ("FILE: (top level): ..." when no JSON path applies).
class InputError : public std::runtime_error {
 public:
  enum class Kind {
    kMalformed,   ///< the text breaks a rule of the format (a number out of range, a missing key ...)
    kUnreadable,  ///< the file cannot be read: missing, unreadable, not a regular file, too large
  };
  InputError(std::string file, std::string json_path, const std::string& problem, Kind kind = Kind::kMalformed);
  [[nodiscard]] const std::string& file() const { return file_; }
  [[nodiscard]] const std::string& json_path() const { return json_path_; }
  [[nodiscard]] Kind kind() const { return kind_; }

 private:
  std::string file_;
  std::string json_path_;
  Kind kind_;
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
/// file, the JSON path and what is wrong; unknown keys are refused. Only regular files are read:
/// the session file is opened without blocking (O_NONBLOCK) and checked (fstat) before it is read,
/// and every view's image must be a regular file if it exists (a FIFO, a device or a directory is
/// refused by name; reading a FIFO would wait for a writer for ever). A missing image is left to
/// the detector, which skips the view with the reason.
Session load_session(const std::filesystem::path& dir_or_file);
/// Parses session text; `file` is used in messages and to resolve image paths. Every number is
/// range-checked here (docs/formats.md lists the rules): image size, focal length, principal point
/// inside the image, pixel size, scale factor, pitch, mask size, translations, flange pose sigmas,
/// every point finite and inside the image (1 px margin), labels inside the mask and not repeated.
Session parse_session(const std::string& text, const std::filesystem::path& file);

/// "" when `path` is a regular file (following symbolic links) or does not exist; otherwise what
/// it is ("a FIFO, not a regular file"). Never opens it.
std::string not_a_regular_file(const std::filesystem::path& path);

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
