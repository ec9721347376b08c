// A robot that answers at once and never blocks, and records what it was sent: the service's unit
// tests and fuzzers (through fake_cell.hpp) and the adaptive procedure's tests
// (adaptive_procedure_test.cpp, which put it in a synthetic cell through its arrival function)
// drive it instead of a controller.
#pragma once

#include <functional>
#include <mutex>
#include <string>
#include <vector>

#include "handeye/robot/robot.hpp"

namespace handeye::fake {

/// Reports a fixed pose (the last target, or what its arrival function makes of it), completes
/// every stop at once, and records the moves and stops it was given. Moves complete at once, or,
/// with hold_moves(true) or hold_after(n), only when a stop comes (kAborted) or release() is
/// called: a move in flight that a test can watch being stopped.
class Robot final : public robot::Robot {
 public:
  /// The pose the robot reports once it has reached a commanded one (called under the robot's
  /// lock: it must not call back into the robot).
  using Arrival = std::function<core::Pose(const core::Pose& commanded)>;
  Robot() = default;
  /// Starts at `start`, as arrival reports it there.
  Robot(Arrival arrival, const core::Pose& start) : arrival_(std::move(arrival)), pose_(arrive(start)) {}
  void start() override {}
  void shutdown() override {}
  [[nodiscard]] robot::LinkStatus status() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return {held_ ? robot::LinkState::kMoving : robot::LinkState::kReady, "", 0, 0};
  }
  [[nodiscard]] robot::SpeedResolution speed_resolution() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return resolution_;
  }
  /// The speed step the fake link states (default: continuous).
  void set_speed_resolution(robot::SpeedResolution r) {
    std::lock_guard<std::mutex> lock(mutex_);
    resolution_ = std::move(r);
  }
  void async_read_pose(robot::PoseCallback done) override {
    robot::FlangeSample s;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      s.base_T_flange = pose_;
      s.sequence = ++sequence_;
    }
    s.heartbeat = s.sequence;
    s.stamp = robot::Clock::now();
    done({s, {}});
  }
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      moves_.push_back(request.base_T_flange);
      commands_.push_back("move");
      if (hold_after_ >= 0 && static_cast<int>(moves_.size()) > hold_after_) {
        held_ = std::move(done);
        target_ = request.base_T_flange;
        return;
      }
      pose_ = arrive(request.base_T_flange);
    }
    done({});
  }
  void async_stop(robot::StopCallback done) override {
    robot::MoveCallback held;
    robot::ErrorCode ends = robot::ErrorCode::kAborted;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ends = stop_ends_with_;
      ++stops_;
      commands_.push_back("stop");
      held = std::move(held_);
      held_ = nullptr;
    }
    if (held) {
      held({{ends, ends == robot::ErrorCode::kAborted ? "stopped on request" : "the controller's condition after the stop", 0},
            std::chrono::milliseconds(0)});
    }
    done(robot::Error::none());
  }
  /// How a held move ends when a stop comes: kAborted (default), or the condition a controller
  /// reports instead (the PiPER arm over CAN: kEmergencyStop).
  void set_stop_ends_with(robot::ErrorCode code) {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ends_with_ = code;
  }
  /// Every move from now on held (true), or none (false).
  void hold_moves(bool hold) { hold_after(hold ? 0 : -1); }
  /// The moves after the first n (counted from the start) held; -1: none.
  void hold_after(int n) {
    std::lock_guard<std::mutex> lock(mutex_);
    hold_after_ = n;
  }
  /// Completes the move held, at its target; false if none is held.
  bool release() {
    robot::MoveCallback held;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      held = std::move(held_);
      held_ = nullptr;
      if (held) pose_ = arrive(target_);
    }
    if (held) held({});
    return static_cast<bool>(held);
  }
  [[nodiscard]] bool moving() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return static_cast<bool>(held_);
  }
  [[nodiscard]] std::size_t moves() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return moves_.size();
  }
  /// The targets of the moves, in the order received.
  [[nodiscard]] std::vector<core::Pose> commanded_poses() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return moves_;
  }
  [[nodiscard]] int stops() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stops_;
  }
  /// "move" and "stop" in the order received.
  [[nodiscard]] std::vector<std::string> commands() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return commands_;
  }

 private:
  core::Pose arrive(const core::Pose& commanded) const { return arrival_ ? arrival_(commanded) : commanded; }

  mutable std::mutex mutex_;
  Arrival arrival_;
  core::Pose pose_ = core::make_pose(Eigen::Matrix3d::Identity(), {0.4, 0.0, 0.3});
  core::Pose target_ = core::Pose::Identity();
  std::uint64_t sequence_ = 0;
  std::vector<core::Pose> moves_;
  std::vector<std::string> commands_;
  int stops_ = 0;
  robot::SpeedResolution resolution_;
  int hold_after_ = -1;
  robot::ErrorCode stop_ends_with_ = robot::ErrorCode::kAborted;
  robot::MoveCallback held_;
};

}  // namespace handeye::fake
