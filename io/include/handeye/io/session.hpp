// The session and result files (docs/formats.md): reading handeye-session/1, writing
// handeye-result/1. JSON stays inside io/: nothing here exposes a JSON type.
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/problem.hpp"
#include "handeye/core/verify.hpp"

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

/// One view of a recording that the solver may use: the flange pose the controller reported when
/// the pose was still, and the mask's points (or the image to detect them in).
struct RecordedView {
  core::Pose base_T_flange = core::Pose::Identity();
  std::optional<std::vector<core::PointObservation>> points;  ///< absent: detect in `image`
  std::optional<std::filesystem::path> image;                 ///< resolved against the session dir
  /// The frame the points came from, as an index into the frames the recording's maker kept (the
  /// procedure's Outcome::images); -1 when none is held in memory (a recording read from a file).
  /// Not in the file: there the frame is `image`.
  int frame = -1;
};

/// Why the procedure left a view out, by the step that refused it.
enum class RefusalKind {
  kNoFrame,      ///< the camera gave no frame in grab_attempts attempts
  kNotDetected,  ///< a frame came, the mask was not detected in it (vision's reason)
};
std::string_view to_string(RefusalKind kind);

/// A view the procedure visited and could not use, with the typed reason (its frame, if one came,
/// is not kept: the frames kept are those of `views`). Kept in memory only:
/// handeye-session/1 has no place for it (a recording's `views` are what the file holds), so a
/// recording read back has none.
struct RefusedView {
  int planned_view = 0;  ///< 1-based index of the planned view
  core::Pose base_T_flange = core::Pose::Identity();
  RefusalKind kind = RefusalKind::kNotDetected;
  std::string reason;
};

/// The poses a procedure planned (optional key `plan`): what it meant to visit, beside the views it
/// did visit.
struct SessionPlan {
  std::string kind;                         ///< the planner: "translations", "tilted", "adaptive"
  std::vector<core::Pose> base_T_flange;    ///< in the order planned
};

/// A recording: everything a calibration saw and declared, what the procedure appends to as it
/// runs, what io writes and reads as handeye-session/1 (docs/formats.md; the format is the one
/// sessions always had) and what solve_and_validate (solve.hpp) solves, online and offline alike.
/// It lives in io, not in the procedure, because `handeyectl solve`, the report and the benchmarks
/// read recordings from files without the daemon; the procedure builds one and hands it over.
struct Recording {
  std::filesystem::path file;            ///< the session.json read
  /// Camera on the flange (eye_in_hand, the default: key `setup` absent) or fixed in the cell
  /// (eye_to_hand: the mask rides on the flange).
  core::Setup setup = core::Setup::kEyeInHand;
  int image_width_px = 0;
  int image_height_px = 0;
  core::CameraModel camera;              ///< focal_length_px is the initial guess
  /// The mask (keys mask.type, rows, cols, pitch_m, and the dot diameters dot_diameter_m,
  /// origin_dot_diameter_m: 0 when not recorded, what the perspective bias correction of a
  /// replay's detection needs). The polarity is not recorded (kAuto).
  core::MaskSpec mask;
  /// The taught mask mount: base_T_mask (key mask.base_T_mask) in eye_in_hand, flange_T_mask (key
  /// mask.flange_T_mask) in eye_to_hand; absent: estimated.
  std::optional<core::Pose> base_T_mask;
  /// Noise of the reported flange poses (optional key flange_pose_sigma), per axis.
  double flange_translation_sigma_m = 0.0;
  double flange_rotation_sigma_deg = 0.0;
  std::vector<RecordedView> views;
  std::vector<RefusedView> refused;      ///< in memory only (see RefusedView)
  std::optional<SessionPlan> plan;       ///< absent: not recorded
  /// Translation components of what the flange carries (flange_mount_name below) given because the
  /// views cannot determine them (core::CalibrationOptions::given_flange_translation_m; the daemon's
  /// procedure.flange_t_camera_*_m / flange_t_mask_*_m): optional key
  /// given_translation_m.<flange mount> = {"x": m, "y": m, "z": m}, any of the three. A replay
  /// (solve_and_validate) holds them as the recording procedure did.
  std::array<std::optional<double>, 3> given_flange_translation_m;
};

/// The transform the flange carries, whose translation given_flange_translation_m gives:
/// "flange_T_camera" (eye_in_hand: the camera's mount), "flange_T_mask" (eye_to_hand: the mask's).
std::string flange_mount_name(core::Setup setup);

/// Views the solver holds already (points, no image, no frame) as a recording's views, in order.
std::vector<RecordedView> recorded_views(const std::vector<core::View>& views);

/// The names older code uses for the same types (the file is still a "session").
using Session = Recording;
using SessionView = RecordedView;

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
  /// Image size the intrinsics refer to (written as camera.image_size_px when both are > 0).
  int image_width_px = 0;
  int image_height_px = 0;
};

/// Finds the mask in a view that carries an image but no points: the labelled points, or nullopt
/// with `reason` set. An empty function refuses such views.
using ViewDetector = std::function<std::optional<std::vector<core::PointObservation>>(
    const SessionView& view, const Session& session, std::string& reason)>;

/// A recording as the solver's problem: every view with points (detected where it has only an
/// image), and the context that maps the solver's views back to the recording's.
struct SessionProblem {
  core::CalibrationProblem problem;
  ResultContext context;  ///< session_index, views_rejected_before_solve, image size
};
/// The one conversion of a recording into the solver's problem (the daemon, `handeyectl solve`,
/// the report and the benchmarks all use it, through solve_and_validate where they solve): the
/// camera guess, mask, taught mask pose, image size and declared flange pose sigmas, and the
/// views. Views that cannot be detected are listed in context.views_rejected_before_solve with
/// their reasons (the problem may end up with no view).
SessionProblem session_problem(const Recording& recording, const ViewDetector& detector);

/// The result as handeye-result/1 JSON text (pretty-printed).
std::string result_to_json(const core::CalibrationResult& result, const ResultContext& context);

/// A section of a result that this reader does not model field by field (one a newer solver
/// writes, such as an error budget or a verdict): its leaves in file order, each as a dotted path
/// below the section and the value as text (strings unquoted, numbers as written).
struct ResultSection {
  std::string key;  ///< the section's key in the file, e.g. "error_budget" or "camera.model"
  std::vector<std::pair<std::string, std::string>> rows;
};

/// Per used view: the solver's reprojection RMS.
struct ResultViewRms {
  int view = 0;  ///< session index
  double rms_px = 0.0;
};

/// The covariance of a result's global unknowns (rad, m, px), in the order of `names`.
struct UnknownsCovariance {
  std::vector<std::string> names;
  Eigen::MatrixXd matrix;
};

/// A stored result (handeye-result/1) read back: what exports and the report show. Every consumer
/// of a result file reads it through parse_result.
struct StoredResult {
  std::string file;                        ///< the file read (for messages)
  /// Key `setup` (absent in files written before eye_to_hand: eye_in_hand). In eye_to_hand the
  /// file's keys are base_T_camera and flange_T_mask; they are read into the two mounts below.
  core::Setup setup = core::Setup::kEyeInHand;
  core::Pose flange_T_camera = core::Pose::Identity();  ///< the camera's mount (base_T_camera in eye_to_hand)
  core::Pose base_T_mask = core::Pose::Identity();      ///< the mask's mount (flange_T_mask in eye_to_hand)
  bool mask_pose_estimated = false;
  core::CameraModel camera;                ///< after the solve (pixel_size_m when recorded)
  int image_width_px = 0;                  ///< camera.image_size_px; 0 when not recorded
  int image_height_px = 0;
  core::StandardDeviations stddev;
  /// covariance.flange_T_camera (covariance.base_T_camera in eye_to_hand): translation x y z (m)
  /// then rotation about the mount's x y z axes (rad); absent in results of a linear-only solve and in older files.
  std::optional<Eigen::Matrix<double, 6, 6>> flange_T_camera_covariance;
  /// covariance.unknowns: every global unknown's, named in the solver's order (refine.hpp); absent
  /// in results of a linear-only solve and in files written before issue 13.
  std::optional<UnknownsCovariance> unknowns_covariance;
  double reprojection_rms_px = 0.0;
  int views_used = 0;
  int points_used = 0;
  std::vector<ResultViewRms> views;
  std::vector<core::ViewRejection> views_rejected;  ///< session indices
  std::optional<core::LinearEstimate> linear;       ///< stages.linear
  bool refined = false;
  std::optional<core::RefineResult> solver;         ///< iterations, converged, huber, sigma
  /// validation.leave_one_out (view indices are the session's; a null `normalised` is +infinity).
  std::optional<core::LeaveOneOut> leave_one_out;
  /// Sections written by newer solvers, when present: the error budget, the verdict, the weakest
  /// direction and notes for the operator, the camera model chosen (`camera.model`), the
  /// estimated noise components, the jackknife figures (`jackknife`, or
  /// `validation.leave_one_out.jackknife`).
  std::optional<ResultSection> error_budget, verdict, weakest_direction, notes, camera_model, noise, jackknife;
  /// Any other top-level key this reader does not know, in file order.
  std::vector<ResultSection> other_sections;
};

/// Reads a handeye-result/1 text; throws InputError naming the file, the JSON path and the rule.
/// Keys it does not know are kept (other_sections), not refused: results from newer solvers read.
StoredResult parse_result(const std::string& result_json, const std::string& file);

/// What a check of a stored result predicts from (core/verify.hpp): its estimate, covariance.unknowns
/// and the noise section's pixel and flange pose sigmas. Throws InputError naming the file and the
/// missing key (a result written before issue 13, or of a linear-only solve, has no
/// covariance.unknowns: calibrate again).
core::StoredModel stored_model(const StoredResult& result);

}  // namespace handeye::io
