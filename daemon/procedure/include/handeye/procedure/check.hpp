// Checking the stored calibration on new views (issue 13): from the pose the operator left the
// robot in, plan views the calibration did not use (core::plan_check_views: inside the limits,
// passing check_view_pose, apart from the recorded views), visit each (move, settle, grab, detect,
// with the calibration's settings, rules and view steps), return to the start pose, and test how well the
// stored result predicts the mask in them (core::check_prediction).
//
// Stoppable as the calibration is: `abort` is polled between steps and while waiting, an abort
// during a move stops the robot and nothing else is commanded (no return either); a link fault or
// an emergency stop ends the check with no further motion but a stop. Every pose is checked again
// with check_view_pose right before it is commanded.
#pragma once

#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "handeye/camera/camera.hpp"
#include "handeye/core/verify.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/robot/robot.hpp"

namespace handeye::procedure {

struct CheckSettings {
  /// The calibration's settings: camera guess, image size, mask, limits, plan options, speed, the
  /// wait rule, settling, grabbing (the calibration-only fields are not used).
  ProcedureSettings procedure;
  core::CheckPlanOptions plan;  ///< views, min_separation_m / _deg (plan is procedure.plan)
  double false_alarm_rate = 1e-3;
};

struct CheckOutcome {
  enum class Kind {
    kChecked,  ///< `check` holds the verdict and figures
    kFailed,   ///< nothing to check with, a fault, too few views detected: `error` says why
    kAborted,  ///< abort (robot stopped, no return): `error` says where
  };
  Kind kind = Kind::kFailed;
  OutcomeStatus failed = OutcomeStatus::kSolved;  ///< unless kChecked: the stopping step's status (robot_fault, ...)
  std::string error;
  std::optional<core::PredictionCheck> check;
  std::vector<core::View> views;   ///< the views checked (reported poses, detected points)
  std::vector<core::Pose> planned; ///< the poses planned, in visiting order
  int moves_commanded = 0;
  bool returned = false;           ///< back at the start pose
};

/// Runs the check; blocks. `recorded` are the calibration's recorded flange poses (its session).
CheckOutcome run_check(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const CheckSettings& settings,
                       const core::StoredModel& model, const std::vector<core::Pose>& recorded, const std::atomic<bool>& abort,
                       const std::function<void(const Progress&)>& on_progress = {});

}  // namespace handeye::procedure
