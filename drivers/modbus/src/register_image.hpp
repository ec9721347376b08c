// The register image of the Modbus robot driver: what the preset's register map says the
// controller's registers mean. Which registers a pose read and a status read need, how a flange
// pose and a move (target, speed, constants) are encoded into holding registers, how the pose,
// the status (code, reason, fault flags, acknowledge) and the heartbeat are decoded from the
// registers as last read. Pure code over RegisterImage and RegisterMap: no I/O, no libmodbus,
// no sequencing (handshake.hpp decides when each is read or written).
//
// Contract:
// - Decoders read only registers the matching *_registers() list names; they throw (RegisterError
//   or std::invalid_argument, the message naming the register) on a value that cannot be decoded.
// - encode_move() encodes every value before returning, so a value that does not fit its
//   register is refused (RegisterError) before anything is sent. The speed is rounded down to the
//   register's resolution: the controller never receives more than was requested.
// - Poses on the wire are base_T_tcp when the map reports the TCP; the decoders and encoders
//   convert through the tool offset, so callers only see base_T_flange.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "handeye/modbus/codec.hpp"
#include "handeye/modbus/register_map.hpp"
#include "handeye/robot/robot.hpp"
#include "transport.hpp"

namespace handeye::modbus::detail {

/// The registers a pose read needs (the pose, and the heartbeat read with it).
std::vector<const RegisterSpec*> pose_registers(const RegisterMap& map);
/// The registers a status read needs (status, reason, ack, fault flags, heartbeat).
std::vector<const RegisterSpec*> status_registers(const RegisterMap& map);

/// base_T_flange from the pose registers.
core::Pose decode_pose(const RegisterMap& map, const robot::ToolOffset& tool, const RegisterImage& image);

/// A decoded status read. kind is nullopt when the raw code is not one the map names.
struct StatusReading {
  std::optional<StatusKind> kind;
  int raw = 0;              ///< the status register's value
  std::string reason;       ///< the reason's or the fault flags' text; empty when none
  int reason_code = 0;      ///< the reason code, or the fault-flag word
  std::optional<int> ack;   ///< the acknowledge register, when the map has one
};
/// Set fault flags override the status code: kEmergencyStop if any is an e-stop bit, else kFault.
StatusReading decode_status(const RegisterMap& map, const RegisterImage& image);

/// The values a move writes before its command: the target, the speed, the angular speed and the
/// map's constants. Throws RegisterError naming the register that cannot hold its value.
std::vector<RegisterWrite> encode_move(const RegisterMap& map, const robot::ToolOffset& tool,
                                       const robot::MoveRequest& request);

/// The controller's heartbeat: when its value was last seen to change. With no heartbeat register
/// in the map, nothing is ever stale.
class Heartbeat {
 public:
  explicit Heartbeat(const RegisterMap& map) : map_(map) {}
  /// Takes the heartbeat register from an image just read.
  void observe(const RegisterImage& image, robot::Clock::time_point now);
  /// Forgets the last value (a new connection).
  void reset() { value_.reset(); }
  /// kStale, naming the register, its value and the bound, once it has not changed for longer
  /// than the map's heartbeat_stale_ms.
  [[nodiscard]] std::optional<robot::Error> stale(robot::Clock::time_point now) const;
  /// Fills the heartbeat fields of a pose sample.
  void fill(robot::FlangeSample& s, robot::Clock::time_point now) const;

 private:
  const RegisterMap& map_;
  std::optional<double> value_;
  robot::Clock::time_point changed_;
};

}  // namespace handeye::modbus::detail
