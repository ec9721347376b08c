// The one way motion reaches the robot from the service, so that a stop is final.
//
// Every motion request (a jog, a calibration) takes a ticket when it is requested. stop() makes
// every ticket issued so far invalid and sends the robot a stop, both under one lock; stop_one()
// does that for one ticket (the motion of a client that went away); move() sends a move only while
// its ticket is valid, under the same lock. So once a stop has returned, no motion it covers is
// ever sent, whatever thread was about to send it: a queued jog, a jog reading the flange pose,
// the procedure between two views. A move already sent when the stop comes is stopped by it (the
// driver completes it with kAborted). Callbacks may run on the caller's thread, even inside
// move() and the stops (the gate's lock held): they must not call the gate.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "handeye/robot/robot.hpp"

namespace handeye::service {

class MotionGate {
 public:
  using Ticket = std::uint64_t;

  explicit MotionGate(robot::Robot& robot) : robot_(robot) {}

  /// A ticket for a motion requested now: valid until a stop covers it.
  [[nodiscard]] Ticket ticket();
  [[nodiscard]] bool valid(Ticket ticket) const;

  /// Sends the move if no stop covered `ticket`; otherwise sends nothing and completes `done` at
  /// once with kAborted, naming the stop's reason.
  void move(Ticket ticket, const robot::MoveRequest& request, const robot::MoveCallback& done);

  /// Makes every ticket issued so far invalid and sends the robot a stop (`reason` is what later
  /// refused moves say); `done` gets the stop's result.
  void stop(const std::string& reason, const robot::StopCallback& done);
  /// Makes `ticket` invalid and sends the robot a stop (whatever moves is that motion's);
  /// other tickets stay valid.
  void stop_one(Ticket ticket, const std::string& reason, const robot::StopCallback& done);

  /// The robot as the procedure sees it: its moves go through move(ticket); pose reads, status and
  /// its own stops pass straight through (a stop of the procedure's does not invalidate tickets:
  /// it may still return to the start pose after stopping a failed move).
  [[nodiscard]] std::unique_ptr<robot::Robot> gated(Ticket ticket);

 private:
  robot::Robot& robot_;
  mutable std::mutex mutex_;
  [[nodiscard]] bool valid_locked(Ticket ticket) const { return ticket >= valid_from_ && revoked_.count(ticket) == 0; }
  Ticket next_ = 1;        ///< the next ticket issued
  Ticket valid_from_ = 1;  ///< tickets below were covered by stop()
  std::map<Ticket, std::string> revoked_;  ///< stop_one(), with the reason (at or above valid_from_ only)
  std::string last_reason_;
};

}  // namespace handeye::service
