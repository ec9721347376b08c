// The robot link: what the daemon needs from a six-axis arm to calibrate a flange camera.
//
// A Robot reports the flange pose in the base frame (base_T_flange) with a timestamp and a
// freshness proof (the controller's heartbeat counter and the driver's sample sequence number),
// moves the flange to a Cartesian pose at a speed, and stops. Every operation is asynchronous:
// it queues work on the driver's own thread and returns at once; the result arrives through a
// plain std::function callback, delivered through the Dispatcher the caller configured (for the
// daemon: a post into its Boost.Asio event loop). No call blocks the caller for longer than it
// takes to lock a mutex; each operation finishes (successfully or with an Error) within the
// bounds set in the driver's configuration (response timeout, move timeout, queue length).
//
// No third-party type appears here: drivers hide their libraries (libmodbus, SocketCAN, Asio)
// behind pImpl.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "handeye/core/pose.hpp"

namespace handeye::robot {

using Clock = std::chrono::steady_clock;

/// Where the link stands. kFault and kEmergencyStop carry the controller's reason in LinkStatus.
enum class LinkState {
  kDisconnected,   ///< no connection (never connected, or lost; the driver is reconnecting)
  kReady,          ///< connected, heartbeat alive, idle
  kMoving,         ///< a move this driver commanded is in progress
  kFault,          ///< the controller reports a fault
  kEmergencyStop,  ///< the controller reports an emergency (or protective) stop
};
std::string_view to_string(LinkState state);

struct LinkStatus {
  LinkState state = LinkState::kDisconnected;
  std::string reason;   ///< controller's reason text (fault/e-stop) or the last link error
  int reason_code = 0;  ///< controller's raw reason code, 0 if none
  std::uint64_t reconnects = 0;  ///< successful connections after the first
};

enum class ErrorCode {
  kNone = 0,
  kNotConnected,   ///< the link is down; the driver is reconnecting
  kTimeout,        ///< no reply / no completion within the configured bound
  kStale,          ///< the controller's heartbeat stopped: the data cannot be trusted as fresh
  kOutOfLimits,    ///< refused by the driver: target outside the workspace box or speed too high
  kRefused,        ///< refused by the controller (with its reason)
  kFault,          ///< the controller faulted (with its reason)
  kEmergencyStop,  ///< the controller went into emergency stop (with its reason)
  kAborted,        ///< the move was stopped before completion (stop() or controller abort)
  kBusy,           ///< another move is in progress or the request queue is full
  kProtocol,       ///< malformed reply: a register value outside its documented codes
  kShutdown,       ///< the driver was shut down before the operation finished
};
std::string_view to_string(ErrorCode code);

struct Error {
  ErrorCode code = ErrorCode::kNone;
  std::string message;  ///< names the register / frame and the controller's or library's reason
  int reason_code = 0;  ///< controller's reason code when code is kFault/kEmergencyStop/kRefused

  [[nodiscard]] bool ok() const { return code == ErrorCode::kNone; }
  static Error none() { return {}; }
};

/// One flange pose reading.
struct FlangeSample {
  core::Pose base_T_flange = core::Pose::Identity();
  Clock::time_point stamp{};          ///< when the reply carrying the pose arrived
  std::uint64_t sequence = 0;         ///< driver's reading counter, +1 per successful read
  std::uint64_t heartbeat = 0;        ///< controller's heartbeat counter read with the pose
  double heartbeat_age_ms = 0.0;      ///< time since the heartbeat was last seen to change
  bool heartbeat_available = false;   ///< false when the protocol has no heartbeat register
};

struct PoseResult {
  std::optional<FlangeSample> sample;
  Error error;
  [[nodiscard]] bool ok() const { return error.ok() && sample.has_value(); }
};

struct MoveRequest {
  core::Pose base_T_flange = core::Pose::Identity();  ///< target flange pose in the base frame
  double speed_m_s = 0.05;                            ///< linear TCP speed
  std::chrono::milliseconds timeout{10000};           ///< whole move, command to completion
};

struct MoveResult {
  Error error;
  std::chrono::milliseconds duration{0};  ///< command sent to completion/failure
  [[nodiscard]] bool ok() const { return error.ok(); }
};

/// Limits the caller sets; the driver refuses (kOutOfLimits) any target outside them and never
/// sends it to the controller. The box bounds the flange origin in the base frame.
struct MotionLimits {
  Eigen::Vector3d workspace_min_m{-1.0, -1.0, 0.0};
  Eigen::Vector3d workspace_max_m{1.0, 1.0, 1.0};
  double max_speed_m_s = 0.25;
};

/// Checks a request against the limits; the error names the offending axis or value.
Error check_move(const MoveRequest& request, const MotionLimits& limits);

/// The smallest speed step a link can command: the scale of a Modbus map's speed register, the
/// PiPER's one percent of full speed. A speed below it would reach the controller as 0 (which
/// controllers take as "never arrive") or rounded up, faster than asked; drivers refuse it
/// (kOutOfLimits) and the daemon refuses it in its configuration and in jog requests.
struct SpeedResolution {
  double step_m_s = 0.0;  ///< 0: continuous (a float register) or no speed is sent at all
  std::string source;     ///< what sets it, for messages, e.g. "target.speed (holding register 136, uint16 ABCD, 1 mm/s)"
};

/// kOutOfLimits when speed_m_s is below resolution.step_m_s; the message names the speed, the step
/// and its source. Error::none() otherwise (and for a continuous link).
Error check_speed_resolution(double speed_m_s, const SpeedResolution& resolution);

/// Converts between the flange and the point the controller reports and targets. Controllers such
/// as UR report the tool centre point (base_T_tcp); with flange_T_tcp configured,
/// base_T_flange = base_T_tcp * flange_T_tcp^-1.
struct ToolOffset {
  bool controller_uses_tcp = false;
  core::Pose flange_T_tcp = core::Pose::Identity();

  [[nodiscard]] core::Pose flange_from_reported(const core::Pose& reported) const;
  [[nodiscard]] core::Pose reported_from_flange(const core::Pose& base_T_flange) const;
};

/// How a driver delivers callbacks. The default (empty) runs them on the driver's thread; the
/// daemon passes e.g. [&io](std::function<void()> f) { boost::asio::post(io, std::move(f)); }.
using Dispatcher = std::function<void(std::function<void()>)>;

using PoseCallback = std::function<void(const PoseResult&)>;
using MoveCallback = std::function<void(const MoveResult&)>;
using StopCallback = std::function<void(const Error&)>;

/// The interface the daemon sees. Implementations: ModbusRobot (drivers/modbus).
class Robot {
 public:
  virtual ~Robot() = default;

  /// Starts the driver's thread, which connects (and reconnects with backoff). Returns at once.
  virtual void start() = 0;
  /// Stops the thread; pending operations complete with kShutdown; a move in progress is
  /// stopped first. Bounded by the transaction in progress plus that stop command (each bounded
  /// by the driver's response timeout). Called by the destructor.
  virtual void shutdown() = 0;

  [[nodiscard]] virtual LinkStatus status() const = 0;
  /// The link's speed step (see SpeedResolution); a move slower than it is refused.
  [[nodiscard]] virtual SpeedResolution speed_resolution() const { return {}; }

  /// Reads the flange pose. Fails with kStale if the heartbeat has not changed for longer than
  /// the configured bound.
  virtual void async_read_pose(PoseCallback done) = 0;
  /// Moves the flange to request.base_T_flange. One move at a time (kBusy otherwise); refused
  /// with kOutOfLimits before anything is sent if outside the limits or slower than the link's
  /// speed resolution. A move that fails because the link dropped is stopped: the driver's first
  /// command once the link is back is a stop, before anything else is sent.
  virtual void async_move(const MoveRequest& request, MoveCallback done) = 0;
  /// Stops the current motion. A move in progress completes with kAborted.
  virtual void async_stop(StopCallback done) = 0;
};

}  // namespace handeye::robot
