#include "handeye/sim/sim_robot.hpp"

#include <arpa/inet.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <spdlog/spdlog.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <mutex>
#include <optional>
#include <random>
#include <stdexcept>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "motion.hpp"

namespace handeye::sim {

using Clock = std::chrono::steady_clock;
using modbus::RegisterSpec;
using modbus::StatusKind;
using modbus::Table;

struct SimRobot::Impl {
  struct PendingFault {
    enum class Kind { kFault, kEstop } kind;
    int code;
    double at_fraction;
  };

  static MotionLimitsSim limits_of(const SimRobotConfig& c) {
    MotionLimitsSim l;
    l.max_accel_m_s2 = c.max_accel_m_s2;
    l.max_angular_speed_rad_s = c.max_angular_speed_rad_s;
    l.max_angular_accel_rad_s2 = c.max_angular_accel_rad_s2;
    l.servo_lag_s = c.servo_lag_s;
    l.in_position_m = c.in_position_m;
    l.in_position_rad = c.in_position_rad;
    l.settle = c.settle;
    return l;
  }

  explicit Impl(SimRobotConfig c)
      : cfg(std::move(c)), rng(cfg.seed), motion(limits_of(cfg), cfg.initial_base_T_flange), arm_error(cfg.arm_error) {
    for (const RegisterSpec* r : cfg.map.all_registers()) {
      auto& n = r->table == Table::kHolding ? n_holding : n_input;
      n = std::max(n, r->address + r->width());
    }
    robot_owned = cfg.map.pose;
    robot_owned.push_back(cfg.map.status);
    for (const auto* o : {&cfg.map.reason, &cfg.map.ack, &cfg.map.fault_flags, &cfg.map.heartbeat}) {
      if (o->has_value()) robot_owned.push_back(**o);
    }
  }
  ~Impl() { stop(); }

  int start() {
    std::lock_guard lk(mu);
    if (thread.joinable()) return bound_port;
    ctx = modbus_new_tcp("127.0.0.1", cfg.port);
    if (ctx == nullptr) throw std::runtime_error(std::string("sim robot: modbus_new_tcp: ") + modbus_strerror(errno));
    modbus_set_indication_timeout(ctx, 0, 200000);
    mapping = modbus_mapping_new(0, 0, n_holding, n_input);
    listen_fd = modbus_tcp_listen(ctx, 8);
    if (listen_fd < 0 || mapping == nullptr) {
      const std::string why = modbus_strerror(errno);
      cleanup();
      throw std::runtime_error("sim robot: cannot listen on 127.0.0.1:" + std::to_string(cfg.port) + ": " + why);
    }
    sockaddr_in addr{};
    socklen_t len = sizeof addr;
    getsockname(listen_fd, reinterpret_cast<sockaddr*>(&addr), &len);
    bound_port = ntohs(addr.sin_port);
    const auto idle = cfg.map.code_of(StatusKind::kIdle);
    status_code = idle ? *idle : cfg.map.code_of(StatusKind::kDone).value_or(0);
    publish(Clock::now());
    stop_flag = false;
    running_flag = true;
    started_at = Clock::now();
    thread = std::thread([this] { serve(); });
    spdlog::info("sim robot [{}]: serving on 127.0.0.1:{}", cfg.map.name, bound_port);
    return bound_port;
  }

  void stop() {
    stop_flag = true;
    if (thread.joinable()) thread.join();
    std::lock_guard lk(mu);
    cleanup();
  }

  void cleanup() {
    for (int fd : clients) close(fd);
    clients.clear();
    if (listen_fd >= 0) close(listen_fd);
    listen_fd = -1;
    if (mapping != nullptr) modbus_mapping_free(mapping);
    mapping = nullptr;
    if (ctx != nullptr) modbus_free(ctx);
    ctx = nullptr;
  }

  // ---- register helpers (mu held) ----
  std::uint16_t* table_ptr(Table t) {
    return t == Table::kHolding ? mapping->tab_registers : mapping->tab_input_registers;
  }
  void put(const RegisterSpec& r, double v) {
    try {
      modbus::encode(r, v, std::span<std::uint16_t>(table_ptr(r.table) + r.address, static_cast<std::size_t>(r.width())));
    } catch (const modbus::RegisterError& e) {
      spdlog::warn("sim robot: {}", e.what());
    }
  }
  double get(const RegisterSpec& r) {
    return modbus::decode(r, std::span<const std::uint16_t>(table_ptr(r.table) + r.address, static_cast<std::size_t>(r.width())));
  }

  core::Pose reported_pose() {
    Eigen::Vector3d dt = cfg.bias_translation_m;
    Eigen::Vector3d dr = cfg.bias_rotation_rad;
    std::normal_distribution<double> n01(0.0, 1.0);
    for (int i = 0; i < 3; ++i) {
      if (cfg.noise_translation_m > 0) dt[i] += cfg.noise_translation_m * n01(rng);
      if (cfg.noise_rotation_rad > 0) dr[i] += cfg.noise_rotation_rad * n01(rng);
    }
    const core::Pose believed = arm_error.believed(motion.truth());
    core::Pose p = core::make_pose(core::rotation_vector_to_matrix(dr) * believed.linear(), believed.translation() + dt);
    return cfg.map.reports_tcp ? core::Pose(p * cfg.flange_T_tcp) : p;
  }

  void publish(Clock::time_point now) {
    const auto v = modbus::pose_to_values(reported_pose(), cfg.map.pose_rotation);
    for (std::size_t i = 0; i < v.size(); ++i) put(cfg.map.pose[i], v[i]);
    put(cfg.map.status, status_code);
    if (cfg.map.reason) put(*cfg.map.reason, reason_code);
    if (cfg.map.fault_flags) put(*cfg.map.fault_flags, static_cast<double>(fault_flags));
    if (cfg.map.ack) put(*cfg.map.ack, ack);
    if (cfg.map.heartbeat && !heartbeat_frozen && now - last_beat >= cfg.heartbeat_period) {
      last_beat = now;
      const double modulo = cfg.map.heartbeat->width() == 1 ? 65536.0 : 4294967296.0;
      heartbeat = std::fmod(heartbeat + 1.0, modulo);
    }
    if (cfg.map.heartbeat) put(*cfg.map.heartbeat, heartbeat);
  }

  void set_status(StatusKind k) {
    if (auto c = cfg.map.code_of(k)) status_code = *c;
  }

  // ---- commands (mu held) ----
  void on_command(Clock::time_point now) {
    const int cmd = static_cast<int>(get(cfg.map.command));
    CommandRecord rec;
    rec.raw_command = cmd;
    rec.when = now;
    if (cmd == cfg.map.move_code) {
      rec.kind = CommandRecord::Kind::kMove;
      std::vector<double> v;
      for (const auto& r : cfg.map.target) v.push_back(get(r));
      core::Pose wire = core::Pose::Identity();
      try {
        wire = modbus::values_to_pose(v, cfg.map.target_rotation);
      } catch (const std::exception& e) {
        spdlog::warn("sim robot: bad target: {}", e.what());
        refuse(1);
        commands.push_back(rec);
        return;
      }
      rec.base_T_flange = cfg.map.reports_tcp ? core::Pose(wire * cfg.flange_T_tcp.inverse()) : wire;
      rec.speed_m_s = cfg.map.speed ? get(*cfg.map.speed) : cfg.default_speed_m_s;
      commands.push_back(rec);
      if (in_fault) return;  // a faulted controller ignores motion commands
      if (refuse_code) {
        refuse(*refuse_code);
        refuse_code.reset();
        return;
      }
      if (!(rec.speed_m_s > 0)) {
        refuse(1);
        return;
      }
      start_move(rec.base_T_flange, rec.speed_m_s, now);
    } else if (cmd == cfg.map.stop_code) {
      rec.kind = CommandRecord::Kind::kStop;
      commands.push_back(rec);
      if (motion.moving()) {
        motion.abort();
        set_status(StatusKind::kAborted);
        reason_code = 0;
      }
    } else {
      commands.push_back(rec);
      refuse(0);
    }
  }

  void refuse(int code) {
    if (cfg.map.code_of(StatusKind::kRefused)) {
      set_status(StatusKind::kRefused);
    } else {
      set_status(StatusKind::kAborted);
    }
    reason_code = code;
  }

  void start_move(const core::Pose& to, double speed, Clock::time_point now) {
    motion.start(to, speed, speed_factor, now);
    arm_error.on_move();
    set_status(StatusKind::kMoving);
    reason_code = 0;
  }

  void apply_fault(const PendingFault& f) {
    motion.abort();
    in_fault = true;
    const bool estop = f.kind == PendingFault::Kind::kEstop;
    const auto code = cfg.map.code_of(estop ? StatusKind::kEmergencyStop : StatusKind::kFault);
    if (code) {
      status_code = *code;
      reason_code = f.code;
    } else if (cfg.map.fault_flags) {
      int bit = f.code;
      if (estop && !cfg.map.estop_bits.empty()) bit = cfg.map.estop_bits.front();
      fault_flags |= (1u << (bit & 31));
      set_status(StatusKind::kAborted);
    } else {
      heartbeat_frozen = true;  // the controller program halted (UR protective/e-stop)
    }
  }

  void step(Clock::time_point now, double dt) {
    if (motion.moving() && pending_fault && motion.progress(now) >= pending_fault->at_fraction) {
      apply_fault(*pending_fault);
      pending_fault.reset();
    }
    if (motion.step(now, dt)) set_status(StatusKind::kDone);
  }

  // ---- the server thread ----
  void serve() {
    std::vector<std::uint8_t> query(MODBUS_TCP_MAX_ADU_LENGTH);
    auto last = Clock::now();
    while (!stop_flag) {
      const auto now = Clock::now();
      if (now - started_at > cfg.max_lifetime) {
        spdlog::warn("sim robot [{}]: max lifetime reached, stopping", cfg.map.name);
        break;
      }
      tick(now, std::chrono::duration<double>(now - last).count());
      last = now;
      fd_set rd;
      const int n = wait_readable(rd);
      if (n < 0) {
        if (errno == EINTR) continue;
        spdlog::error("sim robot: select: {}", std::strerror(errno));
        break;
      }
      if (n == 0) continue;
      if (FD_ISSET(listen_fd, &rd)) accept_client();
      serve_clients(rd, query);
    }
    std::lock_guard lk(mu);
    for (int fd : clients) close(fd);
    clients.clear();
    running_flag = false;
  }

  // One step of the controller: a requested link drop, the motion, the register image.
  void tick(Clock::time_point now, double dt_s) {
    std::lock_guard lk(mu);
    if (drop_requested) {
      for (int fd : clients) close(fd);
      clients.clear();
      drop_requested = false;
    }
    step(now, dt_s);
    publish(now);
  }

  // select() over the listening socket and the clients for one tick; its result.
  int wait_readable(fd_set& rd) {
    FD_ZERO(&rd);
    FD_SET(listen_fd, &rd);
    int maxfd = listen_fd;
    for (int fd : clients) {
      FD_SET(fd, &rd);
      maxfd = std::max(maxfd, fd);
    }
    timeval tv{0, static_cast<suseconds_t>(std::chrono::duration_cast<std::chrono::microseconds>(cfg.tick).count())};
    return select(maxfd + 1, &rd, nullptr, nullptr, &tv);
  }

  // A new connection, refused (closed at once) while the link is down.
  void accept_client() {
    const int fd = accept(listen_fd, nullptr, nullptr);
    if (fd < 0) return;
    std::lock_guard lk(mu);
    ++accepted;
    if (Clock::now() < link_down_until) {
      close(fd);
    } else {
      clients.push_back(fd);
    }
  }

  // Answers each readable client's request; closes the ones that went away.
  void serve_clients(const fd_set& rd, std::vector<std::uint8_t>& query) {
    std::vector<int> gone;
    for (int fd : std::vector<int>(clients)) {
      if (!FD_ISSET(fd, &rd)) continue;
      modbus_set_socket(ctx, fd);
      const int rc = modbus_receive(ctx, query.data());
      if (rc <= 0) {
        if (rc < 0) gone.push_back(fd);
        continue;
      }
      std::lock_guard lk(mu);
      ++served;
      if (const auto range = write_range(query.data(), rc); range && writes_robot_register(*range)) {
        // Registers the controller owns (pose, status, heartbeat ...) are read-only, as on UR.
        modbus_reply_exception(ctx, query.data(), MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS);
        continue;
      }
      modbus_reply(ctx, query.data(), rc, mapping);
      inspect_write(query.data(), rc, Clock::now());
    }
    if (gone.empty()) return;
    std::lock_guard lk(mu);
    for (int fd : gone) {
      close(fd);
      clients.erase(std::remove(clients.begin(), clients.end(), fd), clients.end());
    }
  }

  // The holding-register range [first, first + count) a write request covers, if it is one.
  std::optional<std::pair<int, int>> write_range(const std::uint8_t* q, int len) const {
    const int hl = modbus_get_header_length(ctx);
    if (len < hl + 5) return std::nullopt;
    const int fc = q[hl];
    if (fc == 0x06) return std::make_pair(q[hl + 1] << 8 | q[hl + 2], 1);
    if (fc == 0x10) return std::make_pair(q[hl + 1] << 8 | q[hl + 2], q[hl + 3] << 8 | q[hl + 4]);
    if (fc == 0x17 && len >= hl + 9) return std::make_pair(q[hl + 5] << 8 | q[hl + 6], q[hl + 7] << 8 | q[hl + 8]);
    return std::nullopt;
  }

  bool writes_robot_register(const std::pair<int, int>& range) const {
    for (const RegisterSpec& r : robot_owned) {
      if (r.table == Table::kHolding && r.address < range.first + range.second &&
          range.first < r.address + r.width()) {
        return true;
      }
    }
    return false;
  }

  // After a reply: if the request wrote the trigger register, act on the command.
  void inspect_write(const std::uint8_t* q, int len, Clock::time_point now) {
    const auto range = write_range(q, len);
    if (!range) return;
    const auto [addr, count] = *range;
    const RegisterSpec& trigger = cfg.map.request ? *cfg.map.request : cfg.map.command;
    if (trigger.table != Table::kHolding) return;
    if (trigger.address < addr || trigger.address >= addr + count) return;
    if (trigger.address + trigger.width() > n_holding) return;
    on_command(now);
    if (cfg.map.request) ack = get(*cfg.map.request);
    publish(now);
  }

  SimRobotConfig cfg;
  std::mt19937_64 rng;
  int n_holding = 1, n_input = 1;
  std::vector<RegisterSpec> robot_owned;

  mutable std::mutex mu;
  std::thread thread;
  std::atomic<bool> stop_flag{false};
  std::atomic<bool> running_flag{false};
  modbus_t* ctx = nullptr;
  modbus_mapping_t* mapping = nullptr;
  int listen_fd = -1;
  int bound_port = 0;
  std::vector<int> clients;
  Clock::time_point started_at;

  Motion motion;
  ArmError arm_error;
  std::vector<CommandRecord> commands;
  std::uint64_t served = 0;
  std::uint64_t accepted = 0;
  int status_code = 0;
  int reason_code = 0;
  std::uint32_t fault_flags = 0;
  double ack = 0, heartbeat = 0;
  Clock::time_point last_beat{};
  bool heartbeat_frozen = false;
  bool in_fault = false;
  bool drop_requested = false;
  Clock::time_point link_down_until{};
  std::optional<PendingFault> pending_fault;
  std::optional<int> refuse_code;
  double speed_factor = 1.0;
};

SimRobot::SimRobot(SimRobotConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}
SimRobot::~SimRobot() = default;

int SimRobot::start() { return impl_->start(); }
void SimRobot::stop() { impl_->stop(); }
int SimRobot::port() const {
  std::lock_guard lk(impl_->mu);
  return impl_->bound_port;
}
bool SimRobot::running() const { return impl_->running_flag; }

core::Pose SimRobot::true_base_T_flange() const {
  std::lock_guard lk(impl_->mu);
  return impl_->motion.truth();
}
std::optional<core::Pose> SimRobot::resting_base_T_flange() const {
  std::lock_guard lk(impl_->mu);
  if (impl_->motion.moving()) return std::nullopt;
  return impl_->motion.commanded();
}
MotionTotals SimRobot::completed_motion() const {
  std::lock_guard lk(impl_->mu);
  return {impl_->motion.completed_moves(), impl_->motion.completed_motion_s()};
}
bool SimRobot::moving() const {
  std::lock_guard lk(impl_->mu);
  return impl_->motion.moving();
}
std::vector<CommandRecord> SimRobot::commands() const {
  std::lock_guard lk(impl_->mu);
  return impl_->commands;
}
std::uint64_t SimRobot::requests_served() const {
  std::lock_guard lk(impl_->mu);
  return impl_->served;
}

std::uint64_t SimRobot::connections_accepted() const {
  std::lock_guard lk(impl_->mu);
  return impl_->accepted;
}

void SimRobot::drop_link(std::chrono::milliseconds duration) {
  std::lock_guard lk(impl_->mu);
  impl_->drop_requested = true;
  impl_->link_down_until = Clock::now() + duration;
}
void SimRobot::freeze_heartbeat(bool frozen) {
  std::lock_guard lk(impl_->mu);
  impl_->heartbeat_frozen = frozen;
}
void SimRobot::fault_during_next_move(int reason_code, double at_fraction) {
  std::lock_guard lk(impl_->mu);
  impl_->pending_fault = Impl::PendingFault{Impl::PendingFault::Kind::kFault, reason_code, at_fraction};
}
void SimRobot::estop_during_next_move(int reason_code, double at_fraction) {
  std::lock_guard lk(impl_->mu);
  impl_->pending_fault = Impl::PendingFault{Impl::PendingFault::Kind::kEstop, reason_code, at_fraction};
}
void SimRobot::refuse_next_move(int reason_code) {
  std::lock_guard lk(impl_->mu);
  impl_->refuse_code = reason_code;
}
void SimRobot::set_speed_factor(double factor) {
  std::lock_guard lk(impl_->mu);
  impl_->speed_factor = std::clamp(factor, 1e-3, 10.0);
}
void SimRobot::clear_fault() {
  std::lock_guard lk(impl_->mu);
  impl_->in_fault = false;
  impl_->fault_flags = 0;
  impl_->reason_code = 0;
  impl_->heartbeat_frozen = false;
  impl_->set_status(impl_->cfg.map.code_of(StatusKind::kIdle) ? StatusKind::kIdle : StatusKind::kDone);
}

}  // namespace handeye::sim
