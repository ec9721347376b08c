// Simulated Cartesian motion shared by the Modbus and CAN simulators (private to sim/robot).
// The commanded flange pose follows a straight line and the rotation geodesic with a trapezoidal
// profile; the actual pose follows it through a first-order servo lag; a move is done once the
// profile has ended and the actual pose has stayed in the in-position window for the settling time.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>

#include "handeye/core/pose.hpp"

namespace handeye::sim {

struct MotionLimitsSim {
  double max_accel_m_s2 = 2.0;
  double max_angular_speed_rad_s = 1.5;
  double max_angular_accel_rad_s2 = 6.0;
  double servo_lag_s = 0.005;
  double in_position_m = 0.0002;
  double in_position_rad = 0.0005;
  std::chrono::milliseconds settle{20};
};

/// Trapezoidal profile over distance d with speed limit v and acceleration a.
struct Trapezoid {
  double d = 0, v = 1, a = 1, ta = 0, tc = 0, total = 0;
  Trapezoid() = default;
  Trapezoid(double dist, double vmax, double amax);
  [[nodiscard]] double at(double t) const;  ///< distance covered at time t
};

class Motion {
 public:
  using Clock = std::chrono::steady_clock;
  Motion(MotionLimitsSim limits, const core::Pose& start) : lim_(limits), truth_(start), commanded_(start) {}

  /// Starts a move at speed (m/s) times speed_factor (also scaling the angular limit).
  void start(const core::Pose& to, double speed_m_s, double speed_factor, Clock::time_point now);
  /// Stops where the robot is (commanded = actual).
  void abort();
  /// Advances by dt; returns true when the move in progress has just completed.
  bool step(Clock::time_point now, double dt_s);
  [[nodiscard]] bool moving() const { return move_.has_value(); }
  /// Fraction of the path covered by the commanded pose (0..1), 0 when idle.
  [[nodiscard]] double progress(Clock::time_point now) const;
  [[nodiscard]] const core::Pose& truth() const { return truth_; }
  /// Moves completed so far and their time from the command to done (profile, lag and settle).
  [[nodiscard]] std::uint64_t completed_moves() const { return completed_moves_; }
  [[nodiscard]] double completed_motion_s() const { return completed_motion_s_; }
  /// Where the flange is commanded to be; with no move in progress the actual pose converges to it.
  [[nodiscard]] const core::Pose& commanded() const { return commanded_; }

 private:
  struct Move {
    core::Pose from, to;
    Trapezoid profile;
    double path = 0;
    Clock::time_point started;
    std::optional<Clock::time_point> in_window_since;
  };
  MotionLimitsSim lim_;
  core::Pose truth_, commanded_;
  std::optional<Move> move_;
  std::uint64_t completed_moves_ = 0;
  double completed_motion_s_ = 0.0;
};

}  // namespace handeye::sim
