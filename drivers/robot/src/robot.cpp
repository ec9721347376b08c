#include "handeye/robot/robot.hpp"

#include <cmath>
#include <sstream>

namespace handeye::robot {

std::string_view to_string(LinkState state) {
  switch (state) {
    case LinkState::kDisconnected: return "disconnected";
    case LinkState::kReady: return "ready";
    case LinkState::kMoving: return "moving";
    case LinkState::kFault: return "fault";
    case LinkState::kEmergencyStop: return "emergency stop";
  }
  return "unknown";
}

std::string_view to_string(ErrorCode code) {
  switch (code) {
    case ErrorCode::kNone: return "ok";
    case ErrorCode::kNotConnected: return "not connected";
    case ErrorCode::kTimeout: return "timeout";
    case ErrorCode::kStale: return "stale";
    case ErrorCode::kOutOfLimits: return "out of limits";
    case ErrorCode::kRefused: return "refused";
    case ErrorCode::kFault: return "fault";
    case ErrorCode::kEmergencyStop: return "emergency stop";
    case ErrorCode::kAborted: return "aborted";
    case ErrorCode::kBusy: return "busy";
    case ErrorCode::kProtocol: return "protocol error";
    case ErrorCode::kShutdown: return "shut down";
  }
  return "unknown";
}

Error check_move(const MoveRequest& request, const MotionLimits& limits) {
  auto refuse = [](std::string msg) { return Error{ErrorCode::kOutOfLimits, std::move(msg), 0}; };
  if (!(request.speed_m_s > 0.0) || !std::isfinite(request.speed_m_s)) {
    std::ostringstream os;
    os << "speed " << request.speed_m_s << " m/s must be positive";
    return refuse(os.str());
  }
  if (request.speed_m_s > limits.max_speed_m_s) {
    std::ostringstream os;
    os << "speed " << request.speed_m_s << " m/s exceeds the limit " << limits.max_speed_m_s
       << " m/s";
    return refuse(os.str());
  }
  if (!request.base_T_flange.matrix().allFinite()) return refuse("target pose is not finite");
  const Eigen::Vector3d t = request.base_T_flange.translation();
  static constexpr const char* kAxis[3] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i) {
    if (t[i] < limits.workspace_min_m[i] || t[i] > limits.workspace_max_m[i]) {
      std::ostringstream os;
      os << "target " << kAxis[i] << " = " << t[i] << " m outside the workspace box ["
         << limits.workspace_min_m[i] << ", " << limits.workspace_max_m[i] << "] m";
      return refuse(os.str());
    }
  }
  if (request.timeout.count() <= 0) return refuse("move timeout must be positive");
  return Error::none();
}

Error check_speed_resolution(double speed_m_s, const SpeedResolution& resolution) {
  // A relative margin: a speed equal to the step, written in decimal, must pass.
  if (!(resolution.step_m_s > 0.0) || speed_m_s >= resolution.step_m_s * (1.0 - 1e-9)) return Error::none();
  std::ostringstream os;
  os << "speed " << speed_m_s << " m/s is below the speed resolution of the robot link, " << resolution.step_m_s
     << " m/s (" << resolution.source << "): it would be commanded as 0";
  return Error{ErrorCode::kOutOfLimits, os.str(), 0};
}

core::Pose ToolOffset::flange_from_reported(const core::Pose& reported) const {
  return controller_uses_tcp ? core::Pose(reported * flange_T_tcp.inverse()) : reported;
}

core::Pose ToolOffset::reported_from_flange(const core::Pose& base_T_flange) const {
  return controller_uses_tcp ? core::Pose(base_T_flange * flange_T_tcp) : base_T_flange;
}

}  // namespace handeye::robot
