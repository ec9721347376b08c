// A simulated six-axis robot controller serving Modbus/TCP on 127.0.0.1 with a RegisterMap
// (the same presets the driver reads), for tests, benchmarks and the handeye-sim-robot program.
//
// Motion: the commanded flange pose follows a straight line (translation) and a geodesic
// (rotation) with a trapezoidal speed profile bounded by the requested speed (times the speed
// factor), the linear acceleration and the angular speed/acceleration limits; the actual pose
// follows the commanded one through a first-order servo lag; a move is done once the profile has
// ended and the actual pose has stayed inside the in-position window for the settling time.
// Reported pose = the pose the controller believes in (arm_error.hpp: repeatability and kinematic
// error), with a fixed bias and Gaussian noise per read, then the map's quantisation.
// Faults are injected on command. Every command received is recorded. The server thread stops by
// itself after max_lifetime.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "handeye/core/pose.hpp"
#include "handeye/modbus/register_map.hpp"
#include "handeye/sim/arm_error.hpp"

namespace handeye::sim {

struct SimRobotConfig {
  modbus::RegisterMap map;
  int port = 0;  ///< 0: pick a free port (see SimRobot::port())
  core::Pose initial_base_T_flange = core::Pose::Identity();
  core::Pose flange_T_tcp = core::Pose::Identity();  ///< used when map.reports_tcp

  double max_accel_m_s2 = 2.0;
  double max_angular_speed_rad_s = 1.5;
  double max_angular_accel_rad_s2 = 6.0;
  double default_speed_m_s = 0.1;  ///< when the map has no speed register
  double servo_lag_s = 0.005;
  double in_position_m = 0.0002;
  double in_position_rad = 0.0005;
  std::chrono::milliseconds settle{20};

  Eigen::Vector3d bias_translation_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d bias_rotation_rad = Eigen::Vector3d::Zero();  ///< rotation vector, left-applied
  double noise_translation_m = 0.0;  ///< sigma per axis
  double noise_rotation_rad = 0.0;   ///< sigma per rotation-vector axis
  /// The arm's own error (repeatability per move, kinematic error), applied before the bias, the
  /// per-read noise and the quantisation.
  ArmErrorConfig arm_error;
  std::uint64_t seed = 1;

  std::chrono::milliseconds tick{2};
  std::chrono::milliseconds heartbeat_period{10};
  std::chrono::milliseconds max_lifetime{120000};
};

struct CommandRecord {
  enum class Kind { kMove, kStop, kUnknown };
  Kind kind = Kind::kUnknown;
  int raw_command = 0;
  core::Pose base_T_flange = core::Pose::Identity();  ///< move target, converted to the flange
  double speed_m_s = 0.0;
  std::chrono::steady_clock::time_point when;
};

struct MotionTotals {
  std::uint64_t moves = 0;
  double seconds = 0.0;
};

class SimRobot {
 public:
  explicit SimRobot(SimRobotConfig config);
  ~SimRobot();
  SimRobot(const SimRobot&) = delete;
  SimRobot& operator=(const SimRobot&) = delete;

  /// Binds 127.0.0.1:port and starts the server thread; returns the port. Throws
  /// std::runtime_error (with the system's reason) if it cannot listen.
  int start();
  /// Stops the server thread (bounded by one tick plus one request). Idempotent.
  void stop();
  [[nodiscard]] int port() const;
  [[nodiscard]] bool running() const;

  [[nodiscard]] core::Pose true_base_T_flange() const;
  [[nodiscard]] bool moving() const;
  /// Where the flange comes to rest: the commanded pose once no move is in progress (the actual
  /// pose converges to it through the servo lag); std::nullopt during a move.
  [[nodiscard]] std::optional<core::Pose> resting_base_T_flange() const;
  /// Moves completed so far and their total time from the command's arrival to done (the motion
  /// profile, the servo lag and the in-position settle): the robot's own share of a calibration.
  [[nodiscard]] MotionTotals completed_motion() const;
  [[nodiscard]] std::vector<CommandRecord> commands() const;
  [[nodiscard]] std::uint64_t requests_served() const;
  /// TCP connections accepted so far, including those refused during a link drop.
  [[nodiscard]] std::uint64_t connections_accepted() const;

  // Faults.
  /// Closes every connection and refuses (accepts and closes) new ones for the duration.
  void drop_link(std::chrono::milliseconds duration);
  void freeze_heartbeat(bool frozen);
  /// The next move faults / e-stops when it has covered at_fraction of its path. The reason code
  /// goes to the reason register, or is the fault-flag bit for maps with fault flags. A map with
  /// neither an estop code nor fault flags (ur) models an e-stop as the script halting: the
  /// heartbeat freezes.
  void fault_during_next_move(int reason_code, double at_fraction = 0.5);
  void estop_during_next_move(int reason_code, double at_fraction = 0.5);
  void refuse_next_move(int reason_code);
  /// The robot moves at factor times the commanded speed (slow move: factor < 1).
  void set_speed_factor(double factor);
  /// Clears a fault or e-stop: status back to idle.
  void clear_fault();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::sim
