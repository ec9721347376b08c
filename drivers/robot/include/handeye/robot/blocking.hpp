// Blocking robot calls: the one place where the asynchronous Robot interface is waited for.
//
// The procedure, the service and the tests all need "read the pose, then go on", "move there and
// wait", "stop and wait". BlockingRobot does that over any Robot, with one timeout rule (WaitRule)
// and an optional abort flag, and answers with the interface's own result types: a wait that
// runs out is an Error with ErrorCode::kTimeout whose message names the bound and how it was
// derived; an abort is ErrorCode::kAborted. Nothing throws.
//
// The timeout rule (WaitRule), stated once:
//   - read_pose and stop: read_factor x response_timeout (the link's bound of one transaction;
//     a call waits behind the transaction in progress and takes one or two of its own). The daemon
//     uses 4 x robot.response_timeout_ms: 1 s at the default 250 ms.
//   - a move's own bound (MoveRequest::timeout, which the driver enforces too):
//       min(max_move, travel + settle + margin),
//       travel = max(distance_m / speed_m_s, angle_rad / angular_speed_rad_s)
//     from the pose it starts at to its target (WaitRule::request builds such a request). The
//     waiter gives the driver the stop bound more to report its own timeout: a move is waited for
//     request.timeout + the stop bound, after which it is stopped and reported kTimeout.
//   - abort: the flag is polled every poll_period while a read or a move is waited for. An abort
//     during a move sends a stop (waited for its bound) and reports kAborted "robot stopped"; an
//     abort during a read reports kAborted. A stop is always waited for to its bound.
//
// A callback that arrives after its wait gave up is harmless (its state is shared, not on the
// waiter's stack). One BlockingRobot may be used by one thread at a time.
#pragma once

#include <atomic>
#include <chrono>
#include <future>
#include <memory>

#include "handeye/robot/robot.hpp"

namespace handeye::robot {

struct WaitRule {
  std::chrono::milliseconds response_timeout{250};  ///< the link's bound of one transaction
  int read_factor = 4;                              ///< reads and stops: this many response timeouts
  std::chrono::milliseconds settle{150};            ///< added to every move's bound
  std::chrono::milliseconds margin{2000};           ///< acceleration, handshake, a loaded host
  double angular_speed_rad_s = 0.35;                ///< slowest rotation assumed (20 deg/s)
  std::chrono::milliseconds max_move{20000};        ///< no move's bound exceeds it
  std::chrono::milliseconds poll_period{10};        ///< how often the abort flag is looked at

  /// Bound of a pose read or a stop: read_factor x response_timeout.
  [[nodiscard]] std::chrono::milliseconds read_bound() const;
  /// A move's own bound from `from` to `to` at `speed_m_s` (see the rule above).
  [[nodiscard]] std::chrono::milliseconds move_bound(const core::Pose& from, const core::Pose& to, double speed_m_s) const;
  /// A request to `to` at `speed_m_s` with timeout = move_bound(from, to, speed_m_s).
  [[nodiscard]] MoveRequest request(const core::Pose& from, const core::Pose& to, double speed_m_s) const;
};

class BlockingRobot {
 public:
  /// A move commanded and not yet waited for (the caller works meanwhile, e.g. on a frame).
  class Pending {
   public:
    Pending() = default;
    [[nodiscard]] bool active() const { return state_ != nullptr; }
    [[nodiscard]] Clock::time_point commanded() const { return commanded_; }

   private:
    friend class BlockingRobot;
    std::shared_ptr<std::promise<MoveResult>> state_;
    std::future<MoveResult> done_;
    Clock::time_point commanded_{};
    std::chrono::milliseconds timeout_{0};
  };

  /// `abort` may be null (never aborted); it must outlive this object.
  BlockingRobot(Robot& robot, WaitRule rule, const std::atomic<bool>* abort = nullptr);

  [[nodiscard]] const WaitRule& rule() const { return rule_; }
  [[nodiscard]] Robot& robot() const { return robot_; }

  /// The flange pose, or kTimeout after read_bound(), or kAborted, or the driver's error.
  PoseResult read_pose();
  /// Stops and waits up to read_bound(); kTimeout if no answer came by then.
  Error stop();
  /// Commands the move and waits for it (start_move + finish).
  MoveResult move(const MoveRequest& request);
  /// Commands the move and returns at once.
  Pending start_move(const MoveRequest& request);
  /// Waits for a pending move (request.timeout + read_bound()); on timeout or abort the robot is
  /// stopped. The pending move is spent afterwards (active() false).
  MoveResult finish(Pending& pending);

 private:
  Robot& robot_;
  WaitRule rule_;
  const std::atomic<bool>* abort_;
};

}  // namespace handeye::robot
