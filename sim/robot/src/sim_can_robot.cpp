#include "handeye/sim/sim_can_robot.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <thread>

#include "handeye/can/can_bus.hpp"
#include "handeye/core/rotation.hpp"
#include "motion.hpp"

namespace handeye::sim {

using Clock = std::chrono::steady_clock;

struct SimCanRobot::Impl {
  static MotionLimitsSim limits_of(const SimCanConfig& c) {
    MotionLimitsSim l;
    l.max_accel_m_s2 = c.max_accel_m_s2;
    l.max_angular_speed_rad_s = c.max_angular_speed_rad_s;
    l.in_position_m = c.in_position_m;
    l.in_position_rad = c.in_position_rad;
    l.settle = c.settle;
    return l;
  }

  Impl(SimCanConfig c, int f)
      : cfg(std::move(c)), fd(f), rng(cfg.seed), motion(limits_of(cfg), cfg.initial_base_T_flange), arm_error(cfg.arm_error) {}
  ~Impl() {
    stop();
    if (fd >= 0) ::close(fd);
  }

  void start() {
    if (thread.joinable()) return;
    stop_flag = false;
    thread = std::thread([this] { run(); });
  }
  void stop() {
    stop_flag = true;
    if (thread.joinable()) thread.join();
  }

  void send(const can::CanFrame& f) {
    unsigned char wire[16];
    can::to_wire(f, wire);
    (void)::send(fd, wire, sizeof wire, MSG_DONTWAIT | MSG_NOSIGNAL);  // a full queue drops it, like a bus
  }

  // mu held
  core::Pose reported() {
    std::normal_distribution<double> n01(0.0, 1.0);
    Eigen::Vector3d dt = Eigen::Vector3d::Zero(), dr = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i) {
      if (cfg.noise_translation_m > 0) dt[i] = cfg.noise_translation_m * n01(rng);
      if (cfg.noise_rotation_rad > 0) dr[i] = cfg.noise_rotation_rad * n01(rng);
    }
    const core::Pose t = arm_error.believed(motion.truth());
    return core::make_pose(core::rotation_vector_to_matrix(dr) * t.linear(), t.translation() + dt);
  }

  void on_command(const can::CanFrame& f, Clock::time_point now) {
    const auto& p = cfg.preset;
    if (f.error || f.dlc != 8) return;
    if (f.id == p.motion_mode_id) {
      speed_percent = f.data[2];
    } else if (f.id == p.target_xy_id) {
      xy = f;
    } else if (f.id == p.target_zrx_id) {
      zrx = f;
    } else if (f.id == p.target_ryrz_id) {
      CommandRecord rec;
      rec.kind = CommandRecord::Kind::kMove;
      rec.raw_command = static_cast<int>(f.id);
      rec.when = now;
      rec.speed_m_s = speed_percent / 100.0 * p.full_speed_m_s;
      if (!xy || !zrx) {
        commands.push_back(rec);
        return;
      }
      rec.base_T_flange = can::decode_pose(*xy, *zrx, f, p.target_xy_id, p.target_zrx_id, p.target_ryrz_id, p);
      xy.reset();
      zrx.reset();
      commands.push_back(rec);
      if (status.arm_status != 0x00 || rec.speed_m_s <= 0) return;  // faulted or stopped: ignore
      motion.start(rec.base_T_flange, rec.speed_m_s, speed_factor, now);
      arm_error.on_move();
    } else if (f.id == p.estop_id) {
      CommandRecord rec;
      rec.kind = f.data[0] == 0x01 ? CommandRecord::Kind::kStop : CommandRecord::Kind::kUnknown;
      rec.raw_command = f.data[0];
      rec.when = now;
      commands.push_back(rec);
      if (f.data[0] == 0x01) {
        motion.abort();
        status.arm_status = 0x01;
      } else if (f.data[0] == 0x02 && status.arm_status == 0x01) {
        status.arm_status = 0x00;
      }
    }
  }

  void run() {
    const auto began = Clock::now();
    auto next_cycle = began;
    while (!stop_flag && Clock::now() - began < cfg.max_lifetime) {
      const auto now = Clock::now();
      const int wait_ms = static_cast<int>(std::max<long long>(
          0, std::chrono::duration_cast<std::chrono::milliseconds>(next_cycle - now).count()));
      pollfd pfd{fd, POLLIN, 0};
      const int n = ::poll(&pfd, 1, std::min(wait_ms, 5));
      if (n > 0 && (pfd.revents & POLLIN) != 0) {
        unsigned char wire[16];
        const ssize_t r = ::recv(fd, wire, sizeof wire, MSG_DONTWAIT);
        if (r == 0) break;  // the driver's end closed
        if (r == static_cast<ssize_t>(sizeof wire)) {
          std::lock_guard lk(mu);
          if (Clock::now() >= cut_until) on_command(can::from_wire(wire), Clock::now());  // else lost on the cut cable
        }
      } else if (n > 0 && (pfd.revents & (POLLHUP | POLLERR)) != 0) {
        break;
      }
      if (Clock::now() < next_cycle) continue;
      next_cycle += cfg.cycle;
      cycle();
    }
  }

  void cycle() {
    std::vector<can::CanFrame> out;
    std::optional<std::pair<std::uint32_t, std::chrono::microseconds>> delay;
    {
      std::lock_guard lk(mu);
      const auto now = Clock::now();
      const double dt = std::chrono::duration<double>(now - last).count();
      last = now;
      if (motion.moving() && pending_fault && motion.progress(now) >= pending_fault->second) {
        motion.abort();
        status.arm_status = pending_fault->first;
        pending_fault.reset();
      }
      motion.step(now, dt);
      status.motion_status = motion.moving() ? 0x01 : 0x00;
      if (pending_error) {
        can::CanFrame e;
        e.error = true;
        e.id = *pending_error;
        e.dlc = 8;
        out.push_back(e);
        pending_error.reset();
      }
      if (!feedback_stopped && now >= cut_until) {
        out.push_back(can::encode_status(status, cfg.preset));
        const auto frames = can::encode_pose(reported(), cfg.preset.pose_xy_id, cfg.preset.pose_zrx_id,
                                             cfg.preset.pose_ryrz_id, cfg.preset);
        out.insert(out.end(), frames.begin(), frames.end());
        ++cycles;
      }
      std::vector<can::CanFrame> kept;
      for (const auto& f : out) {
        auto it = drops.find(f.id);
        if (!f.error && it != drops.end() && it->second > 0) {
          --it->second;
          continue;
        }
        kept.push_back(f);
      }
      out.swap(kept);
      delay = delayed;
      delayed.reset();
    }
    for (const auto& f : out) {
      if (delay && !f.error && f.id == delay->first) std::this_thread::sleep_for(delay->second);
      send(f);
    }
  }

  SimCanConfig cfg;
  int fd;
  std::mt19937_64 rng;
  mutable std::mutex mu;
  Motion motion;
  ArmError arm_error;
  std::thread thread;
  std::atomic<bool> stop_flag{false};
  Clock::time_point last = Clock::now();
  can::PiperStatus status;
  std::optional<can::CanFrame> xy, zrx;
  int speed_percent = 0;
  double speed_factor = 1.0;
  std::vector<CommandRecord> commands;
  std::uint64_t cycles = 0;
  std::map<std::uint32_t, int> drops;
  std::optional<std::pair<std::uint32_t, std::chrono::microseconds>> delayed;
  bool feedback_stopped = false;
  Clock::time_point cut_until{};
  std::optional<std::uint32_t> pending_error;
  std::optional<std::pair<std::uint8_t, double>> pending_fault;
};

SimCanRobot::SimCanRobot(SimCanConfig config, int fd) : impl_(std::make_unique<Impl>(std::move(config), fd)) {}
SimCanRobot::~SimCanRobot() = default;
void SimCanRobot::start() { impl_->start(); }
void SimCanRobot::stop() { impl_->stop(); }
core::Pose SimCanRobot::true_base_T_flange() const {
  std::lock_guard lk(impl_->mu);
  return impl_->motion.truth();
}
std::optional<core::Pose> SimCanRobot::resting_base_T_flange() const {
  std::lock_guard lk(impl_->mu);
  if (impl_->motion.moving()) return std::nullopt;
  return impl_->motion.commanded();
}
MotionTotals SimCanRobot::completed_motion() const {
  std::lock_guard lk(impl_->mu);
  return {impl_->motion.completed_moves(), impl_->motion.completed_motion_s()};
}
bool SimCanRobot::moving() const {
  std::lock_guard lk(impl_->mu);
  return impl_->motion.moving();
}
std::vector<CommandRecord> SimCanRobot::commands() const {
  std::lock_guard lk(impl_->mu);
  return impl_->commands;
}
std::uint64_t SimCanRobot::cycles_sent() const {
  std::lock_guard lk(impl_->mu);
  return impl_->cycles;
}
void SimCanRobot::drop_frames(std::uint32_t id, int count) {
  std::lock_guard lk(impl_->mu);
  impl_->drops[id] = count;
}
void SimCanRobot::delay_frame(std::uint32_t id, std::chrono::microseconds delay) {
  std::lock_guard lk(impl_->mu);
  impl_->delayed = std::make_pair(id, delay);
}
void SimCanRobot::stop_feedback(bool stopped) {
  std::lock_guard lk(impl_->mu);
  impl_->feedback_stopped = stopped;
}
void SimCanRobot::cut_link(std::chrono::milliseconds duration) {
  std::lock_guard lk(impl_->mu);
  impl_->cut_until = Clock::now() + duration;
}
void SimCanRobot::send_error_frame(std::uint32_t error_class) {
  std::lock_guard lk(impl_->mu);
  impl_->pending_error = error_class;
}
void SimCanRobot::fault_during_next_move(std::uint8_t arm_status, double at_fraction) {
  std::lock_guard lk(impl_->mu);
  impl_->pending_fault = std::make_pair(arm_status, at_fraction);
}
void SimCanRobot::set_speed_factor(double factor) {
  std::lock_guard lk(impl_->mu);
  impl_->speed_factor = std::clamp(factor, 1e-3, 10.0);
}
void SimCanRobot::clear_fault() {
  std::lock_guard lk(impl_->mu);
  impl_->status.arm_status = 0x00;
}

}  // namespace handeye::sim
