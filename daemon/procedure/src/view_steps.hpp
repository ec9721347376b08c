// The steps of one view that the calibration and the check share (private to the procedure):
// move to a pose (with the safety re-check right before it is commanded), settle, grab, detect,
// stop, and whether the robot may move at all. Each step returns how it ended as a value: nullopt
// when it succeeded, otherwise a Stop with the run's status and the operator's sentence. Nothing
// here throws for a fault or an abort.
//
// Where the robot may be is tracked here: between the last two poses it was sent to (the start pose
// until it moves); a move's timeout is the larger of the wait rule's bounds from either. Every move
// goes through start_move (pose re-checked with check_view_pose against the scene and the limits,
// then commanded), and a move in flight is stopped by finish_move on a timeout or an abort.
#pragma once

#include <atomic>
#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include "handeye/core/plan.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/robot/blocking.hpp"

namespace handeye::procedure {

/// Adds the time until it goes out of scope to a total (none when null).
class Stopwatch {
 public:
  explicit Stopwatch(double* total) : total_(total), t0_(std::chrono::steady_clock::now()) {}
  ~Stopwatch() {
    if (total_) *total_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  }
  Stopwatch(const Stopwatch&) = delete;
  Stopwatch& operator=(const Stopwatch&) = delete;

 private:
  double* total_;
  std::chrono::steady_clock::time_point t0_;
};

/// How a step ended the run: the status and the sentence for the operator.
struct Stop {
  OutcomeStatus status;
  std::string message;
};
using StepResult = std::optional<Stop>;  ///< nullopt: the step succeeded

class ViewSteps {
 public:
  /// `timing` may be null (not measured); `abort` and everything referenced must outlive this.
  ViewSteps(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const ProcedureSettings& settings,
            const std::atomic<bool>& abort, Timing* timing);

  /// A fault or an emergency stop before anything is commanded.
  StepResult robot_ready();
  StepResult read_pose(robot::FlangeSample& sample);
  /// Waits until two reads settle-time apart agree within still_m / still_deg.
  StepResult settle(robot::FlangeSample& still);
  /// Where the robot is known to be (the start pose, settled): the origin of the next move's bound.
  void set_position(const core::Pose& base_T_flange) { was_at_ = sent_to_ = base_T_flange; }
  /// Checks `target` with check_view_pose against `scene`, the limits and margin_px; `what` names
  /// it in the refusal ("planned view 3").
  [[nodiscard]] StepResult check_pose(const core::Pose& target, const core::PlanScene& scene, const std::string& what) const;
  /// check_pose, then commands the move; returns at once. One move in flight at most.
  StepResult start_move(const core::Pose& target, const core::PlanScene& scene, const std::string& what);
  /// Commands a move without a view check: the return to the start pose, the one pose that is not a
  /// view (it is where the operator left the robot).
  void start_return(const core::Pose& start);
  /// Waits for the move in flight (a timeout or an abort stops the robot there).
  StepResult finish_move();
  /// Waits for the move in flight whatever happens; the robot's answer (the return's end).
  robot::MoveResult finish_return();
  [[nodiscard]] bool moving() const { return pending_.active(); }
  /// Stops the robot (after a failure, while a move may be in flight) and forgets the move.
  void stop();
  /// Not aborted, and the link and the controller allow motion.
  [[nodiscard]] bool may_move() const;
  /// A frame exposed after now (grab_attempts attempts, the first frame discarded when so
  /// configured); false with `reason` when none came.
  bool grab(vision::Image& image, std::string& reason);
  /// The mask's points in `image`, or nullopt with `reason` (the detector's exceptions caught).
  std::optional<std::vector<core::PointObservation>> detect(const vision::Image& image, std::string& reason);
  [[nodiscard]] int moves_commanded() const { return moves_; }

 private:
  void command(const core::Pose& target);

  robot::Robot& robot_;
  camera::Camera& camera_;
  const Detector& detector_;
  const ProcedureSettings& s_;
  const std::atomic<bool>& abort_;
  Timing* timing_;
  robot::BlockingRobot arm_;
  core::Pose was_at_ = core::Pose::Identity();
  core::Pose sent_to_ = core::Pose::Identity();
  robot::BlockingRobot::Pending pending_;
  int moves_ = 0;
};

}  // namespace handeye::procedure
