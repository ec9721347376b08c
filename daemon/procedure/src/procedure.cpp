#include "handeye/procedure/procedure.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <sstream>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"
#include "view_sequence.hpp"

namespace handeye::procedure {

namespace {

using Clock = std::chrono::steady_clock;

struct Aborted {
  std::string why;
};

}  // namespace

CalibrationProcedure::CalibrationProcedure(robot::Robot& robot, camera::Camera& camera, Detector detector,
                                           ProcedureSettings settings, std::function<void(const Progress&)> on_progress)
    : robot_(robot),
      camera_(camera),
      detector_(std::move(detector)),
      s_(std::move(settings)),
      on_progress_(std::move(on_progress)) {}

namespace {
/// Adds the time until it goes out of scope to a total.
class Stopwatch {
 public:
  explicit Stopwatch(double& total) : total_(total), t0_(Clock::now()) {}
  ~Stopwatch() { total_ += std::chrono::duration<double>(Clock::now() - t0_).count(); }
  Stopwatch(const Stopwatch&) = delete;
  Stopwatch& operator=(const Stopwatch&) = delete;

 private:
  double& total_;
  Clock::time_point t0_;
};
}  // namespace

Outcome CalibrationProcedure::run(const std::atomic<bool>& abort) {
  Outcome out;
  const auto started = Clock::now();
  out.session.image_width_px = s_.image_width_px;
  out.session.image_height_px = s_.image_height_px;
  out.session.camera = s_.camera;
  out.session.mask = s_.mask;  // with the dot diameters: what a replay's bias correction needs
  out.session.base_T_mask = s_.base_T_mask;
  out.session.flange_translation_sigma_m = s_.flange_translation_sigma_m;
  out.session.flange_rotation_sigma_deg = s_.flange_rotation_sigma_deg;
  auto progress = [&](Progress p) {
    if (on_progress_) on_progress_(p);
  };

  robot::BlockingRobot arm(robot_, s_.wait, &abort);
  auto read_pose = [&]() -> robot::FlangeSample {
    const robot::PoseResult r = arm.read_pose();
    if (r.error.code == robot::ErrorCode::kAborted && abort.load()) throw Aborted{"aborted"};
    if (r.error.code == robot::ErrorCode::kTimeout) throw Aborted{r.error.message};
    if (!r.ok()) throw Aborted{"cannot read the flange pose: " + r.error.message};
    return *r.sample;
  };
  auto stop_robot = [&]() { (void)arm.stop(); };
  // Where the robot may be: between the last two poses it was sent to (the start pose until it
  // moves). A move's bound is the larger of the bounds from either.
  core::Pose was_at = core::Pose::Identity(), sent_to = core::Pose::Identity();
  // A commanded move, waited for later (the frame of the previous view is processed meanwhile).
  struct PendingMove {
    robot::BlockingRobot::Pending pending;
    Clock::time_point commanded;
  };
  auto start_move = [&](const core::Pose& target) {
    robot::MoveRequest req = s_.wait.request(sent_to, target, s_.speed_m_s);
    req.timeout = std::max(req.timeout, s_.wait.move_bound(was_at, target, s_.speed_m_s));
    was_at = sent_to;
    sent_to = target;
    ++out.moves_commanded;
    PendingMove m;
    m.commanded = Clock::now();
    m.pending = arm.start_move(req);
    return m;
  };
  std::optional<PendingMove> moving;  // a move in flight while a frame is processed
  std::optional<PendingMove> returning;  // the return to the start pose, in flight while the solve runs
  // Whether the robot goes back to the start pose at the end: configured, moved, not aborted, and
  // the link and the controller allow motion.
  auto may_return = [&]() {
    if (!s_.return_to_start || out.moves_commanded == 0 || abort.load()) return false;
    const auto st = robot_.status();
    return st.state == robot::LinkState::kReady || st.state == robot::LinkState::kMoving;
  };
  // Waits for the move in flight (a timeout or an abort stops the robot there); a failure throws.
  auto finish_move = [&]() {
    PendingMove m = std::move(*moving);
    moving.reset();
    const robot::MoveResult r = arm.finish(m.pending);
    out.timing.move_s += std::chrono::duration<double>(Clock::now() - m.commanded).count();
    if (r.ok()) return;
    if (r.error.code == robot::ErrorCode::kTimeout || (r.error.code == robot::ErrorCode::kAborted && abort.load())) {
      throw Aborted{r.error.message};
    }
    throw Aborted{std::string("move failed: ") + std::string(robot::to_string(r.error.code)) + ": " + r.error.message};
  };
  auto move_to = [&](const core::Pose& target) {
    moving = start_move(target);
    finish_move();
  };
  // Waits until two reads settle-time apart agree within the stillness bounds.
  auto wait_still = [&]() -> robot::FlangeSample {
    const Stopwatch sw(out.timing.settle_s);
    robot::FlangeSample a = read_pose();
    for (int i = 0; i < 50; ++i) {
      const auto until = Clock::now() + s_.settle;
      for (auto now = Clock::now(); now < until; now = Clock::now()) {  // to the settle time, not past it
        if (abort.load()) throw Aborted{"aborted"};
        std::this_thread::sleep_until(std::min(until, now + std::chrono::milliseconds(5)));
      }
      robot::FlangeSample b = read_pose();
      if (core::translation_error_m(a.base_T_flange, b.base_T_flange) <= s_.still_m &&
          core::rotation_error_deg(a.base_T_flange, b.base_T_flange) <= s_.still_deg) {
        return b;
      }
      a = b;
    }
    throw Aborted{"the flange pose did not settle"};
  };
  // Grabs a frame exposed after now (retried on camera errors); false with reason when none came.
  auto grab_frame = [&](vision::Image& image, std::string& reason) -> bool {
    for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts); ++attempt) {
      try {
        const Stopwatch sw(out.timing.grab_s);
        image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
        ++out.timing.frames;
        if (s_.discard_first_frame) {
          image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
          ++out.timing.frames;
        }
        return true;
      } catch (const camera::CameraError& e) {
        reason = std::string("frame: ") + e.what();
      }
    }
    return false;
  };
  // Views in a row without a frame: at max_frameless_views the run stops, naming the camera.
  std::vector<int> frameless;
  auto count_frame = [&](bool grabbed, int k, const std::string& reason) {
    if (grabbed) {
      frameless.clear();
      return;
    }
    frameless.push_back(k + 1);
    if (static_cast<int>(frameless.size()) < std::max(1, s_.max_frameless_views)) return;
    std::string views;
    for (const int v : frameless) views += (views.empty() ? "" : ", ") + std::to_string(v);
    const camera::CameraHealth h = camera_.health();
    std::string msg = "camera " + camera_.device() + ": no frame in " + std::to_string(frameless.size()) +
                      " views in a row (views " + views + "); last: " + reason;
    if (h.state != camera::CameraState::kOk) {
      msg += "; the camera is " + std::string(camera::to_string(h.state));
      if (!h.reason.empty() && reason.find(h.reason) == std::string::npos) msg += ": " + h.reason;
    }
    throw Aborted{msg};
  };
  auto detect = [&](const vision::Image& image, std::string& reason) -> std::optional<std::vector<core::PointObservation>> {
    const Stopwatch sw(out.timing.detect_s);
    try {
      return detector_(image, s_.mask, reason);
    } catch (const std::exception& e) {
      reason = std::string("detection failed: ") + e.what();
      return std::nullopt;
    }
  };
  // Grabs and detects at the current pose, grab_attempts times; nullopt with reason when it fails.
  // k: the planned view, counted among the views without a frame (-1: the start view, not counted).
  auto grab_and_detect = [&](vision::Image& image, std::string& reason, int k) -> std::optional<std::vector<core::PointObservation>> {
    for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts); ++attempt) {
      const bool grabbed = grab_frame(image, reason);
      if (k >= 0) count_frame(grabbed, k, reason);
      if (!grabbed) return std::nullopt;
      auto pts = detect(image, reason);
      if (pts) return pts;
    }
    return std::nullopt;
  };
  core::Pose start = core::Pose::Identity();
  try {
    const auto st = robot_.status();
    if (st.state == robot::LinkState::kFault || st.state == robot::LinkState::kEmergencyStop) {
      throw Aborted{std::string("robot is in ") + std::string(robot::to_string(st.state)) + ": " + st.reason};
    }
    start = wait_still().base_T_flange;
    was_at = sent_to = start;
    progress({"start", 0, 0, 0, "start pose read", std::nullopt, {}, {}});

    // The start view: the mask must be seen whole before anything moves.
    vision::Image first;
    std::string reason;
    const auto first_pts = grab_and_detect(first, reason, -1);
    if (!first_pts) throw Aborted{"mask not found at the start pose: " + reason};
    core::View v0{start, *first_pts};
    const auto single = core::single_view_pose(v0, s_.mask, s_.camera, reason);
    if (!single) throw Aborted{"start view gives no pose: " + reason};

    core::PlanScene scene;
    scene.start_base_T_flange = start;
    scene.camera = s_.camera;
    scene.camera.focal_length_px = single->focal_length_px;
    scene.image_width_px = s_.image_width_px;
    scene.image_height_px = s_.image_height_px;
    scene.mask = s_.mask;
    core::PlanOptions plan_options = s_.plan;
    if (s_.base_T_mask) {
      scene.base_T_mask = *s_.base_T_mask;
      // One view and the taught mask give a first flange_T_camera (eq. 18).
      scene.flange_T_camera = start.inverse() * *s_.base_T_mask * single->mask_T_camera;
      if (!s_.force_plan_kind) plan_options.kind = core::PlanOptions::Kind::kTranslations;
    } else {
      scene.flange_T_camera = s_.flange_T_camera_guess;
      scene.base_T_mask = start * s_.flange_T_camera_guess * single->mask_T_camera.inverse();
      if (!s_.force_plan_kind) plan_options.kind = core::PlanOptions::Kind::kTilted;
    }
    const core::Plan plan = core::plan_views(scene, s_.limits, plan_options);
    const int fixed_views = static_cast<int>(plan.base_T_flange.size());
    ViewSequence views(plan, plan_options, s_.target_rotation_deg, s_.target_translation_m, s_.min_views);
    out.session.plan = io::SessionPlan{views.kind(), views.poses()};
    const int planned = views.planned();
    progress({"planned", 0, planned, 0, views.summary(), std::nullopt, {}, {}});
    if (fixed_views < s_.min_views) {
      throw Aborted{"only " + std::to_string(fixed_views) + " views fit the limits (need " + std::to_string(s_.min_views) +
                    ")" + (plan.rejected.empty() ? std::string() : ": " + plan.rejected.front())};
    }

    core::CalibrationProblem problem;
    problem.camera = s_.camera;
    problem.mask = s_.mask;
    problem.base_T_mask = s_.base_T_mask;
    problem.image_size_px = Eigen::Vector2i(s_.image_width_px, s_.image_height_px);
    if (s_.flange_translation_sigma_m > 0 || s_.flange_rotation_sigma_deg > 0) {  // a prior, not the truth
      problem.flange_pose_sigma = core::FlangePoseSigma{s_.flange_translation_sigma_m, s_.flange_rotation_sigma_deg};
    }
    // Live estimates choose the camera model and the weighting at 3 views and then each time the
    // views have grown by half, and reuse them in between; the final solve chooses again.
    std::optional<core::CameraModelSpec> live_model;
    core::PoseWeighting live_weighting = core::PoseWeighting::kNoiseModel;
    std::size_t next_choice = 0;
    // Checked right before it is commanded (the scene the plan was made for still holds; with the
    // adaptive plan, the scene of the latest estimate).
    auto checked_target = [&](int k) -> core::Pose {
      const core::Pose target = views.poses()[static_cast<std::size_t>(k)];
      const core::PoseCheck c = core::check_view_pose(target, scene, s_.limits, plan_options.margin_px);
      if (!c.ok) throw Aborted{"planned view " + std::to_string(k + 1) + " failed its check: " + c.reason};
      ++out.timing.views;
      return target;
    };
    std::optional<core::CalibrationResult> live_result;  // the latest live estimate
    // Decides view k's pose (the adaptive plan: from the latest estimate); false: the plan ends.
    auto decide = [&](int k) -> bool {
      const bool known = views.known(k);
      if (views.adaptive() && live_result) {
        scene.flange_T_camera = live_result->flange_T_camera;
        scene.base_T_mask = live_result->base_T_mask;
        scene.camera = live_result->camera;
      }
      std::string why;
      std::optional<core::Pose> pose;
      {
        const Stopwatch sw(out.timing.estimate_s);  // the adaptive plan's choice counts as estimating
        pose = views.pose(k, problem, live_result ? &*live_result : nullptr, scene, s_.limits, why);
      }
      const int used = static_cast<int>(problem.views.size());
      if (!pose) {
        if (!why.empty()) progress({"planned", k, planned, used, "adaptive plan ends: " + why, std::nullopt, {}, {}});
        return false;
      }
      if (views.adaptive() && !known) progress({"planned", k + 1, planned, used, why, std::nullopt, {}, {}});
      out.session.plan = io::SessionPlan{views.kind(), views.poses()};
      return true;
    };
    // Adds a detected view, updates the live estimate; true when the uncertainty target is met.
    auto add_view = [&](int k, const robot::FlangeSample& still, std::vector<core::PointObservation> pts, vision::Image image) {
      problem.views.push_back({still.base_T_flange, pts});
      out.session.views.push_back({still.base_T_flange, std::move(pts), std::nullopt});
      out.images.push_back(std::move(image));
      Progress p{"view", k + 1, planned, static_cast<int>(problem.views.size()), std::to_string(problem.views.back().points.size()) + " mask points detected", std::nullopt, {}, {}};
      if (static_cast<int>(problem.views.size()) >= 3) {
        const Stopwatch sw(out.timing.estimate_s);
        try {
          core::CalibrationOptions lopt;
          lopt.rotation = s_.limits.rotation;
          lopt.given_flange_translation_m = s_.flange_t_camera_given_m;
          const bool choose = !live_model || problem.views.size() >= next_choice;
          if (!choose) {
            lopt.reuse_model = live_model;
            lopt.noise.choose_weighting = false;
            lopt.noise.pose_corrections = live_weighting == core::PoseWeighting::kNoiseModel;
          }
          const core::CalibrationResult live = core::calibrate(problem, lopt);
          live_result = live;
          if (choose) {
            live_model = live.model.chosen;
            live_weighting = live.weighting.chosen;
            next_choice = problem.views.size() * 3 / 2;
          }
          p.flange_T_camera = live.flange_T_camera;
          p.stddev_rotation_deg = live.stddev.rotation_deg;
          p.stddev_translation_m = live.stddev.translation_m;
          p.stage = "estimate";
        } catch (const core::CalibrationError& e) {
          live_result.reset();
          p.message += " (no estimate yet: " + std::string(e.what()) + ")";
        }
      }
      progress(p);
      if (p.flange_T_camera && static_cast<int>(problem.views.size()) >= s_.min_views &&
          (s_.target_rotation_deg > 0 || s_.target_translation_m > 0) &&
          p.stddev_rotation_deg.maxCoeff() <= s_.target_rotation_deg &&
          p.stddev_translation_m.maxCoeff() <= s_.target_translation_m) {
        progress({"estimate", k + 1, planned, static_cast<int>(problem.views.size()), "uncertainty target met: stopping early", p.flange_T_camera, p.stddev_rotation_deg, p.stddev_translation_m});
        return true;
      }
      return false;
    };

    // Each view: arrive, settle, grab; then, when its pose is already decided, the next move is
    // commanded and this frame is detected and solved while the robot travels (the adaptive plan
    // decides a chosen view's pose only once this view's estimate is in). A frame whose detection
    // fails is taken again at the end.
    std::vector<int> deferred;
    bool done = false;
    int decided = 0;  // views whose pose is decided
    if (decide(0)) {
      decided = 1;
      const core::Pose first_target = checked_target(0);
      if (core::translation_error_m(first_target, start) > 1e-6) moving = start_move(first_target);
    }
    for (int k = 0; k < decided && !done; ++k) {
      if (!moving && k > 0) moving = start_move(checked_target(k));  // decided after the last estimate
      if (moving) finish_move();  // throws "aborted during a move (robot stopped)" on abort
      if (abort.load()) throw Aborted{"aborted"};
      const robot::FlangeSample still = wait_still();
      vision::Image image;
      const bool grabbed = grab_frame(image, reason);
      count_frame(grabbed, k, reason);  // a dead camera stops the run before the next move
      if (views.known(k + 1) && decide(k + 1)) {
        ++decided;
        moving = start_move(checked_target(k + 1));
      }
      std::optional<std::vector<core::PointObservation>> pts;
      if (grabbed) pts = detect(image, reason);
      if (!pts) {
        deferred.push_back(k);
        progress({"retry", k + 1, planned, static_cast<int>(problem.views.size()), reason + " (taken again at the end)", std::nullopt, {}, {}});
        spdlog::warn("view {} of {}: {} (taken again at the end)", k + 1, planned, reason);
      } else {
        done = add_view(k, still, std::move(*pts), std::move(image));
      }
      if (!done && decided == k + 1 && !abort.load() && decide(k + 1)) ++decided;
    }
    if (moving) finish_move();  // stopped early: the robot completes the move it is on
    for (const int k : deferred) {
      if (done) break;
      if (abort.load()) throw Aborted{"aborted"};
      move_to(checked_target(k));
      const robot::FlangeSample still = wait_still();
      vision::Image image;
      const auto pts = grab_and_detect(image, reason, k);
      if (!pts) {
        progress({"skipped", k + 1, planned, static_cast<int>(problem.views.size()), reason, std::nullopt, {}, {}});
        spdlog::warn("view {} of {} skipped: {}", k + 1, planned, reason);
        continue;
      }
      done = add_view(k, still, *pts, image);
    }
    if (static_cast<int>(problem.views.size()) < s_.min_views) {
      throw Aborted{"too few good views: " + std::to_string(problem.views.size()) + " of " + std::to_string(planned) +
                    " (need " + std::to_string(s_.min_views) + ")"};
    }
    // Every frame is in hand: the robot goes back while the solve and its validation run.
    if (may_return()) {
      try {
        returning = start_move(start);
      } catch (...) {  // tried again, and reported, after the solve
      }
    }
    core::CalibrationOptions copt;
    copt.rotation = s_.limits.rotation;
    copt.given_flange_translation_m = s_.flange_t_camera_given_m;
    const Stopwatch solve_sw(out.timing.solve_s);
    core::CalibrationResult result = core::calibrate(problem, copt);
    if (result.reprojection_rms_px > s_.max_reprojection_rms_px) {
      throw Aborted{"validation failed: reprojection RMS " + std::to_string(result.reprojection_rms_px) + " px exceeds " +
                    std::to_string(s_.max_reprojection_rms_px) + " px"};
    }
    // The result's view indices are the session's already.
    out.context.session_index.clear();
    out.context.image_width_px = s_.image_width_px;
    out.context.image_height_px = s_.image_height_px;
    if (s_.max_leave_one_out_sigma > 0) {
      const core::LeaveOneOut loo = core::leave_one_out(problem, result, copt);
      out.context.leave_one_out = loo;
      if (loo.max_normalised > s_.max_leave_one_out_sigma) {
        const auto& w = *std::find_if(loo.views.begin(), loo.views.end(), [&](const core::LeaveOneOutView& v) { return v.view == loo.worst_view; });
        std::ostringstream m;
        m.precision(3);
        m << "validation failed: the result rests on recorded view " << w.view << ": ";
        if (!w.refused.empty()) {
          m << "without it the calibration is refused (" << w.refused << ")";
        } else {
          m << "without it flange_T_camera moves by " << w.normalised << " standard deviations (" << w.rotation_deg
            << " deg, " << w.translation_m * 1e3 << " mm; the limit is " << s_.max_leave_one_out_sigma << ")";
        }
        throw Aborted{m.str()};
      }
    }
    progress({"solved", 0, planned, result.views_used, "solved", result.flange_T_camera, result.stddev.rotation_deg, result.stddev.translation_m});
    out.result = result;
    out.ok = true;
  } catch (const Aborted& a) {
    out.error = a.why;
  } catch (const core::CalibrationError& e) {
    out.error = std::string("calibration refused: ") + e.what();
  }
  if (moving) {  // failed while a move was in flight: stop it before anything else
    stop_robot();
    moving.reset();
  }
  // Return to the start pose (already on its way after a solve) unless the link or the
  // controller forbids motion; an abort stops it.
  if (!returning && may_return()) {
    try {
      returning = start_move(start);
    } catch (...) {
    }
  }
  if (returning) {
    const robot::MoveResult r = arm.finish(returning->pending);  // stopped if aborted or not done in time
    out.timing.move_s += std::chrono::duration<double>(Clock::now() - returning->commanded).count();
    progress({"returned", 0, 0, 0, r.ok() ? "back at the start pose" : "could not return to the start pose: " + r.error.message,
              std::nullopt, {}, {}});
    returning.reset();
  }
  out.timing.total_s = std::chrono::duration<double>(Clock::now() - started).count();
  return out;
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

std::filesystem::path write_recorded_session(const io::ConfinedDir& sessions, const std::string& name, io::Session session,
                                             const std::vector<vision::Image>& images) {
  // Created here, never through a link: the folder and images/ are this run's own.
  const io::ConfinedDir dir = sessions.subdir(name, true);
  const io::ConfinedDir image_dir = dir.subdir("images", true);
  session.file = dir.path() / "session.json";
  for (std::size_t i = 0; i < session.views.size() && i < images.size(); ++i) {
    char file[32];
    std::snprintf(file, sizeof file, "%03zu.png", i);
    image_dir.write_file(file, vision::encode_png(images[i]));
    session.views[i].image = image_dir.path() / file;
  }
  dir.write_file("session.json", io::session_to_json(session));
  return dir.path();
}

}  // namespace handeye::procedure
