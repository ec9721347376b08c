#include "handeye/robot/blocking.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace handeye::robot {

namespace {

using std::chrono::milliseconds;

enum class WaitEnd { kReady, kTimedOut, kAborted };

// Waits for f until the deadline, looking at the abort flag (if any) every poll period.
template <typename T>
WaitEnd wait_until(std::future<T>& f, Clock::time_point deadline, const std::atomic<bool>* abort, milliseconds poll) {
  const milliseconds step = std::max(poll, milliseconds(1));
  for (;;) {
    const auto now = Clock::now();
    if (now >= deadline) return f.wait_for(milliseconds(0)) == std::future_status::ready ? WaitEnd::kReady : WaitEnd::kTimedOut;
    if (f.wait_for(std::min<Clock::duration>(step, deadline - now)) == std::future_status::ready) return WaitEnd::kReady;
    if (abort != nullptr && abort->load()) return WaitEnd::kAborted;
  }
}

std::string ms(milliseconds d) { return std::to_string(d.count()) + " ms"; }

}  // namespace

milliseconds WaitRule::read_bound() const { return std::max(read_factor, 1) * response_timeout; }

milliseconds WaitRule::move_bound(const core::Pose& from, const core::Pose& to, double speed_m_s) const {
  const double distance_m = core::translation_error_m(from, to);
  const double angle_rad = core::rotation_error_deg(from, to) * M_PI / 180.0;
  double travel_s = 0.0;
  if (distance_m > 0) travel_s = speed_m_s > 0 ? distance_m / speed_m_s : INFINITY;
  if (angle_rad > 0) travel_s = std::max(travel_s, angular_speed_rad_s > 0 ? angle_rad / angular_speed_rad_s : INFINITY);
  const double bound_ms = travel_s * 1e3 + static_cast<double>((settle + margin).count());
  if (!(bound_ms < static_cast<double>(max_move.count()))) return max_move;
  return milliseconds(static_cast<milliseconds::rep>(std::ceil(bound_ms - 1e-6)));  // 200.00000000000003 ms is 200
}

MoveRequest WaitRule::request(const core::Pose& from, const core::Pose& to, double speed_m_s) const {
  MoveRequest r;
  r.base_T_flange = to;
  r.speed_m_s = speed_m_s;
  r.timeout = move_bound(from, to, speed_m_s);
  return r;
}

BlockingRobot::BlockingRobot(Robot& robot, WaitRule rule, const std::atomic<bool>* abort)
    : robot_(robot), rule_(rule), abort_(abort) {}

PoseResult BlockingRobot::read_pose() {
  auto state = std::make_shared<std::promise<PoseResult>>();  // outlives a wait that gave up
  auto f = state->get_future();
  robot_.async_read_pose([state](const PoseResult& r) { state->set_value(r); });
  const milliseconds bound = rule_.read_bound();
  switch (wait_until(f, Clock::now() + bound, abort_, rule_.poll_period)) {
    case WaitEnd::kReady: return f.get();
    case WaitEnd::kAborted: return {std::nullopt, {ErrorCode::kAborted, "aborted while reading the flange pose", 0}};
    case WaitEnd::kTimedOut: break;
  }
  return {std::nullopt,
          {ErrorCode::kTimeout,
           "no flange pose within " + ms(bound) + " (" + std::to_string(rule_.read_factor) + " x the link's response timeout of " +
               ms(rule_.response_timeout) + ")",
           0}};
}

Error BlockingRobot::stop() {
  auto state = std::make_shared<std::promise<Error>>();  // outlives a wait that gave up
  auto f = state->get_future();
  robot_.async_stop([state](const Error& e) { state->set_value(e); });
  const milliseconds bound = rule_.read_bound();
  if (wait_until(f, Clock::now() + bound, nullptr, rule_.poll_period) == WaitEnd::kReady) return f.get();
  return {ErrorCode::kTimeout, "stop not confirmed within " + ms(bound) + " (" + std::to_string(rule_.read_factor) +
                                   " x the link's response timeout of " + ms(rule_.response_timeout) + ")",
          0};
}

BlockingRobot::Pending BlockingRobot::start_move(const MoveRequest& request) {
  Pending p;
  p.state_ = std::make_shared<std::promise<MoveResult>>();  // outlives a wait that gave up
  p.done_ = p.state_->get_future();
  p.commanded_ = Clock::now();
  p.timeout_ = request.timeout;
  robot_.async_move(request, [state = p.state_](const MoveResult& r) { state->set_value(r); });
  return p;
}

MoveResult BlockingRobot::finish(Pending& pending) {
  Pending p = std::move(pending);
  pending = Pending{};
  if (!p.state_) return {{ErrorCode::kBusy, "no move was commanded", 0}, milliseconds(0)};
  const milliseconds bound = p.timeout_ + rule_.read_bound();
  const WaitEnd end = wait_until(p.done_, p.commanded_ + bound, abort_, rule_.poll_period);
  if (end == WaitEnd::kReady) return p.done_.get();
  const Error stopped = stop();
  const std::string robot_state = stopped.ok() ? "robot stopped" : "stop sent, " + stopped.message;
  const auto waited = std::chrono::duration_cast<milliseconds>(Clock::now() - p.commanded_);
  if (end == WaitEnd::kAborted) return {{ErrorCode::kAborted, "aborted during a move (" + robot_state + ")", 0}, waited};
  return {{ErrorCode::kTimeout,
           "move not completed within " + ms(bound) + " (its bound of " + ms(p.timeout_) + " from distance, speed, settle and margin, + " +
               ms(rule_.read_bound()) + " for the driver to report; " + robot_state + ")",
           0},
          waited};
}

MoveResult BlockingRobot::move(const MoveRequest& request) {
  Pending p = start_move(request);
  return finish(p);
}

}  // namespace handeye::robot
