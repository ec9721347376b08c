// A Robot over Modbus/TCP (libmodbus, hidden behind pImpl), driven by a RegisterMap.
//
// The driver owns one thread and one libmodbus context. Requests from the caller are queued
// (bounded) and served in order between the polls of an active move. Every Modbus transaction is
// bounded by response_timeout; after a timeout stale replies are flushed; after
// max_consecutive_timeouts timeouts or any broken connection the link is closed and reopened with
// exponential backoff (backoff_initial doubling up to backoff_max). While the link is down, reads
// and moves fail at once with kNotConnected. A move that fails because the link dropped (and a stop
// asked for while it was down) leaves a stop owed: the first command on the new connection is that
// stop, so the controller does not finish a move the caller was told had failed; until it is sent
// no move is.
//
// Inside (drivers/modbus/src): the transport (connection, framing, timeouts, reconnect), the
// register image (what the map's registers mean) and the handshake (command, acknowledge, the
// motion protocol), each with its contract in its header; modbus_robot.cpp is the queue and thread.
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include "handeye/modbus/register_map.hpp"
#include "handeye/robot/robot.hpp"

namespace handeye::modbus {

struct ModbusRobotConfig {
  std::string host = "127.0.0.1";
  int port = 502;
  int unit_id = 1;  ///< Modbus unit (slave) identifier
  RegisterMap map;
  robot::MotionLimits limits;
  /// Used when map.reports_tcp: the pose and targets on the wire are base_T_tcp.
  core::Pose flange_T_tcp = core::Pose::Identity();

  std::chrono::milliseconds response_timeout{250};
  std::chrono::milliseconds poll_period{10};     ///< status polling while a move is active
  std::chrono::milliseconds status_period{100};  ///< status/heartbeat polling when idle
  std::chrono::milliseconds backoff_initial{100};
  std::chrono::milliseconds backoff_max{2000};
  /// Without an ack register: how long to wait for "moving" before trusting "done".
  std::chrono::milliseconds start_grace{300};
  int max_consecutive_timeouts = 2;
  std::size_t max_queue = 64;
  robot::Dispatcher dispatcher;  ///< empty: callbacks run on the driver's thread
};

/// Checks the configuration; throws std::invalid_argument naming the field and its value.
void validate(const ModbusRobotConfig& config);

/// The speed step of a map: its speed register's scale in m/s (0 for a float32 register or a map
/// without one), named by the register.
robot::SpeedResolution speed_resolution(const RegisterMap& map);

class ModbusRobot final : public robot::Robot {
 public:
  explicit ModbusRobot(ModbusRobotConfig config);
  ~ModbusRobot() override;
  ModbusRobot(const ModbusRobot&) = delete;
  ModbusRobot& operator=(const ModbusRobot&) = delete;

  void start() override;
  void shutdown() override;
  [[nodiscard]] robot::LinkStatus status() const override;
  [[nodiscard]] robot::SpeedResolution speed_resolution() const override;
  void async_read_pose(robot::PoseCallback done) override;
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override;
  void async_stop(robot::StopCallback done) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::modbus
