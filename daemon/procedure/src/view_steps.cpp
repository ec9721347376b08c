#include "view_steps.hpp"

#include <algorithm>
#include <thread>

#include "handeye/core/rotation.hpp"

namespace handeye::procedure {

namespace {

using Clock = std::chrono::steady_clock;

}  // namespace

ViewSteps::ViewSteps(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const ProcedureSettings& settings,
                     const std::atomic<bool>& abort, Timing* timing)
    : robot_(robot),
      camera_(camera),
      detector_(detector),
      s_(settings),
      abort_(abort),
      timing_(timing),
      arm_(robot, settings.wait, &abort) {}

StepResult ViewSteps::robot_ready() {
  const auto st = robot_.status();
  if (st.state == robot::LinkState::kFault || st.state == robot::LinkState::kEmergencyStop) {
    return Stop{OutcomeStatus::kRobotFault, std::string("robot is in ") + std::string(robot::to_string(st.state)) + ": " + st.reason};
  }
  return std::nullopt;
}

StepResult ViewSteps::read_pose(robot::FlangeSample& sample) {
  const robot::PoseResult r = arm_.read_pose();
  if (r.error.code == robot::ErrorCode::kAborted && abort_.load()) return Stop{OutcomeStatus::kAborted, "aborted"};
  if (r.error.code == robot::ErrorCode::kTimeout) return Stop{OutcomeStatus::kRobotFault, r.error.message};
  if (!r.ok()) return Stop{OutcomeStatus::kRobotFault, "cannot read the flange pose: " + r.error.message};
  sample = *r.sample;
  return std::nullopt;
}

StepResult ViewSteps::settle(robot::FlangeSample& still) {
  const Stopwatch sw(timing_ ? &timing_->settle_s : nullptr);
  robot::FlangeSample a;
  if (StepResult stop = read_pose(a)) return stop;
  for (int i = 0; i < 50; ++i) {
    const auto until = Clock::now() + s_.settle;
    for (auto now = Clock::now(); now < until; now = Clock::now()) {  // to the settle time, not past it
      if (abort_.load()) return Stop{OutcomeStatus::kAborted, "aborted"};
      std::this_thread::sleep_until(std::min(until, now + std::chrono::milliseconds(5)));
    }
    robot::FlangeSample b;
    if (StepResult stop = read_pose(b)) return stop;
    if (core::translation_error_m(a.base_T_flange, b.base_T_flange) <= s_.still_m &&
        core::rotation_error_deg(a.base_T_flange, b.base_T_flange) <= s_.still_deg) {
      still = b;
      return std::nullopt;
    }
    a = b;
  }
  return Stop{OutcomeStatus::kRobotFault, "the flange pose did not settle"};
}

StepResult ViewSteps::check_pose(const core::Pose& target, const core::PlanScene& scene, const std::string& what) const {
  const core::PoseCheck c = core::check_view_pose(target, scene, s_.limits, s_.plan.margin_px);
  if (!c.ok()) return Stop{OutcomeStatus::kPlanRefused, what + " failed its check: " + c.reason};
  return std::nullopt;
}

StepResult ViewSteps::start_move(const core::Pose& target, const core::PlanScene& scene, const std::string& what) {
  if (StepResult stop = check_pose(target, scene, what)) return stop;
  command(target);
  return std::nullopt;
}

void ViewSteps::start_return(const core::Pose& start) { command(start); }

void ViewSteps::command(const core::Pose& target) {
  robot::MoveRequest req = s_.wait.request(sent_to_, target, s_.speed_m_s);
  req.timeout = std::max(req.timeout, s_.wait.move_bound(was_at_, target, s_.speed_m_s));
  was_at_ = sent_to_;
  sent_to_ = target;
  ++moves_;
  pending_ = arm_.start_move(req);
}

robot::MoveResult ViewSteps::finish_return() {
  const Clock::time_point commanded = pending_.commanded();
  const robot::MoveResult r = arm_.finish(pending_);
  if (timing_) timing_->move_s += std::chrono::duration<double>(Clock::now() - commanded).count();
  return r;
}

StepResult ViewSteps::finish_move() {
  const robot::MoveResult r = finish_return();
  if (r.ok()) return std::nullopt;
  if (abort_.load()) {
    // The operator's abort stopped the move; a controller may report that stop as its own
    // condition (the PiPER arm over CAN goes to its emergency stop), which is the abort still.
    if (r.error.code == robot::ErrorCode::kAborted) return Stop{OutcomeStatus::kAborted, r.error.message};
    return Stop{OutcomeStatus::kAborted, std::string("aborted; the move ended with ") + std::string(robot::to_string(r.error.code)) +
                                             ": " + r.error.message};
  }
  if (r.error.code == robot::ErrorCode::kTimeout) return Stop{OutcomeStatus::kRobotFault, r.error.message};
  return Stop{OutcomeStatus::kRobotFault,
              std::string("move failed: ") + std::string(robot::to_string(r.error.code)) + ": " + r.error.message};
}

void ViewSteps::stop() {
  (void)arm_.stop();
  pending_ = robot::BlockingRobot::Pending();
}

bool ViewSteps::may_move() const {
  if (abort_.load()) return false;
  const auto st = robot_.status();
  return st.state == robot::LinkState::kReady || st.state == robot::LinkState::kMoving;
}

bool ViewSteps::grab(vision::Image& image, std::string& reason) {
  for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts); ++attempt) {
    try {
      const Stopwatch sw(timing_ ? &timing_->grab_s : nullptr);
      image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
      if (timing_) ++timing_->frames;
      if (s_.discard_first_frame) {
        image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
        if (timing_) ++timing_->frames;
      }
      return true;
    } catch (const camera::CameraError& e) {
      reason = std::string("frame: ") + e.what();
    }
  }
  return false;
}

std::optional<std::vector<core::PointObservation>> ViewSteps::detect(const vision::Image& image, std::string& reason) {
  const Stopwatch sw(timing_ ? &timing_->detect_s : nullptr);
  try {
    return detector_(image, s_.mask, reason);
  } catch (const std::exception& e) {
    reason = std::string("detection failed: ") + e.what();
    return std::nullopt;
  }
}

}  // namespace handeye::procedure
