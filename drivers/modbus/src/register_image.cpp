#include "register_image.hpp"

#include <cmath>
#include <sstream>

namespace handeye::modbus::detail {

using robot::Clock;
using robot::Error;
using robot::ErrorCode;

namespace {

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

std::vector<const RegisterSpec*> pose_registers(const RegisterMap& map) {
  std::vector<const RegisterSpec*> regs;
  for (const auto& r : map.pose) regs.push_back(&r);
  if (map.heartbeat) regs.push_back(&*map.heartbeat);
  return regs;
}

std::vector<const RegisterSpec*> status_registers(const RegisterMap& map) {
  std::vector<const RegisterSpec*> regs{&map.status};
  for (const auto* o : {&map.reason, &map.ack, &map.fault_flags, &map.heartbeat}) {
    if (o->has_value()) regs.push_back(&**o);
  }
  return regs;
}

core::Pose decode_pose(const RegisterMap& map, const robot::ToolOffset& tool, const RegisterImage& image) {
  std::vector<double> v;
  for (const auto& r : map.pose) v.push_back(image.get(r));
  return tool.flange_from_reported(values_to_pose(v, map.pose_rotation));
}

StatusReading decode_status(const RegisterMap& map, const RegisterImage& image) {
  StatusReading s;
  s.raw = static_cast<int>(image.get(map.status));
  s.kind = map.classify_status(s.raw);
  if (map.ack) s.ack = static_cast<int>(image.get(*map.ack));
  if (map.reason) {
    s.reason_code = static_cast<int>(image.get(*map.reason));
    if (s.reason_code != 0) s.reason = map.reason_text(s.reason_code);
  }
  if (map.fault_flags) {
    const auto flags = static_cast<std::uint32_t>(image.get(*map.fault_flags));
    if (flags != 0) {
      bool estop = false;
      for (int b : map.estop_bits) estop = estop || ((flags >> b) & 1u) != 0;
      s.kind = estop ? StatusKind::kEmergencyStop : StatusKind::kFault;
      s.reason = map.fault_flags_text(flags);
      s.reason_code = static_cast<int>(flags);
    }
  }
  return s;
}

std::vector<RegisterWrite> encode_move(const RegisterMap& map, const robot::ToolOffset& tool,
                                       const robot::MoveRequest& request) {
  std::vector<RegisterWrite> values;
  const auto wire = tool.reported_from_flange(request.base_T_flange);
  const auto v = pose_to_values(wire, map.target_rotation);
  for (std::size_t i = 0; i < v.size(); ++i) values.push_back({&map.target[i], v[i]});
  // The speed is rounded down to the register's resolution: the controller never receives more
  // than was requested (and checked against the limit), and never 0 (a speed below the
  // resolution was refused before it was queued).
  if (map.speed) {
    const double q = map.speed->quantum_si();
    const double speed = q > 0 ? std::floor(request.speed_m_s / q + 1e-9) * q : request.speed_m_s;
    if (!(speed > 0)) {
      throw RegisterError(robot::check_speed_resolution(request.speed_m_s, speed_resolution(map)).message);
    }
    values.push_back({&*map.speed, speed});
  }
  if (map.angular_speed) values.push_back({&*map.angular_speed, map.angular_speed_rad_s});
  for (const auto& k : map.move_constants) values.push_back({&k.reg, k.value});
  std::uint16_t scratch[2];
  for (const auto& w : values) encode(*w.spec, w.value_si, std::span<std::uint16_t>(scratch, 2));
  return values;
}

// ---- Heartbeat ----

void Heartbeat::observe(const RegisterImage& image, Clock::time_point now) {
  if (!map_.heartbeat) return;
  const double v = image.get(*map_.heartbeat);
  if (!value_ || *value_ != v) {
    value_ = v;
    changed_ = now;
  }
}

std::optional<Error> Heartbeat::stale(Clock::time_point now) const {
  if (!map_.heartbeat || !value_) return std::nullopt;
  const double age = ms_between(changed_, now);
  if (age <= map_.heartbeat_stale_ms) return std::nullopt;
  std::ostringstream os;
  os << map_.heartbeat->describe() << " unchanged at " << *value_ << " for " << age
     << " ms (bound " << map_.heartbeat_stale_ms << " ms): controller data is stale";
  return Error{ErrorCode::kStale, os.str(), 0};
}

void Heartbeat::fill(robot::FlangeSample& s, Clock::time_point now) const {
  s.heartbeat_available = map_.heartbeat.has_value();
  if (value_) {
    s.heartbeat = static_cast<std::uint64_t>(*value_);
    s.heartbeat_age_ms = ms_between(changed_, now);
  }
}

}  // namespace handeye::modbus::detail
