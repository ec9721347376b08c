// pose, jog, abort and stop: reading the flange, small steps within the limits, and halting
// whatever moves. Every motion passes the MotionGate; the blocking calls follow wait_rule().
#include <nlohmann/json.hpp>

#include <algorithm>

#include "../service_parts.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/rotation_freedom.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

void Service::cmd_pose(Call& call) {
  // Answered from the driver's callback, not queued behind a calibration or a jog.
  auto answered = std::make_shared<std::atomic<bool>>(false);
  robot_->async_read_pose([respond = call.respond, answered](const robot::PoseResult& r) {
    if (answered->exchange(true)) return;
    if (!r.ok()) return respond(error_line(wire::kind_of(r.error), "pose: " + r.error.message), true);
    respond(encode(json{{"ok", true}, {"base_T_flange", io::pose_to_json(r.sample->base_T_flange)}, {"sequence", r.sample->sequence},
                        {"heartbeat", r.sample->heartbeat}}),
            true);
  });
}

namespace {

// A request's optional member of 3 numbers (zero when absent); throws when it is not that.
Eigen::Vector3d step_of(const json& req, const char* key) {
  if (!req.contains(key)) return Eigen::Vector3d::Zero();
  const auto v = req.at(key).get<std::vector<double>>();
  if (v.size() != 3) throw std::invalid_argument(key);
  return {v[0], v[1], v[2]};
}

}  // namespace

void Service::cmd_jog(Call& call) {
  const json& req = call.req;
  const Responder& respond = call.respond;
  const std::string frame = req.value("frame", std::string("base"));
  if (frame != "base" && frame != "tool") return respond(error_line(wire::ErrorKind::kBadRequest, "jog: frame must be \"base\" or \"tool\""), true);
  Eigen::Vector3d dt, dr;
  try {
    dt = step_of(req, "translation_m");
    dr = step_of(req, "rotation_deg");
  } catch (const std::exception&) {
    return respond(error_line(wire::ErrorKind::kBadRequest, "jog: translation_m and rotation_deg must be arrays of 3 numbers"), true);
  }
  const double speed = req.value("speed_m_s", config_.procedure.speed_m_s);
  if (!dt.allFinite() || !dr.allFinite() || dt.norm() > config_.limits.jog_max_step_m + 1e-12 ||
      dr.norm() > config_.limits.jog_max_step_deg + 1e-12) {
    return respond(error_line(wire::ErrorKind::kRefusedByLimits, "jog: step too large (limits: " + std::to_string(config_.limits.jog_max_step_m) + " m, " +
                              std::to_string(config_.limits.jog_max_step_deg) + " deg)"),
                   true);
  }
  if (!(speed > 0) || speed > config_.limits.max_speed_m_s) {
    return respond(error_line(wire::ErrorKind::kRefusedByLimits, "jog: speed_m_s must be in (0, " + std::to_string(config_.limits.max_speed_m_s) + "]"), true);
  }
  if (const robot::Error e = robot::check_speed_resolution(speed, robot_->speed_resolution()); !e.ok()) {
    return respond(error_line(wire::ErrorKind::kRefusedByLimits, "jog: speed_m_s: " + e.message), true);  // it would reach the controller as 0
  }
  const MotionGate::Ticket ticket = gate_.ticket();  // a stop from now on refuses this jog
  enqueue({call.peer.connection, Job::Kind::kJog, false, ticket,
           [this, ticket, respond, frame, dt, dr, speed] { run_jog(ticket, respond, frame, dt, dr, speed); },
           [respond](wire::ErrorKind kind, const std::string& why) { respond(error_line(kind, "jog: " + why), true); }},
          respond);
}

void Service::run_jog(MotionGate::Ticket ticket, const Responder& respond, const std::string& frame, const Eigen::Vector3d& dt,
                      const Eigen::Vector3d& dr, double speed) {
  const std::unique_ptr<robot::Robot> gated = gate_.gated(ticket);
  robot::BlockingRobot arm(*gated, wait_rule());
  const robot::PoseResult r = arm.read_pose();
  if (!r.ok()) return respond(error_line(wire::kind_of(r.error), "jog: cannot read the flange pose: " + r.error.message), true);
  const core::Pose from = r.sample->base_T_flange;
  core::Pose target = from;
  const Eigen::Matrix3d dR = core::rotation_vector_to_matrix(dr * M_PI / 180.0);
  if (frame == "base") {
    target.translation() += dt;
    target.linear() = dR * target.linear();
  } else {
    target.translation() += target.linear() * dt;
    target.linear() = target.linear() * dR;
  }
  const auto& lim = config_.limits.plan;
  // An arm restricted to translations (or to turns about base z) is never asked for more.
  if (const double excess = core::rotation_freedom_excess_deg(target.linear(), from.linear(), lim.rotation);
      excess > lim.rotation_freedom_tolerance_deg) {
    return respond(error_line(wire::ErrorKind::kRefusedByLimits, "jog: limits.rotation = \"" + core::to_string(lim.rotation) + "\": the step turns the flange " +
                              std::to_string(excess) + " deg beyond what the arm can do"),
                   true);
  }
  for (int i = 0; i < 3; ++i) {
    if (target.translation()[i] < lim.workspace_min_m[i] || target.translation()[i] > lim.workspace_max_m[i]) {
      return respond(error_line(wire::ErrorKind::kRefusedByLimits, std::string("jog: target flange ") + "xyz"[i] + " = " + std::to_string(target.translation()[i]) +
                                " m is outside the workspace"),
                     true);
    }
  }
  const robot::MoveResult m = arm.move(arm.rule().request(from, target, speed));  // stopped if not done in time
  if (m.error.code == robot::ErrorCode::kAborted) return respond(error_line(wire::ErrorKind::kAborted, "jog: stopped: " + m.error.message), true);
  if (!m.ok()) return respond(error_line(wire::kind_of(m.error), "jog: " + m.error.message), true);
  respond(encode(json{{"ok", true}, {"base_T_flange", io::pose_to_json(target)}}), true);
}

robot::WaitRule Service::wait_rule() const {
  robot::WaitRule w;
  // A pose read waits behind the driver's transaction in progress and takes one or two of its own,
  // each bounded by robot.response_timeout_ms: four of them.
  w.response_timeout = config_.robot.response_timeout;
  w.read_factor = 4;
  w.settle = config_.procedure.settle;
  // A link configured slow (a loaded cell PC, a slow controller) gets a move margin to match: at
  // least 2 s, and twice the read bound (2 s at the default 250 ms response timeout).
  w.margin = std::max(w.margin, 2 * w.read_bound());
  w.max_move = config_.procedure.move_timeout;
  return w;
}

void Service::cmd_halt(Call& call) {
  // abort and stop: halt whatever moves, drop the queued jogs, abort a calibration; the answer
  // comes once the stop was sent to the robot.
  const std::string& cmd = call.cmd;
  const Responder& respond = call.respond;
  const bool was_calibrating = calibrating_.load();
  abort_ = true;  // the procedure stops at its next step; reset by the next calibrate
  const std::string who = describe(call.peer);
  const int dropped = drop_jobs([](const Job& j) { return j.kind != Job::Kind::kOther; }, wire::ErrorKind::kAborted, "dropped: the robot was stopped by " + cmd + " from " + who +
                                                                           " before it started");
  bool jog_stopped = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    jog_stopped = running_kind_ == Job::Kind::kJog;
  }
  // Any peer may stop the robot, so this line is limited like every line a peer can cause.
  peer_log_.log(LogLimiter::Level::kWarn, source_of(call.peer),
                "control: " + cmd + " by " + who + ": " + (was_calibrating ? "calibration aborted" : "no calibration running") +
                    (jog_stopped ? ", jog stopped" : "") + ", " + std::to_string(dropped) + " queued motion request" + (dropped == 1 ? "" : "s") +
                    " dropped; stopping the robot");
  gate_.stop(cmd + " from " + who, [respond, cmd, was_calibrating, jog_stopped, dropped](const robot::Error& e) {
    json j{{"ok", e.ok()}, {"aborting", was_calibrating}, {"jog_stopped", jog_stopped}, {"dropped", dropped}};
    if (!e.ok()) {
      j["kind"] = std::string(wire::to_string(wire::ErrorKind::kRobotFailed));
      j["error"] = cmd + ": " + (was_calibrating ? "the calibration is aborted" : std::string("nothing more will move")) +
                   ", but the stop command did not reach the robot: " + e.message;
    }
    respond(encode(j), true);
  });
}

}  // namespace handeye::service
