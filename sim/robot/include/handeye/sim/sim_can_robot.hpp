// The simulated robot speaking the PiPER CAN preset on one end of a CAN seam (a
// socketpair(AF_UNIX, SOCK_SEQPACKET) carrying struct can_frame; see handeye/can/can_bus.hpp).
// Every cycle it sends the status frame and the three end-pose frames; it takes 0x150-0x154
// commands. Same motion model as SimRobot; faults on command; every command recorded.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "handeye/can/piper_codec.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/sim/sim_robot.hpp"

namespace handeye::sim {

struct SimCanConfig {
  can::PiperPreset preset;
  core::Pose initial_base_T_flange = core::Pose::Identity();
  double max_accel_m_s2 = 2.0;
  double max_angular_speed_rad_s = 1.5;
  double in_position_m = 0.0002;
  double in_position_rad = 0.0005;
  std::chrono::milliseconds settle{20};
  double noise_translation_m = 0.0;
  double noise_rotation_rad = 0.0;
  ArmErrorConfig arm_error;  ///< the arm's own error (arm_error.hpp), before the per-read noise
  std::uint64_t seed = 1;
  std::chrono::milliseconds cycle{10};  ///< feedback period
  std::chrono::milliseconds max_lifetime{60000};
};

class SimCanRobot {
 public:
  /// Takes ownership of fd (the simulator's end of the seam).
  SimCanRobot(SimCanConfig config, int fd);
  ~SimCanRobot();
  SimCanRobot(const SimCanRobot&) = delete;
  SimCanRobot& operator=(const SimCanRobot&) = delete;

  void start();
  void stop();  ///< bounded by one cycle; idempotent

  [[nodiscard]] core::Pose true_base_T_flange() const;
  [[nodiscard]] bool moving() const;
  /// Where the flange comes to rest: the commanded pose once no move is in progress (the actual
  /// pose converges to it through the servo lag); std::nullopt during a move.
  [[nodiscard]] std::optional<core::Pose> resting_base_T_flange() const;
  /// Moves completed so far and their total time from the command's arrival to done (the motion
  /// profile, the servo lag and the in-position settle): the robot's own share of a calibration.
  [[nodiscard]] MotionTotals completed_motion() const;
  [[nodiscard]] std::vector<CommandRecord> commands() const;
  [[nodiscard]] std::uint64_t cycles_sent() const;

  // Faults.
  void drop_frames(std::uint32_t id, int count);         ///< skip the next count frames with this id
  void delay_frame(std::uint32_t id, std::chrono::microseconds delay);  ///< once: send it late
  void stop_feedback(bool stopped);                      ///< arm silent (it still hears commands)
  /// The cable is pulled for the duration: no feedback goes out, and commands sent meanwhile are
  /// lost (never recorded); the arm carries on with the move it has.
  void cut_link(std::chrono::milliseconds duration);
  void send_error_frame(std::uint32_t error_class);      ///< e.g. can::kErrBusOff
  void fault_during_next_move(std::uint8_t arm_status, double at_fraction = 0.5);
  void set_speed_factor(double factor);
  void clear_fault();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::sim
