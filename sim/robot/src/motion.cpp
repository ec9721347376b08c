#include "motion.hpp"

#include <cmath>

#include "handeye/core/rotation.hpp"

namespace handeye::sim {
namespace {
Eigen::Matrix3d interp_rotation(const Eigen::Matrix3d& R0, const Eigen::Matrix3d& R1, double s) {
  const Eigen::Vector3d w = core::matrix_to_rotation_vector(R0.transpose() * R1);
  return R0 * core::rotation_vector_to_matrix(s * w);
}
}  // namespace

Trapezoid::Trapezoid(double dist, double vmax, double amax) : d(dist), v(vmax), a(amax) {
  if (d <= 0) return;
  if (d < v * v / a) {  // triangular: never reaches vmax
    ta = std::sqrt(d / a);
    v = a * ta;
    tc = 0;
  } else {
    ta = v / a;
    tc = (d - v * v / a) / v;
  }
  total = 2 * ta + tc;
}

double Trapezoid::at(double t) const {
  if (d <= 0 || t >= total) return d;
  if (t <= 0) return 0;
  if (t < ta) return 0.5 * a * t * t;
  const double da = 0.5 * a * ta * ta;
  if (t < ta + tc) return da + v * (t - ta);
  const double td = total - t;
  return d - 0.5 * a * td * td;
}

void Motion::start(const core::Pose& to, double speed_m_s, double speed_factor, Clock::time_point now) {
  Move m;
  m.from = commanded_;
  m.to = to;
  const double dist = (to.translation() - m.from.translation()).norm();
  const double angle = core::rotation_angle_between(m.from.linear(), to.linear());
  const Trapezoid lin(dist, speed_m_s * speed_factor, lim_.max_accel_m_s2);
  const Trapezoid rot(angle, lim_.max_angular_speed_rad_s * speed_factor, lim_.max_angular_accel_rad_s2);
  m.profile = lin.total >= rot.total ? lin : rot;
  m.path = lin.total >= rot.total ? dist : angle;
  m.started = now;
  move_ = m;
}

void Motion::abort() {
  move_.reset();
  commanded_ = truth_;
}

double Motion::progress(Clock::time_point now) const {
  if (!move_) return 0.0;
  const double t = std::chrono::duration<double>(now - move_->started).count();
  return move_->path > 0 ? move_->profile.at(t) / move_->path : 1.0;
}

bool Motion::step(Clock::time_point now, double dt) {
  if (move_) {
    const double s = progress(now);
    commanded_ = core::make_pose(interp_rotation(move_->from.linear(), move_->to.linear(), s),
                                 move_->from.translation() + s * (move_->to.translation() - move_->from.translation()));
  }
  const double k = lim_.servo_lag_s > 0 ? 1.0 - std::exp(-dt / lim_.servo_lag_s) : 1.0;
  truth_ = core::make_pose(interp_rotation(truth_.linear(), commanded_.linear(), k),
                           truth_.translation() + k * (commanded_.translation() - truth_.translation()));
  if (!move_) return false;
  const double t = std::chrono::duration<double>(now - move_->started).count();
  const bool in_window = (truth_.translation() - move_->to.translation()).norm() <= lim_.in_position_m &&
                         core::rotation_angle_between(truth_.linear(), move_->to.linear()) <= lim_.in_position_rad;
  if (t >= move_->profile.total && in_window) {
    if (!move_->in_window_since) move_->in_window_since = now;
    if (now - *move_->in_window_since >= lim_.settle) {
      ++completed_moves_;
      completed_motion_s_ += std::chrono::duration<double>(now - move_->started).count();
      move_.reset();
      return true;
    }
  } else {
    move_->in_window_since.reset();
  }
  return false;
}

}  // namespace handeye::sim
