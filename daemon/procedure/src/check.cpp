#include "handeye/procedure/check.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <thread>

namespace handeye::procedure {

namespace {

using Clock = std::chrono::steady_clock;

struct Stop {
  CheckOutcome::Kind kind;
  std::string why;
};

// One view's steps with the calibration's settings: move (waited by the wait rule, stopped on
// abort or timeout), settle (two reads settle-time apart agree within still_m / still_deg), grab
// (the first frame after the pose settled discarded when so configured), detect.
class Visitor {
 public:
  Visitor(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const ProcedureSettings& s,
          const std::atomic<bool>& abort)
      : robot_(robot), camera_(camera), detector_(detector), s_(s), abort_(abort), arm_(robot, s.wait, &abort) {}

  robot::FlangeSample read_pose() {
    const robot::PoseResult r = arm_.read_pose();
    if (r.error.code == robot::ErrorCode::kAborted && abort_.load()) throw Stop{CheckOutcome::Kind::kAborted, "aborted"};
    if (!r.ok()) throw Stop{CheckOutcome::Kind::kFailed, "cannot read the flange pose: " + r.error.message};
    return *r.sample;
  }
  robot::FlangeSample wait_still() {
    robot::FlangeSample a = read_pose();
    for (int i = 0; i < 50; ++i) {
      const auto until = Clock::now() + s_.settle;
      for (auto now = Clock::now(); now < until; now = Clock::now()) {
        if (abort_.load()) throw Stop{CheckOutcome::Kind::kAborted, "aborted"};
        std::this_thread::sleep_until(std::min(until, now + std::chrono::milliseconds(5)));
      }
      robot::FlangeSample b = read_pose();
      if (core::translation_error_m(a.base_T_flange, b.base_T_flange) <= s_.still_m &&
          core::rotation_error_deg(a.base_T_flange, b.base_T_flange) <= s_.still_deg) {
        return b;
      }
      a = b;
    }
    throw Stop{CheckOutcome::Kind::kFailed, "the flange pose did not settle"};
  }
  void move(const core::Pose& from, const core::Pose& to) {
    ++moves;
    const robot::MoveResult r = arm_.move(s_.wait.request(from, to, s_.speed_m_s));
    if (r.ok()) return;
    if (r.error.code == robot::ErrorCode::kAborted && abort_.load()) throw Stop{CheckOutcome::Kind::kAborted, r.error.message};
    throw Stop{CheckOutcome::Kind::kFailed, std::string("move failed: ") + std::string(robot::to_string(r.error.code)) + ": " + r.error.message};
  }
  // The mask's points at the current pose, or nullopt with `reason`.
  std::optional<std::vector<core::PointObservation>> grab_and_detect(std::string& reason) {
    for (int attempt = 1; attempt <= std::max(1, s_.grab_attempts); ++attempt) {
      vision::Image image;
      try {
        image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
        if (s_.discard_first_frame) image = camera_.grab(camera::system_now_ns(), s_.grab_timeout);
      } catch (const camera::CameraError& e) {
        reason = "camera " + camera_.device() + ": " + e.what();
        continue;
      }
      try {
        if (auto pts = detector_(image, s_.mask, reason)) return pts;
      } catch (const std::exception& e) {
        reason = std::string("detection failed: ") + e.what();
      }
    }
    return std::nullopt;
  }
  void stop() { (void)arm_.stop(); }
  [[nodiscard]] bool may_move() const {
    const auto st = robot_.status();
    return !abort_.load() && (st.state == robot::LinkState::kReady || st.state == robot::LinkState::kMoving);
  }
  int moves = 0;

 private:
  robot::Robot& robot_;
  camera::Camera& camera_;
  const Detector& detector_;
  const ProcedureSettings& s_;
  const std::atomic<bool>& abort_;
  robot::BlockingRobot arm_;
};

core::PlanScene scene_at(const core::Pose& start, const ProcedureSettings& s, const core::StoredModel& model) {
  core::PlanScene scene;
  scene.start_base_T_flange = start;
  scene.flange_T_camera = model.flange_T_camera;
  scene.base_T_mask = model.base_T_mask;
  scene.camera = model.camera;
  scene.image_width_px = s.image_width_px;
  scene.image_height_px = s.image_height_px;
  scene.mask = s.mask;
  return scene;
}

}  // namespace

CheckOutcome run_check(robot::Robot& robot, camera::Camera& camera, const Detector& detector, const CheckSettings& settings,
                       const core::StoredModel& model, const std::vector<core::Pose>& recorded, const std::atomic<bool>& abort,
                       const std::function<void(const Progress&)>& on_progress) {
  const ProcedureSettings& s = settings.procedure;
  auto progress = [&](Progress p) {
    if (on_progress) on_progress(p);
  };
  CheckOutcome out;
  Visitor v(robot, camera, detector, s, abort);
  core::Pose start = core::Pose::Identity();
  bool started = false;
  try {
    const auto st = robot.status();
    if (st.state == robot::LinkState::kFault || st.state == robot::LinkState::kEmergencyStop) {
      throw Stop{CheckOutcome::Kind::kFailed, std::string("robot is in ") + std::string(robot::to_string(st.state)) + ": " + st.reason};
    }
    start = v.wait_still().base_T_flange;
    started = true;
    progress({"start", 0, 0, 0, "start pose read", std::nullopt, {}, {}});
    const core::PlanScene scene = scene_at(start, s, model);
    core::CheckPlanOptions po = settings.plan;
    po.plan = s.plan;
    if (!s.force_plan_kind) po.plan.kind = model.mask_pose_estimated ? core::PlanOptions::Kind::kTilted : core::PlanOptions::Kind::kTranslations;
    const core::CheckPlan plan = core::plan_check_views(scene, s.limits, po, recorded);
    out.planned = plan.base_T_flange;
    const int planned = static_cast<int>(plan.base_T_flange.size());
    if (planned == 0) {
      throw Stop{CheckOutcome::Kind::kFailed, "no check view fits the limits apart from the calibration's views" +
                                                  (plan.rejected.empty() ? std::string() : " (first refused: " + plan.rejected.front() + ")")};
    }
    progress({"planned", 0, planned, 0, std::to_string(planned) + " check views planned", std::nullopt, {}, {}});
    core::Pose at = start;
    std::string reason;
    for (int k = 0; k < planned; ++k) {
      if (abort.load()) throw Stop{CheckOutcome::Kind::kAborted, "aborted"};
      const core::Pose& target = plan.base_T_flange[static_cast<std::size_t>(k)];
      const core::PoseCheck c = core::check_view_pose(target, scene, s.limits, s.plan.margin_px);
      if (!c.ok) throw Stop{CheckOutcome::Kind::kFailed, "check view " + std::to_string(k + 1) + " failed its check: " + c.reason};
      v.move(at, target);
      at = target;
      const robot::FlangeSample still = v.wait_still();
      auto pts = v.grab_and_detect(reason);
      if (!pts) {
        progress({"skipped", k + 1, planned, static_cast<int>(out.views.size()), reason, std::nullopt, {}, {}});
        spdlog::warn("check view {} of {} skipped: {}", k + 1, planned, reason);
        continue;
      }
      out.views.push_back({still.base_T_flange, std::move(*pts)});
      progress({"view", k + 1, planned, static_cast<int>(out.views.size()),
                std::to_string(out.views.back().points.size()) + " mask points detected", std::nullopt, {}, {}});
    }
    const int need = std::max(1, (planned + 1) / 2);
    if (static_cast<int>(out.views.size()) < need) {
      throw Stop{CheckOutcome::Kind::kFailed, "too few check views detected: " + std::to_string(out.views.size()) + " of " +
                                                  std::to_string(planned) + " (need " + std::to_string(need) + "; last: " + reason + ")"};
    }
    out.check = core::check_prediction(model, scene.mask, out.views, settings.false_alarm_rate);
    out.kind = CheckOutcome::Kind::kChecked;
  } catch (const Stop& e) {
    out.kind = e.kind;
    out.error = e.why;
  } catch (const std::invalid_argument& e) {
    out.kind = CheckOutcome::Kind::kFailed;
    out.error = e.what();
  }
  if (out.kind != CheckOutcome::Kind::kChecked && v.moves > 0) v.stop();  // nothing but a stop after a failure
  // Back to the start pose, unless aborted or the link or the controller forbids motion.
  if (started && v.moves > 0 && v.may_move() && out.kind != CheckOutcome::Kind::kAborted) {
    try {
      const robot::FlangeSample here = v.read_pose();
      v.move(here.base_T_flange, start);
      out.returned = true;
    } catch (const Stop& e) {
      if (out.kind == CheckOutcome::Kind::kChecked && e.kind == CheckOutcome::Kind::kAborted) {
        out.kind = CheckOutcome::Kind::kAborted;
        out.error = "aborted during the return to the start pose: " + e.why;
      }
    }
    progress({"returned", 0, 0, 0, out.returned ? "back at the start pose" : "could not return to the start pose", std::nullopt, {}, {}});
  }
  out.moves_commanded = v.moves;
  return out;
}

}  // namespace handeye::procedure
