// A Robot over CAN with the PiPER protocol (piper_codec.hpp). The arm streams its status and end
// pose every control cycle; the driver keeps the latest pose assembled from one complete cycle
// (freshness proof: the cycle counter and the age of the last cycle) and commands moves with
// 0x151 + 0x152..0x154, stop with 0x150 (quick stop; the next move resumes first). A move during
// which the link is lost (no feedback for lost_after, bus-off, the socket failing) fails at once
// with kNotConnected and the quick stop is sent; it is owed until the arm is heard from again, and
// then sent before anything else, so the arm does not finish a move the caller was told had failed.
#pragma once

#include <chrono>
#include <functional>
#include <memory>

#include "handeye/can/can_bus.hpp"
#include "handeye/can/piper_codec.hpp"
#include "handeye/robot/robot.hpp"

namespace handeye::can {

struct CanRobotConfig {
  PiperPreset preset;
  robot::MotionLimits limits;
  bool controller_uses_tcp = false;  ///< PiPER's end pose is taken as the flange (ASSUMED)
  core::Pose flange_T_tcp = core::Pose::Identity();
  std::chrono::milliseconds stale_after{100};  ///< no complete feedback cycle for this long: stale
  /// No feedback for this long during a move: the link is lost, the move fails and the arm is told
  /// to stop (and again once it is heard from). At least stale_after (the larger of the two counts).
  /// Judged only on a watchdog tick that came on time (a process that was not running cannot tell
  /// the arm's silence from its own frames waiting unread).
  std::chrono::milliseconds lost_after{500};
  std::chrono::milliseconds start_grace{300};  ///< trust "target reached" without having seen "moving"
  std::chrono::milliseconds watchdog_period{10};
  robot::Dispatcher dispatcher;
  /// Called (on the bus thread or the caller's) for every frame sent and received.
  std::function<void(const CandumpRecord&)> recorder;
};

/// PiPER's speed step: one percent of full_speed_m_s (the speed byte of 0x151).
robot::SpeedResolution speed_resolution(const PiperPreset& preset);

class CanRobot final : public robot::Robot {
 public:
  CanRobot(CanRobotConfig config, std::unique_ptr<CanBus> bus);
  ~CanRobot() override;
  CanRobot(const CanRobot&) = delete;
  CanRobot& operator=(const CanRobot&) = delete;

  void start() override;
  void shutdown() override;
  [[nodiscard]] robot::LinkStatus status() const override;
  [[nodiscard]] robot::SpeedResolution speed_resolution() const override;
  void async_read_pose(robot::PoseCallback done) override;
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override;
  void async_stop(robot::StopCallback done) override;

  /// Frames and cycles seen so far (for diagnostics and tests).
  struct Counters {
    std::uint64_t frames = 0, cycles = 0, discarded_cycles = 0, error_frames = 0;
    std::string last_problem;
  };
  [[nodiscard]] Counters counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::can
