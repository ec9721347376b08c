#include "handeye/service/motion_gate.hpp"

namespace handeye::service {

namespace {

// The procedure's view of the robot: moves through the gate with the calibration's ticket.
class GatedRobot final : public robot::Robot {
 public:
  GatedRobot(MotionGate& gate, robot::Robot& robot, MotionGate::Ticket ticket) : gate_(gate), robot_(robot), ticket_(ticket) {}
  void start() override {}
  void shutdown() override {}
  [[nodiscard]] robot::LinkStatus status() const override { return robot_.status(); }
  void async_read_pose(robot::PoseCallback done) override { robot_.async_read_pose(std::move(done)); }
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override { gate_.move(ticket_, request, done); }
  void async_stop(robot::StopCallback done) override { robot_.async_stop(std::move(done)); }

 private:
  MotionGate& gate_;
  robot::Robot& robot_;
  MotionGate::Ticket ticket_;
};

}  // namespace

MotionGate::Ticket MotionGate::ticket() {
  std::lock_guard<std::mutex> lock(mutex_);
  return next_++;
}

bool MotionGate::valid(Ticket ticket) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return valid_locked(ticket);
}

void MotionGate::move(Ticket ticket, const robot::MoveRequest& request, const robot::MoveCallback& done) {
  std::string refused;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (valid_locked(ticket)) {
      robot_.async_move(request, done);  // queued on the driver before any later stop
      return;
    }
    const auto it = revoked_.find(ticket);
    refused = "not sent: the robot was stopped after this motion was requested (" + (it != revoked_.end() ? it->second : last_reason_) + ")";
  }
  done(robot::MoveResult{{robot::ErrorCode::kAborted, refused, 0}, std::chrono::milliseconds(0)});
}

void MotionGate::stop(const std::string& reason, const robot::StopCallback& done) {
  std::lock_guard<std::mutex> lock(mutex_);
  valid_from_ = next_;
  revoked_.clear();
  last_reason_ = reason;
  robot_.async_stop(done);
}

void MotionGate::stop_one(Ticket ticket, const std::string& reason, const robot::StopCallback& done) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (ticket >= valid_from_) revoked_[ticket] = reason;
  robot_.async_stop(done);
}

std::unique_ptr<robot::Robot> MotionGate::gated(Ticket ticket) { return std::make_unique<GatedRobot>(*this, robot_, ticket); }

}  // namespace handeye::service
