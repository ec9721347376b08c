// The simulated arm's CAN side for handeye-sim: a Unix SOCK_SEQPACKET socket at a path, each
// packet one struct can_frame (the seam of handeye/can/can_bus.hpp, reachable by another
// process). Each connection gets a SimCanRobot (PiPER preset) that starts where the previous one
// left the arm, as a controller keeps its pose across a reconnected cable.
#pragma once

#include <filesystem>
#include <memory>
#include <vector>

#include "handeye/sim/sim_can_robot.hpp"

namespace handeye::sim {

class SimCanServer {
 public:
  /// Binds and listens at `path` (replacing a stale socket file); throws std::system_error naming it.
  SimCanServer(SimCanConfig config, std::filesystem::path path);
  ~SimCanServer();
  SimCanServer(const SimCanServer&) = delete;
  SimCanServer& operator=(const SimCanServer&) = delete;

  void start();
  void stop();  ///< bounded; idempotent; removes the socket file

  [[nodiscard]] core::Pose true_base_T_flange() const;
  /// SimCanRobot::resting_base_T_flange of the connected arm; between connections, where it was left.
  [[nodiscard]] std::optional<core::Pose> resting_base_T_flange() const;
  /// SimCanRobot::completed_motion over every connection.
  [[nodiscard]] MotionTotals completed_motion() const;
  /// Every command of every connection, in order.
  [[nodiscard]] std::vector<CommandRecord> commands() const;
  [[nodiscard]] int connections() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::sim
