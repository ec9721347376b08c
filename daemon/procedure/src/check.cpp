#include "handeye/procedure/check.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "view_steps.hpp"

namespace handeye::procedure {

namespace {

core::PlanScene scene_at(const core::Pose& start, const ProcedureSettings& s, const core::StoredModel& model) {
  core::PlanScene scene;
  scene.setup = model.setup;
  scene.start_base_T_flange = start;
  scene.flange_T_camera = model.flange_T_camera;
  scene.base_T_mask = model.base_T_mask;
  scene.camera = model.camera;
  scene.image_width_px = s.image_width_px;
  scene.image_height_px = s.image_height_px;
  scene.mask = s.mask;
  return scene;
}

/// A step's Stop as the check's kind: an abort, or a failure (fault, refused pose, too few views).
CheckOutcome::Kind kind_of(const Stop& stop) {
  return stop.status == OutcomeStatus::kAborted ? CheckOutcome::Kind::kAborted : CheckOutcome::Kind::kFailed;
}

/// One check run, with the calibration's view steps (view_steps.hpp): move with the pose re-checked
/// right before it is commanded, settle, grab, detect.
class CheckRun {
 public:
  CheckRun(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const CheckSettings& settings,
           const core::StoredModel& model, const std::vector<core::Pose>& recorded, const std::atomic<bool>& abort,
           const std::function<void(const Progress&)>& on_progress)
      : c_(settings), s_(settings.procedure), model_(model), recorded_(recorded), abort_(abort), on_progress_(on_progress),
        steps_(robot, camera, detector, settings.procedure, abort, nullptr) {}

  CheckOutcome run();

 private:
  StepResult start();
  StepResult plan();
  StepResult visit(int k);
  StepResult judge();
  void return_to_start();
  void progress(const Progress& p) const {
    if (on_progress_) on_progress_(p);
  }
  [[nodiscard]] int planned() const { return static_cast<int>(out_.planned.size()); }

  const CheckSettings& c_;
  const ProcedureSettings& s_;
  const core::StoredModel& model_;
  const std::vector<core::Pose>& recorded_;
  const std::atomic<bool>& abort_;
  const std::function<void(const Progress&)>& on_progress_;
  ViewSteps steps_;
  CheckOutcome out_;
  core::Pose start_ = core::Pose::Identity();
  bool started_ = false;     ///< the start pose was read
  core::PlanScene scene_;
  std::string last_reason_;  ///< why the latest view was skipped
};

CheckOutcome CheckRun::run() {
  StepResult stop;
  try {
    stop = start();
    if (!stop) stop = plan();
    for (int k = 0; !stop && k < planned(); ++k) stop = visit(k);
    if (!stop) stop = judge();
  } catch (const std::invalid_argument& e) {
    stop = Stop{OutcomeStatus::kPlanRefused, e.what()};
  }
  if (stop) {
    out_.kind = kind_of(*stop);
    out_.failed = stop->status;
    out_.error = stop->message;
    if (steps_.moves_commanded() > 0) steps_.stop();  // nothing but a stop after a failure
  } else {
    out_.kind = CheckOutcome::Kind::kChecked;
  }
  return_to_start();
  out_.moves_commanded = steps_.moves_commanded();
  return std::move(out_);
}

StepResult CheckRun::start() {
  if (StepResult stop = steps_.robot_ready()) return stop;
  robot::FlangeSample still;
  if (StepResult stop = steps_.settle(still)) return stop;
  start_ = still.base_T_flange;
  steps_.set_position(start_);
  started_ = true;
  progress({"start", 0, 0, 0, "start pose read", std::nullopt, {}, {}});
  return std::nullopt;
}

// Views the calibration did not use, inside the limits, planned in the stored result's scene.
StepResult CheckRun::plan() {
  scene_ = scene_at(start_, s_, model_);
  core::CheckPlanOptions po = c_.plan;
  po.plan = s_.plan;
  if (!s_.force_plan_kind) po.plan.kind = model_.mask_pose_estimated ? core::PlanOptions::Kind::kTilted : core::PlanOptions::Kind::kTranslations;
  const core::CheckPlan plan = core::plan_check_views(scene_, s_.limits, po, recorded_);
  out_.planned = plan.base_T_flange;
  if (planned() == 0) {
    return Stop{OutcomeStatus::kPlanRefused, "no check view fits the limits apart from the calibration's views" +
                                                 (plan.rejected.empty() ? std::string() : " (first refused: " + plan.rejected.front().reason + ")")};
  }
  progress({"planned", 0, planned(), 0, std::to_string(planned()) + " check views planned", std::nullopt, {}, {}});
  return std::nullopt;
}

// Check view k: move (the pose checked right before), settle, grab and detect; skipped when the
// mask is not found in grab_attempts frames.
StepResult CheckRun::visit(int k) {
  if (abort_.load()) return Stop{OutcomeStatus::kAborted, "aborted"};
  const core::Pose& target = out_.planned[static_cast<std::size_t>(k)];
  if (StepResult stop = steps_.start_move(target, scene_, "check view " + std::to_string(k + 1))) return stop;
  if (StepResult stop = steps_.finish_move()) return stop;
  robot::FlangeSample still;
  if (StepResult stop = steps_.settle(still)) return stop;
  std::optional<std::vector<core::PointObservation>> points;
  for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts) && !points; ++attempt) {
    vision::Image image;
    if (!steps_.grab(image, last_reason_)) break;
    points = steps_.detect(image, last_reason_);
  }
  if (!points) {
    progress({"skipped", k + 1, planned(), static_cast<int>(out_.views.size()), last_reason_, std::nullopt, {}, {}});
    spdlog::warn("check view {} of {} skipped: {}", k + 1, planned(), last_reason_);
    return std::nullopt;
  }
  out_.views.push_back({still.base_T_flange, std::move(*points)});
  progress({"view", k + 1, planned(), static_cast<int>(out_.views.size()),
            std::to_string(out_.views.back().points.size()) + " mask points detected", std::nullopt, {}, {}});
  return std::nullopt;
}

// Half the planned views (at least one) must have been detected; then the stored result's
// prediction is tested on them.
StepResult CheckRun::judge() {
  const int need = std::max(1, (planned() + 1) / 2);
  if (static_cast<int>(out_.views.size()) < need) {
    return Stop{OutcomeStatus::kTooFewViews, "too few check views detected: " + std::to_string(out_.views.size()) + " of " +
                                                 std::to_string(planned()) + " (need " + std::to_string(need) + "; last: " + last_reason_ + ")"};
  }
  out_.check = core::check_prediction(model_, scene_.mask, out_.views, c_.false_alarm_rate);
  return std::nullopt;
}

// Back to the start pose, unless aborted or the link or the controller forbids motion; an abort
// during the return makes a finished check an aborted one.
void CheckRun::return_to_start() {
  if (!started_ || steps_.moves_commanded() == 0 || !steps_.may_move() || out_.kind == CheckOutcome::Kind::kAborted) return;
  robot::FlangeSample here;
  StepResult stop = steps_.read_pose(here);
  if (!stop) {
    steps_.set_position(here.base_T_flange);
    steps_.start_return(start_);
    stop = steps_.finish_move();
  }
  out_.returned = !stop;
  if (stop && out_.kind == CheckOutcome::Kind::kChecked && stop->status == OutcomeStatus::kAborted) {
    out_.kind = CheckOutcome::Kind::kAborted;
    out_.failed = stop->status;
    out_.error = "aborted during the return to the start pose: " + stop->message;
    spdlog::warn("check aborted during the return to the start pose: {}", stop->message);
  }
  progress({"returned", 0, 0, 0, out_.returned ? "back at the start pose" : "could not return to the start pose", std::nullopt, {}, {}});
}

}  // namespace

CheckOutcome run_check(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const CheckSettings& settings,
                       const core::StoredModel& model, const std::vector<core::Pose>& recorded, const std::atomic<bool>& abort,
                       const std::function<void(const Progress&)>& on_progress) {
  CheckRun r(robot, camera, detector, settings, model, recorded, abort, on_progress);
  return r.run();
}

}  // namespace handeye::procedure
