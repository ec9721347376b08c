// The jog-and-calibrate procedure: from the pose the operator left the robot in, plan mask-viewing
// poses, visit each (move, settle, grab, detect), estimate as views arrive, stop early when the
// uncertainty target is met, solve, validate, return to the start pose, and hand back the result
// with the recorded session.
//
// With the adaptive plan (settings.plan.adaptive) the first views come from the fixed plan and each
// next pose is chosen by core::adaptive_step from the live estimate (core/next_view.hpp), up to
// plan.views views; the run stops early when the target is met or no candidate helps enough.
//
// It runs on a worker thread (run() blocks) and talks only to interfaces: robot::Robot,
// camera::Camera and a detector function. Every pose it commands was planned and checked by
// core::plan_views or core::choose_next_view against the limits and the predicted mask
// visibility, and is checked again right before it is commanded; the robot driver checks
// its own workspace box again before anything is sent. An abort, a link fault or an emergency stop
// ends the run with no further motion commanded but a stop; so does a camera that gives no frame
// in max_frameless_views views in a row (the next view is not commanded).
//
// Inside (src/procedure.cpp) a run is a class whose run() reads as the sequence: start (the start
// pose settled, the mask seen whole), plan, visit each view (move, settle, grab, detect, store into
// the recording, estimate, plan the next view), retake the views whose detection failed, solve
// (io::solve_and_validate), return. Every step returns how it ended as a value (a status and the
// operator's sentence); nothing is thrown for an abort or a fault. The per-view steps are shared
// with the check (src/view_steps.hpp).
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "handeye/camera/camera.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/plan.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "handeye/robot/blocking.hpp"
#include "handeye/robot/robot.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::procedure {

struct ProcedureSettings {
  /// eye_in_hand, or eye_to_hand: then base_T_mask below holds the taught flange_T_mask and
  /// flange_T_camera_guess the base_T_camera guess (setup.hpp's mounts).
  core::Setup setup = core::Setup::kEyeInHand;
  core::CameraModel camera;             ///< intrinsics guess (principal point held, f estimated)
  int image_width_px = 0;
  int image_height_px = 0;
  vision::MaskSpec mask;
  std::optional<core::Pose> base_T_mask;       ///< taught; absent: estimated (tilted plan)
  core::Pose flange_T_camera_guess = core::Pose::Identity();  ///< for planning only
  core::PlanOptions plan;               ///< kind is chosen from base_T_mask unless forced
  bool force_plan_kind = false;
  core::PlanLimits limits;             ///< limits.rotation included: the planner never asks for more
  /// The flange-carried transform's translation components held where the views cannot determine
  /// them (core::CalibrationOptions::given_flange_translation_m): flange_T_camera's in eye_in_hand
  /// (procedure.flange_t_camera_*_m), flange_T_mask's in eye_to_hand (procedure.flange_t_mask_*_m).
  std::array<std::optional<double>, 3> given_flange_translation_m;
  double speed_m_s = 0.05;
  /// How long pose reads, moves and stops are waited for (robot/blocking.hpp states the rule):
  /// reads and stops read_factor x response_timeout, a move its travel + settle + margin, at most
  /// max_move. The service fills it from robot.response_timeout_ms, procedure.settle_ms and
  /// procedure.move_timeout_ms.
  robot::WaitRule wait;
  /// The pose must stay within still_m / still_deg over this long before a frame is taken.
  std::chrono::milliseconds settle{150};
  double still_m = 5e-5;
  double still_deg = 0.01;
  std::chrono::milliseconds grab_timeout{3000};
  int grab_attempts = 2;                ///< per view, before the view is skipped
  /// Views in a row that give no frame (every grab attempt failed) before the calibration stops
  /// with the camera's name and the last reason, instead of moving the robot through every view
  /// with a dead camera. A view whose frame came but whose detection failed does not count.
  int max_frameless_views = 3;
  /// Discard the first frame after the pose settles: cameras that time-stamp on receipt (the GigE
  /// driver estimates the exposure start from it) may hand over a frame exposed during the move.
  bool discard_first_frame = true;

  int min_views = 6;
  /// Early stop once every rotation stddev (deg) and translation stddev (m) is below these
  /// (0: visit every planned view).
  double target_rotation_deg = 0.0;
  double target_translation_m = 0.0;
  double max_reprojection_rms_px = 3.0; ///< validation: a larger RMS fails the calibration
  /// Validation: leaving out any one view may move flange_T_camera by at most this many of its
  /// standard deviations on any axis (0: not checked).
  double max_leave_one_out_sigma = 3.0;
  double flange_translation_sigma_m = 0.0;  ///< reported flange pose noise, into the stddevs
  double flange_rotation_sigma_deg = 0.0;
  bool return_to_start = true;
};

struct Progress {
  std::string stage;        ///< "start", "planned", "view", "retry", "skipped", "estimate", "solved", "returned"
  int view = 0;             ///< 1-based index of the planned view
  int views_planned = 0;
  int views_used = 0;
  std::string message;
  std::optional<core::Pose> flange_T_camera;  ///< live estimate
  Eigen::Vector3d stddev_rotation_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d stddev_translation_m = Eigen::Vector3d::Zero();
};

using Detector = std::function<std::optional<std::vector<core::PointObservation>>(
    const vision::Image& image, const vision::MaskSpec& mask, std::string& reason)>;

/// Where a calibration's time went (seconds, summed over the views).
struct Timing {
  double total_s = 0.0;     ///< run() from start to return
  double move_s = 0.0;      ///< commanded moves until the robot reported them complete
  double settle_s = 0.0;    ///< waiting for the pose to be still (pose reads included)
  double grab_s = 0.0;      ///< from the grab request to the frame in hand (exposure, transfer)
  double detect_s = 0.0;    ///< mask detection and bias correction
  double estimate_s = 0.0;  ///< live estimates after each view (and the adaptive plan's choices)
  double solve_s = 0.0;     ///< the final solve and validation
  int frames = 0;           ///< frames grabbed (discarded ones included)
  int views = 0;            ///< views visited
};

/// How a calibration run ended. Only kSolved carries a result; every other status says which
/// thing stopped the run, and `Outcome::message` says it in a sentence for the operator (naming the
/// view, the camera, the register or the figure that failed).
enum class OutcomeStatus {
  kSolved,            ///< solved and validated: `result` is the candidate to store
  kAborted,           ///< the operator aborted (the robot stopped where it was)
  kRobotFault,        ///< the robot or its link: fault, emergency stop, move failed or timed out,
                      ///< pose unreadable, the flange never settled
  kCameraFailed,      ///< no frame in max_frameless_views views in a row
  kMaskNotFound,      ///< the start view: mask not detected, or no pose from it
  kPlanRefused,       ///< too few views fit the limits, or a planned view failed its re-check
  kTooFewViews,       ///< fewer than min_views views detected
  kDegenerate,        ///< the solver refused the views (core::CalibrationError)
  kValidationFailed,  ///< solved, but the reprojection RMS or the leave-one-out check failed
  kStoreFailed,       ///< solved, but the caller could not store the result (set by the service)
};
/// The status's name on the wire and in logs: "solved", "aborted", "robot_fault", ...
std::string_view to_string(OutcomeStatus status);

struct Outcome {
  OutcomeStatus status = OutcomeStatus::kAborted;
  std::string message;                          ///< why the calibration failed or was aborted ("" when solved)
  std::optional<core::CalibrationResult> result;
  io::ResultContext context;                    ///< session indices of the solver's views, leave-one-out
  /// What was seen: one view per detected frame (RecordedView::frame indexes `images`), the views
  /// refused with their reasons, the mask, camera guess, image size, declared sigmas and the plan.
  io::Recording recording;
  std::vector<vision::Image> images;            ///< the frames of the recording's views, in its order
  int moves_commanded = 0;
  Timing timing;
};

class CalibrationProcedure {
 public:
  CalibrationProcedure(robot::Robot& robot, camera::Camera& camera, Detector detector,
                       ProcedureSettings settings, std::function<void(const Progress&)> on_progress = {});

  /// Runs the whole procedure; blocks. `abort` is polled between steps and while waiting.
  Outcome run(const std::atomic<bool>& abort);

 private:
  robot::Robot& robot_;
  camera::Camera& camera_;
  Detector detector_;
  ProcedureSettings s_;
  std::function<void(const Progress&)> on_progress_;
};

/// The default detector: vision::detect with the mask spec, then (for dot grids whose dot
/// diameter is known) the perspective bias of the ellipse centres corrected with the camera guess.
Detector vision_detector(const core::CameraModel& camera);

/// Writes a recording into the new folder `name` under `sessions`: session.json and images/NNN.png
/// (view NNN's frame, `images[view.frame]`), every file through the confined directory (no link
/// followed). Returns the folder's path. Throws on failure (the caller removes the folder).
std::filesystem::path write_recorded_session(const io::ConfinedDir& sessions, const std::string& name, io::Recording recording,
                                             const std::vector<vision::Image>& images);

}  // namespace handeye::procedure
