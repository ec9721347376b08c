#include "handeye/can/piper_codec.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace handeye::can {
namespace {

std::string hex_id(std::uint32_t id) {
  char b[16];
  std::snprintf(b, sizeof b, "0x%03X", id);
  return b;
}

void check(const CanFrame& f, std::uint32_t id, const char* what) {
  if (f.error || f.rtr || f.extended || f.id != id) {
    throw CanCodecError(std::string(what) + ": expected frame " + hex_id(id) + ", got " + to_candump(f));
  }
  if (f.dlc != 8) {
    throw CanCodecError(std::string(what) + " frame " + hex_id(id) + ": DLC " + std::to_string(f.dlc) +
                        ", expected 8 (" + to_candump(f) + ")");
  }
}

std::int32_t to_counts(double v, double per_count, const std::string& what) {
  const double c = std::nearbyint(v / per_count);
  if (!std::isfinite(c) || c < -2147483648.0 || c > 2147483647.0) {
    throw CanCodecError(what + ": value " + std::to_string(v) + " does not fit int32 counts");
  }
  return static_cast<std::int32_t>(c);
}

CanFrame frame(std::uint32_t id) {
  CanFrame f;
  f.id = id;
  f.dlc = 8;
  return f;
}

}  // namespace

std::string arm_status_text(std::uint8_t s) {
  switch (s) {
    case 0x00: return "normal";
    case 0x01: return "emergency stop";
    case 0x02: return "no inverse kinematics solution";
    case 0x03: return "singularity";
    case 0x04: return "target angle exceeds limit";
    case 0x05: return "joint communication error";
    case 0x06: return "joint brake not released";
    case 0x07: return "collision";
    case 0x08: return "overspeed during drag teaching";
    case 0x09: return "joint status abnormal";
    case 0x0A: return "other error";
    case 0x0B: return "teach record";
    case 0x0C: return "teach execution";
    case 0x0D: return "teach pause";
    case 0x0E: return "main controller NTC over temperature";
    case 0x0F: return "release resistor NTC over temperature";
    default: return "unknown arm status " + std::to_string(s);
  }
}

CanFrame encode_status(const PiperStatus& s, const PiperPreset& p) {
  CanFrame f = frame(p.status_id);
  f.data = {s.ctrl_mode, s.arm_status, s.mode_feed, s.teach_status, s.motion_status, s.trajectory_num,
            static_cast<std::uint8_t>(s.err_code >> 8), static_cast<std::uint8_t>(s.err_code & 0xFF)};
  return f;
}

PiperStatus decode_status(const CanFrame& f, const PiperPreset& p) {
  check(f, p.status_id, "status");
  PiperStatus s;
  s.ctrl_mode = f.data[0];
  s.arm_status = f.data[1];
  s.mode_feed = f.data[2];
  s.teach_status = f.data[3];
  s.motion_status = f.data[4];
  s.trajectory_num = f.data[5];
  s.err_code = static_cast<std::uint16_t>(f.data[6] << 8 | f.data[7]);
  return s;
}

std::array<CanFrame, 3> encode_pose(const core::Pose& pose, std::uint32_t xy_id, std::uint32_t zrx_id,
                                    std::uint32_t ryrz_id, const PiperPreset& p) {
  const Eigen::Vector3d t = pose.translation();
  const Eigen::Vector3d a = core::matrix_to_euler(pose.linear(), p.euler);
  std::array<CanFrame, 3> out{frame(xy_id), frame(zrx_id), frame(ryrz_id)};
  put_be32(out[0], 0, to_counts(t.x(), p.position_m_per_count, hex_id(xy_id) + " X"));
  put_be32(out[0], 4, to_counts(t.y(), p.position_m_per_count, hex_id(xy_id) + " Y"));
  put_be32(out[1], 0, to_counts(t.z(), p.position_m_per_count, hex_id(zrx_id) + " Z"));
  put_be32(out[1], 4, to_counts(a[0], p.angle_rad_per_count, hex_id(zrx_id) + " RX"));
  put_be32(out[2], 0, to_counts(a[1], p.angle_rad_per_count, hex_id(ryrz_id) + " RY"));
  put_be32(out[2], 4, to_counts(a[2], p.angle_rad_per_count, hex_id(ryrz_id) + " RZ"));
  return out;
}

core::Pose decode_pose(const CanFrame& xy, const CanFrame& zrx, const CanFrame& ryrz, std::uint32_t xy_id,
                       std::uint32_t zrx_id, std::uint32_t ryrz_id, const PiperPreset& p) {
  check(xy, xy_id, "pose X|Y");
  check(zrx, zrx_id, "pose Z|RX");
  check(ryrz, ryrz_id, "pose RY|RZ");
  const double q = p.position_m_per_count, r = p.angle_rad_per_count;
  const Eigen::Vector3d t(get_be32(xy, 0) * q, get_be32(xy, 4) * q, get_be32(zrx, 0) * q);
  const Eigen::Vector3d a(get_be32(zrx, 4) * r, get_be32(ryrz, 0) * r, get_be32(ryrz, 4) * r);
  return core::make_pose(core::euler_to_matrix(a, p.euler), t);
}

CanFrame encode_motion_mode(std::uint8_t percent, const PiperPreset& p) {
  CanFrame f = frame(p.motion_mode_id);
  f.data = {0x01, p.move_mode, percent, 0x00, 0x00, 0x00, 0x00, 0x00};
  return f;
}

CanFrame encode_estop(bool stop, const PiperPreset& p) {
  CanFrame f = frame(p.estop_id);
  f.data = {static_cast<std::uint8_t>(stop ? 0x01 : 0x02), 0, 0, 0, 0, 0, 0, 0};
  return f;
}

std::uint8_t speed_percent(double speed_m_s, const PiperPreset& p) {
  // Rounded down, never above the request (the speed limit is checked on the request). Below 1 %
  // the driver refuses the move (speed_resolution); the clamp only keeps the byte from being 0.
  const double pc = std::floor(100.0 * speed_m_s / p.full_speed_m_s + 1e-9);
  return static_cast<std::uint8_t>(std::clamp(pc, 1.0, 100.0));
}

std::optional<core::Pose> FeedbackAssembler::add(const CanFrame& f, Clock::time_point t, std::string* problem) {
  auto report = [&](const std::string& s) {
    if (problem != nullptr) *problem = s;
  };
  if (f.error || f.extended || f.rtr) return std::nullopt;
  const bool in_window = xy_ && t - started_ <= p_.cycle_window;
  if (f.id == p_.pose_xy_id) {
    if (xy_) {
      report("feedback cycle discarded: frame " + hex_id(zrx_ ? p_.pose_ryrz_id : p_.pose_zrx_id) +
             " missing before the next " + hex_id(p_.pose_xy_id));
    }
    xy_.reset();
    zrx_.reset();
    if (f.dlc != 8) {
      report("frame " + hex_id(f.id) + ": DLC " + std::to_string(f.dlc) + ", expected 8");
      return std::nullopt;
    }
    xy_ = f;
    started_ = t;
    return std::nullopt;
  }
  if (f.id == p_.pose_zrx_id) {
    if (!xy_ || zrx_ || !in_window || f.dlc != 8) {
      report("frame " + hex_id(f.id) + " outside a feedback cycle (" +
             (!xy_ ? "no " + hex_id(p_.pose_xy_id) + " before it" : zrx_ ? "repeated" : !in_window ? "late" : "DLC " + std::to_string(f.dlc)) + ")");
      xy_.reset();
      zrx_.reset();
      return std::nullopt;
    }
    zrx_ = f;
    return std::nullopt;
  }
  if (f.id == p_.pose_ryrz_id) {
    if (!xy_ || !zrx_ || !in_window || f.dlc != 8) {
      report("frame " + hex_id(f.id) + " outside a feedback cycle (" +
             (!xy_ ? "no " + hex_id(p_.pose_xy_id) + " before it" : !zrx_ ? "no " + hex_id(p_.pose_zrx_id) + " before it" : !in_window ? "late" : "DLC " + std::to_string(f.dlc)) + ")");
      xy_.reset();
      zrx_.reset();
      return std::nullopt;
    }
    const core::Pose pose = decode_pose(*xy_, *zrx_, f, p_.pose_xy_id, p_.pose_zrx_id, p_.pose_ryrz_id, p_);
    xy_.reset();
    zrx_.reset();
    return pose;
  }
  return std::nullopt;
}

}  // namespace handeye::can
