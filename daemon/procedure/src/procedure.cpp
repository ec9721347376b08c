#include "handeye/procedure/procedure.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/solve.hpp"
#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"
#include "view_sequence.hpp"
#include "view_steps.hpp"

namespace handeye::procedure {

std::string_view to_string(OutcomeStatus status) {
  switch (status) {
    case OutcomeStatus::kSolved: return "solved";
    case OutcomeStatus::kAborted: return "aborted";
    case OutcomeStatus::kRobotFault: return "robot_fault";
    case OutcomeStatus::kCameraFailed: return "camera_failed";
    case OutcomeStatus::kMaskNotFound: return "mask_not_found";
    case OutcomeStatus::kPlanRefused: return "plan_refused";
    case OutcomeStatus::kTooFewViews: return "too_few_views";
    case OutcomeStatus::kDegenerate: return "degenerate";
    case OutcomeStatus::kValidationFailed: return "validation_failed";
    case OutcomeStatus::kStoreFailed: return "store_failed";
  }
  return "unknown";
}

CalibrationProcedure::CalibrationProcedure(robot::Robot& robot, camera::Camera& camera, Detector detector,
                                           ProcedureSettings settings, std::function<void(const Progress&)> on_progress)
    : robot_(robot),
      camera_(camera),
      detector_(std::move(detector)),
      s_(std::move(settings)),
      on_progress_(std::move(on_progress)) {}

namespace {

using Clock = std::chrono::steady_clock;
using Points = std::vector<core::PointObservation>;

/// Where a run is: the step it is in, what it has done, and (when it ended early) why.
struct RunState {
  enum class Step { kStart, kPlan, kVisit, kRetake, kSolve, kReturn, kDone };
  static constexpr const char* kStepNames[] = {"start", "plan", "visit", "retake", "solve", "return", "done"};
  Step step = Step::kStart;
  core::Pose start = core::Pose::Identity();  ///< the pose the operator left the robot in
  int decided = 0;                            ///< views whose pose is decided
  std::vector<int> deferred;                  ///< views whose detection failed: taken again at the end
  std::vector<int> frameless;                 ///< the latest views in a row that gave no frame (1-based)
  bool target_met = false;                    ///< the uncertainty target: no further view
  bool returning = false;                     ///< the move in flight is the return to the start pose
  std::optional<Stop> fault;                  ///< how the run ended when it did not solve
};

/// One calibration run: the steps as members, the state explicit. run() reads as the sequence.
class Run {
 public:
  Run(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const ProcedureSettings& settings,
      const std::function<void(const Progress&)>& on_progress, const std::atomic<bool>& abort)
      : s_(settings), on_progress_(on_progress), abort_(abort), steps_(robot, camera, detector, settings, abort, &out_.timing),
        camera_(camera) {}

  Outcome run();

 private:
  StepResult start();
  StepResult plan();
  void start_scene();
  StepResult visit_planned();
  StepResult visit(int k);
  StepResult retake_deferred();
  StepResult solve();
  void return_to_start();

  StepResult move_to_view(int k);
  StepResult count_frame(bool grabbed, int k, const std::string& reason);
  StepResult grab_and_detect(int k, vision::Image& image, std::optional<Points>& points, std::string& reason);
  bool plan_next_view(int k);
  void store(const robot::FlangeSample& still, Points points, vision::Image image);
  bool estimate(int k);
  bool meets_target(const Progress& p) const;
  void live_estimate(Progress& p, bool fresh);
  [[nodiscard]] bool may_return() const;
  void progress(const Progress& p) const {
    if (on_progress_) on_progress_(p);
  }
  [[nodiscard]] int used() const { return static_cast<int>(problem_.views.size()); }

  const ProcedureSettings& s_;
  const std::function<void(const Progress&)>& on_progress_;
  const std::atomic<bool>& abort_;
  Outcome out_;
  ViewSteps steps_;
  camera::Camera& camera_;
  RunState state_;
  std::optional<core::SingleViewPose> single_;  ///< the start view's pose
  core::PlanScene scene_;                       ///< what the plan and the pose checks assume
  core::PlanOptions plan_options_;
  std::optional<ViewSequence> views_;
  int planned_ = 0;
  core::CalibrationProblem problem_;            ///< the recording's views so far, as the solver's problem
  // Live estimates choose the camera model and the weighting at 3 views and then each time the
  // views have grown by half, and reuse them in between; the final solve chooses again.
  std::optional<core::CalibrationResult> live_result_;
  std::optional<core::CameraModelSpec> live_model_;
  core::PoseWeighting live_weighting_ = core::PoseWeighting::kNoiseModel;
  std::size_t next_choice_ = 0;
  bool live_fresh_ = false;  ///< the last live estimate chose its model and weighting afresh
};

Outcome Run::run() {
  const auto started = Clock::now();
  io::Recording& rec = out_.recording;
  rec.setup = s_.setup;
  rec.image_width_px = s_.image_width_px;
  rec.image_height_px = s_.image_height_px;
  rec.camera = s_.camera;
  rec.mask = s_.mask;  // with the dot diameters: what a replay's bias correction needs
  rec.base_T_mask = s_.base_T_mask;
  rec.flange_translation_sigma_m = s_.flange_translation_sigma_m;
  rec.flange_rotation_sigma_deg = s_.flange_rotation_sigma_deg;
  rec.given_flange_translation_m = s_.given_flange_translation_m;  // the solve below holds them from here
  try {
    state_.fault = start();
    if (!state_.fault) state_.fault = plan();
    if (!state_.fault) state_.fault = visit_planned();
    if (!state_.fault) state_.fault = retake_deferred();
    if (!state_.fault) state_.fault = solve();
  } catch (const core::CalibrationError& e) {
    state_.fault = Stop{OutcomeStatus::kDegenerate, std::string("calibration refused: ") + e.what()};
  }
  if (state_.fault) {
    out_.status = state_.fault->status;
    out_.message = state_.fault->message;
    spdlog::debug("calibration ended in its {} step with {} views used: {}", RunState::kStepNames[static_cast<int>(state_.step)],
                  used(), out_.message);
  }
  return_to_start();
  state_.step = RunState::Step::kDone;
  out_.moves_commanded = steps_.moves_commanded();
  out_.timing.total_s = std::chrono::duration<double>(Clock::now() - started).count();
  return std::move(out_);
}

// The start pose, settled, and the start view: the mask must be seen whole before anything moves.
StepResult Run::start() {
  state_.step = RunState::Step::kStart;
  if (StepResult stop = steps_.robot_ready()) return stop;
  robot::FlangeSample still;
  if (StepResult stop = steps_.settle(still)) return stop;
  state_.start = still.base_T_flange;
  steps_.set_position(state_.start);
  progress({"start", 0, 0, 0, "start pose read", std::nullopt, {}, {}});
  vision::Image first;
  std::string reason;
  std::optional<Points> points;
  if (StepResult stop = grab_and_detect(-1, first, points, reason)) return stop;
  if (!points) return Stop{OutcomeStatus::kMaskNotFound, "mask not found at the start pose: " + reason};
  const core::View v0{state_.start, *points};
  try {
    single_ = core::single_view_pose(v0, s_.mask, s_.camera);
  } catch (const core::CalibrationError& e) {
    return Stop{OutcomeStatus::kMaskNotFound, std::string("start view gives no pose: ") + e.what()};
  }
  return std::nullopt;
}

// The mounts the plan starts from: the taught mask and the start view give the camera's mount
// (eq. 18); without it, the camera mount's guess and the start view give the mask's.
//   eye_in_hand: base_T_mask   = start * flange_T_camera * camera_T_mask
//   eye_to_hand: base_T_camera = start * flange_T_mask * mask_T_camera
void Run::start_scene() {
  const core::Pose& mask_T_camera = single_->mask_T_camera;
  const bool to_hand = s_.setup == core::Setup::kEyeToHand;
  if (s_.base_T_mask) {
    scene_.base_T_mask = *s_.base_T_mask;
    scene_.flange_T_camera = to_hand ? core::Pose(state_.start * *s_.base_T_mask * mask_T_camera)
                                     : core::Pose(state_.start.inverse() * *s_.base_T_mask * mask_T_camera);
  } else {
    scene_.flange_T_camera = s_.flange_T_camera_guess;
    scene_.base_T_mask = to_hand ? core::Pose(state_.start.inverse() * s_.flange_T_camera_guess * mask_T_camera.inverse())
                                 : core::Pose(state_.start * s_.flange_T_camera_guess * mask_T_camera.inverse());
  }
}

// The scene from the start view (and the taught mask, when there is one) and the views planned in it.
StepResult Run::plan() {
  state_.step = RunState::Step::kPlan;
  scene_.start_base_T_flange = state_.start;
  scene_.camera = s_.camera;
  scene_.camera.focal_length_px = single_->focal_length_px;
  scene_.image_width_px = s_.image_width_px;
  scene_.image_height_px = s_.image_height_px;
  scene_.mask = s_.mask;
  plan_options_ = s_.plan;
  scene_.setup = s_.setup;
  start_scene();
  if (!s_.force_plan_kind) plan_options_.kind = s_.base_T_mask ? core::PlanOptions::Kind::kTranslations : core::PlanOptions::Kind::kTilted;
  const core::Plan plan = core::plan_views(scene_, s_.limits, plan_options_);
  const int fixed_views = static_cast<int>(plan.base_T_flange.size());
  views_.emplace(plan, plan_options_, s_.target_rotation_deg, s_.target_translation_m, s_.min_views);
  out_.recording.plan = io::SessionPlan{views_->kind(), views_->poses()};
  planned_ = views_->planned();
  progress({"planned", 0, planned_, 0, views_->summary(), std::nullopt, {}, {}});
  if (fixed_views < s_.min_views) {
    return Stop{OutcomeStatus::kPlanRefused, "only " + std::to_string(fixed_views) + " views fit the limits (need " +
                                                 std::to_string(s_.min_views) + ")" +
                                                 (plan.rejected.empty() ? std::string() : ": " + plan.rejected.front().reason)};
  }
  problem_ = io::session_problem(out_.recording, {}).problem;  // no view yet: the camera, mask, sigmas
  return std::nullopt;
}

// Each view: arrive, settle, grab; then, when its pose is already decided, the next move is
// commanded and this frame is detected and solved while the robot travels (the adaptive plan
// decides a chosen view's pose only once this view's estimate is in). A frame whose detection
// fails is taken again at the end.
StepResult Run::visit_planned() {
  state_.step = RunState::Step::kVisit;
  if (plan_next_view(0)) {
    state_.decided = 1;
    if (core::translation_error_m(views_->poses().front(), state_.start) > 1e-6) {
      if (StepResult stop = move_to_view(0)) return stop;
    } else {  // already there: checked all the same
      if (StepResult stop = steps_.check_pose(views_->poses().front(), scene_, "planned view 1")) return stop;
      ++out_.timing.views;
    }
  }
  for (int k = 0; k < state_.decided && !state_.target_met; ++k) {
    if (StepResult stop = visit(k)) return stop;
  }
  if (steps_.moving()) return steps_.finish_move();  // stopped early: the robot completes the move it is on
  return std::nullopt;
}

StepResult Run::visit(int k) {
  if (k > 0 && !steps_.moving()) {  // decided after the last estimate
    if (StepResult stop = move_to_view(k)) return stop;
  }
  if (steps_.moving()) {
    if (StepResult stop = steps_.finish_move()) return stop;  // "aborted during a move (robot stopped)" on abort
  }
  if (abort_.load()) return Stop{OutcomeStatus::kAborted, "aborted"};
  robot::FlangeSample still;
  if (StepResult stop = steps_.settle(still)) return stop;
  vision::Image image;
  std::string reason;
  const bool grabbed = steps_.grab(image, reason);
  if (StepResult stop = count_frame(grabbed, k, reason)) return stop;  // a dead camera stops the run before the next move
  if (views_->known(k + 1) && plan_next_view(k + 1)) {
    ++state_.decided;
    if (StepResult stop = move_to_view(k + 1)) return stop;
  }
  std::optional<Points> points;
  if (grabbed) points = steps_.detect(image, reason);
  if (!points) {
    views_->failed(k);  // the adaptive plan does not choose this pose again
    state_.deferred.push_back(k);
    progress({"retry", k + 1, planned_, used(), reason + " (taken again at the end)", std::nullopt, {}, {}});
    spdlog::warn("view {} of {}: {} (taken again at the end)", k + 1, planned_, reason);
  } else {
    store(still, std::move(*points), std::move(image));
    state_.target_met = estimate(k);
  }
  if (!state_.target_met && state_.decided == k + 1 && !abort_.load() && plan_next_view(k + 1)) ++state_.decided;
  return std::nullopt;
}

// The views whose detection failed, once more each; a second failure refuses the view.
StepResult Run::retake_deferred() {
  state_.step = RunState::Step::kRetake;
  for (const int k : state_.deferred) {
    if (state_.target_met) break;
    if (abort_.load()) return Stop{OutcomeStatus::kAborted, "aborted"};
    if (StepResult stop = move_to_view(k)) return stop;
    if (StepResult stop = steps_.finish_move()) return stop;
    robot::FlangeSample still;
    if (StepResult stop = steps_.settle(still)) return stop;
    vision::Image image;
    std::string reason;
    std::optional<Points> points;
    if (StepResult stop = grab_and_detect(k, image, points, reason)) return stop;
    if (!points) {
      const io::RefusalKind kind = image.empty() ? io::RefusalKind::kNoFrame : io::RefusalKind::kNotDetected;
      out_.recording.refused.push_back({k + 1, still.base_T_flange, kind, reason});
      progress({"skipped", k + 1, planned_, used(), reason, std::nullopt, {}, {}});
      spdlog::warn("view {} of {} skipped: {}", k + 1, planned_, reason);
      continue;
    }
    store(still, std::move(*points), std::move(image));
    state_.target_met = estimate(k);
  }
  return std::nullopt;
}

// Every frame is in hand: the robot goes back while the solve and its validation run.
StepResult Run::solve() {
  state_.step = RunState::Step::kSolve;
  if (used() < s_.min_views) {
    return Stop{OutcomeStatus::kTooFewViews, "too few good views: " + std::to_string(used()) + " of " + std::to_string(planned_) +
                                                 " (need " + std::to_string(s_.min_views) + ")"};
  }
  if (may_return()) {
    try {
      steps_.start_return(state_.start);
      state_.returning = true;
    } catch (...) {  // tried again, and reported, after the solve
    }
  }
  const Stopwatch sw(&out_.timing.solve_s);
  io::SolveOptions so;
  so.calibration.rotation = s_.limits.rotation;
  so.leave_one_out = s_.max_leave_one_out_sigma > 0;
  so.max_reprojection_rms_px = s_.max_reprojection_rms_px;
  so.max_leave_one_out_sigma = s_.max_leave_one_out_sigma;
  io::SolveOutcome solved = io::solve_and_validate(out_.recording, {}, so);
  out_.context = std::move(solved.context);
  switch (solved.status) {
    case io::SolveStatus::kSolved: break;
    case io::SolveStatus::kValidationFailed: return Stop{OutcomeStatus::kValidationFailed, solved.message};
    case io::SolveStatus::kDegenerate: return Stop{OutcomeStatus::kDegenerate, solved.message};
    case io::SolveStatus::kNoViews: return Stop{OutcomeStatus::kTooFewViews, solved.message};
  }
  const core::CalibrationResult& r = *solved.result;
  progress({"solved", 0, planned_, r.views_used, "solved", r.flange_T_camera, r.stddev.rotation_deg, r.stddev.translation_m});
  out_.result = r;
  out_.status = OutcomeStatus::kSolved;
  return std::nullopt;
}

// After a failure with a move in flight, a stop before anything else. Then the return to the start
// pose (already on its way after a solve) unless the link or the controller forbids motion; an
// abort stops it.
void Run::return_to_start() {
  state_.step = RunState::Step::kReturn;
  if (steps_.moving() && !state_.returning) steps_.stop();
  if (!state_.returning && may_return()) {
    try {
      steps_.start_return(state_.start);
      state_.returning = true;
    } catch (...) {
    }
  }
  if (!state_.returning) return;
  const robot::MoveResult r = steps_.finish_return();  // stopped if aborted or not done in time
  state_.returning = false;
  progress({"returned", 0, 0, 0, r.ok() ? "back at the start pose" : "could not return to the start pose: " + r.error.message,
            std::nullopt, {}, {}});
}

// Commands view k's pose, checked right before (the scene the plan was made for still holds; with
// the adaptive plan, the scene of the latest estimate).
StepResult Run::move_to_view(int k) {
  const core::Pose& target = views_->poses()[static_cast<std::size_t>(k)];
  if (StepResult stop = steps_.start_move(target, scene_, "planned view " + std::to_string(k + 1))) return stop;
  ++out_.timing.views;
  return std::nullopt;
}

// Views in a row without a frame: at max_frameless_views the run stops, naming the camera.
StepResult Run::count_frame(bool grabbed, int k, const std::string& reason) {
  if (grabbed) {
    state_.frameless.clear();
    return std::nullopt;
  }
  state_.frameless.push_back(k + 1);
  if (static_cast<int>(state_.frameless.size()) < std::max(1, s_.max_frameless_views)) return std::nullopt;
  std::string views;
  for (const int v : state_.frameless) views += (views.empty() ? "" : ", ") + std::to_string(v);
  const camera::CameraHealth h = camera_.health();
  std::string msg = "camera " + camera_.device() + ": no frame in " + std::to_string(state_.frameless.size()) +
                    " views in a row (views " + views + "); last: " + reason;
  if (h.state != camera::CameraState::kOk) {
    msg += "; the camera is " + std::string(camera::to_string(h.state));
    if (!h.reason.empty() && reason.find(h.reason) == std::string::npos) msg += ": " + h.reason;
  }
  return Stop{OutcomeStatus::kCameraFailed, msg};
}

// Grabs and detects at the current pose, grab_attempts times; `points` stays empty, with `reason`,
// when it fails. k: the planned view, counted among the views without a frame (-1: the start view).
StepResult Run::grab_and_detect(int k, vision::Image& image, std::optional<Points>& points, std::string& reason) {
  for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts); ++attempt) {
    const bool grabbed = steps_.grab(image, reason);
    if (k >= 0) {
      if (StepResult stop = count_frame(grabbed, k, reason)) return stop;
    }
    if (!grabbed) return std::nullopt;
    points = steps_.detect(image, reason);
    if (points) return std::nullopt;
  }
  return std::nullopt;
}

// Decides view k's pose (the adaptive plan: from the latest estimate); false: the plan ends.
bool Run::plan_next_view(int k) {
  const bool known = views_->known(k);
  if (views_->adaptive() && live_result_) {
    scene_.flange_T_camera = live_result_->flange_T_camera;
    scene_.base_T_mask = live_result_->base_T_mask;
    scene_.camera = live_result_->camera;
  }
  std::string why;
  std::optional<core::Pose> pose;
  {
    const Stopwatch sw(&out_.timing.estimate_s);  // the adaptive plan's choice counts as estimating
    pose = views_->pose(k, problem_, live_result_ ? &*live_result_ : nullptr, scene_, s_.limits, why);
  }
  if (!pose) {
    if (!why.empty()) progress({"planned", k, planned_, used(), "adaptive plan ends: " + why, std::nullopt, {}, {}});
    return false;
  }
  if (views_->adaptive() && !known) progress({"planned", k + 1, planned_, used(), why, std::nullopt, {}, {}});
  out_.recording.plan = io::SessionPlan{views_->kind(), views_->poses()};
  return true;
}

// Appends a detected view to the recording (its frame kept beside it) and to the solver's problem.
void Run::store(const robot::FlangeSample& still, Points points, vision::Image image) {
  io::RecordedView view;
  view.base_T_flange = still.base_T_flange;
  view.points = std::move(points);
  view.frame = static_cast<int>(out_.images.size());
  out_.recording.views.push_back(std::move(view));
  out_.images.push_back(std::move(image));
  problem_ = io::session_problem(out_.recording, {}).problem;
}

// Reports view k and the live estimate; true when the uncertainty target is met.
bool Run::estimate(int k) {
  Progress p{"view", k + 1, planned_, used(), std::to_string(problem_.views.back().points.size()) + " mask points detected",
             std::nullopt, {}, {}};
  if (used() >= 3) live_estimate(p, false);
  progress(p);
  if (!meets_target(p)) return false;
  // Between model choices the live estimate reuses an earlier choice; the stored result chooses
  // afresh, so the target is confirmed by the same solve the result will be (it may not hold).
  if (!live_fresh_) {
    live_estimate(p, true);
    if (!meets_target(p)) return false;
  }
  progress({"estimate", k + 1, planned_, used(), "uncertainty target met: stopping early", p.flange_T_camera,
            p.stddev_rotation_deg, p.stddev_translation_m});
  return true;
}

// Whether a live estimate is in and within the configured uncertainty target (none set: never).
bool Run::meets_target(const Progress& p) const {
  return p.flange_T_camera && used() >= s_.min_views && (s_.target_rotation_deg > 0 || s_.target_translation_m > 0) &&
         p.stddev_rotation_deg.maxCoeff() <= s_.target_rotation_deg && p.stddev_translation_m.maxCoeff() <= s_.target_translation_m;
}

// The live estimate; the camera model and the pose weighting are chosen again when `fresh`, at the
// first estimate and once the views have grown by half since the last choice, else reused.
void Run::live_estimate(Progress& p, bool fresh) {
  const Stopwatch sw(&out_.timing.estimate_s);
  try {
    core::CalibrationOptions lopt;
    lopt.rotation = s_.limits.rotation;
    lopt.given_flange_translation_m = s_.given_flange_translation_m;
    const bool choose = fresh || !live_model_ || problem_.views.size() >= next_choice_;
    live_fresh_ = choose;
    if (!choose) {
      lopt.reuse_model = live_model_;
      lopt.noise.choose_weighting = false;
      lopt.noise.pose_corrections = live_weighting_ == core::PoseWeighting::kNoiseModel;
    }
    const core::CalibrationResult live = core::calibrate(problem_, lopt);
    live_result_ = live;
    if (choose) {
      live_model_ = live.model.chosen;
      live_weighting_ = live.weighting.chosen;
      next_choice_ = problem_.views.size() * 3 / 2;
    }
    p.flange_T_camera = live.flange_T_camera;
    p.stddev_rotation_deg = live.stddev.rotation_deg;
    p.stddev_translation_m = live.stddev.translation_m;
    p.stage = "estimate";
  } catch (const core::CalibrationError& e) {
    live_result_.reset();
    p.flange_T_camera.reset();
    p.message += " (no estimate yet: " + std::string(e.what()) + ")";
  }
}

// Whether the robot goes back to the start pose at the end: configured, moved, not aborted, and
// the link and the controller allow motion.
bool Run::may_return() const { return s_.return_to_start && steps_.moves_commanded() > 0 && steps_.may_move(); }

}  // namespace

Outcome CalibrationProcedure::run(const std::atomic<bool>& abort) {
  Run r(robot_, camera_, detector_, s_, on_progress_, abort);
  return r.run();
}

Detector vision_detector(const core::CameraModel& camera) {
  return [camera](const vision::Image& image, const vision::MaskSpec& mask, std::string& reason)
             -> std::optional<std::vector<core::PointObservation>> {
    const vision::CorrectedDetection c = vision::detect_corrected(image, mask, vision::intrinsics_of(camera));
    const vision::Detection& d = c.detection;
    if (!d.ok()) {
      reason = std::string(vision::to_string(d.status)) + ": " + d.reason;
      return std::nullopt;
    }
    if (!c.correction_note.empty()) spdlog::warn("{}", c.correction_note);
    return vision::to_observations(d);
  };
}

std::filesystem::path write_recorded_session(const io::ConfinedDir& sessions, const std::string& name, io::Recording recording,
                                             const std::vector<vision::Image>& images) {
  // Created here, never through a link: the folder and images/ are this run's own.
  const io::ConfinedDir dir = sessions.subdir(name, true);
  const io::ConfinedDir image_dir = dir.subdir("images", true);
  recording.file = dir.path() / "session.json";
  for (std::size_t i = 0; i < recording.views.size(); ++i) {
    const int frame = recording.views[i].frame;
    if (frame < 0 || frame >= static_cast<int>(images.size())) continue;
    char file[32];
    std::snprintf(file, sizeof file, "%03zu.png", i);
    image_dir.write_file(file, vision::encode_png(images[static_cast<std::size_t>(frame)]));
    recording.views[i].image = image_dir.path() / file;
  }
  dir.write_file("session.json", io::session_to_json(recording));
  return dir.path();
}

}  // namespace handeye::procedure
