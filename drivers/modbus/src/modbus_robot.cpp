#include "handeye/modbus/modbus_robot.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include "handshake.hpp"
#include "register_image.hpp"
#include "transport.hpp"

namespace handeye::modbus {

using robot::Clock;
using robot::Error;
using robot::ErrorCode;
using robot::LinkState;
using std::chrono::milliseconds;

void validate(const ModbusRobotConfig& c) {
  auto bad = [](const std::string& field, const std::string& why) {
    throw std::invalid_argument("ModbusRobotConfig." + field + ": " + why);
  };
  if (c.host.empty()) bad("host", "must not be empty");
  if (c.port < 0 || c.port > 65535) bad("port", std::to_string(c.port) + " is not in [0, 65535]");
  if (c.unit_id < 0 || c.unit_id > 255) bad("unit_id", std::to_string(c.unit_id) + " is not in [0, 255]");
  if (c.response_timeout.count() <= 0) bad("response_timeout", "must be positive");
  if (c.poll_period.count() <= 0) bad("poll_period", "must be positive");
  if (c.status_period.count() <= 0) bad("status_period", "must be positive");
  if (c.backoff_initial.count() <= 0 || c.backoff_max < c.backoff_initial) {
    bad("backoff_initial/backoff_max", "need 0 < backoff_initial <= backoff_max");
  }
  if (c.max_consecutive_timeouts < 1) bad("max_consecutive_timeouts", "must be >= 1");
  if (c.max_queue < 1) bad("max_queue", "must be >= 1");
  for (int i = 0; i < 3; ++i) {
    if (!(c.limits.workspace_min_m[i] < c.limits.workspace_max_m[i])) {
      bad("limits.workspace", "min must be below max on every axis");
    }
  }
  if (!(c.limits.max_speed_m_s > 0.0)) bad("limits.max_speed_m_s", "must be positive");
  if (c.map.pose.empty() || c.map.target.empty()) bad("map", "has no pose/target registers (not loaded?)");
  auto writable = [&](const RegisterSpec& r) {
    if (r.table != Table::kHolding) bad("map", r.describe() + " is written by the driver: must be a holding register");
  };
  for (const auto& r : c.map.target) writable(r);
  writable(c.map.command);
  if (c.map.request) writable(*c.map.request);
  if (c.map.speed) writable(*c.map.speed);
  if (c.map.angular_speed) writable(*c.map.angular_speed);
  for (const auto& k : c.map.move_constants) writable(k.reg);
}

robot::SpeedResolution speed_resolution(const RegisterMap& map) {
  if (!map.speed || !(map.speed->quantum_si() > 0.0)) return {};
  return {map.speed->quantum_si(), map.speed->describe()};
}

// The facade: the caller's queue, the driver's thread and the delivery of results, composing the
// transport (transport.hpp), the register image (register_image.hpp) and the handshake
// (handshake.hpp).
struct ModbusRobot::Impl {
  enum class JobKind { kRead, kMove, kStop };
  struct Job {
    JobKind kind;
    robot::PoseCallback pose_cb;
    robot::MoveRequest request;
    robot::MoveCallback move_cb;
    robot::StopCallback stop_cb;
  };

  explicit Impl(ModbusRobotConfig c)
      : cfg((validate(c), std::move(c))),
        tool{cfg.map.reports_tcp, cfg.flange_T_tcp},
        transport(cfg, link, [this](const std::string& why) { handshake.on_link_lost(why); }),
        heartbeat(cfg.map),
        handshake(cfg, tool, transport, link, heartbeat, [this](std::function<void()> f) { deliver(std::move(f)); }),
        pose_plan(detail::plan_reads(detail::pose_registers(cfg.map))) {}

  ~Impl() { shutdown(); }

  // ---- caller side ----
  void start() {
    std::lock_guard lk(mu);
    if (thread.joinable()) return;
    stop_requested = false;
    thread = std::thread([this] { run(); });
  }

  void shutdown() {
    {
      std::lock_guard lk(mu);
      if (!thread.joinable()) return;
      stop_requested = true;
    }
    cv.notify_all();
    thread.join();
    std::deque<Job> left;
    {
      std::lock_guard lk(mu);
      left.swap(jobs);
    }
    link.set(LinkState::kDisconnected, "driver shut down", 0);
    for (auto& j : left) fail_job(j, {ErrorCode::kShutdown, "driver shut down", 0});
  }

  void enqueue(Job job) {
    bool accepted = false;
    {
      std::lock_guard lk(mu);
      if (thread.joinable() && !stop_requested && jobs.size() < cfg.max_queue) {
        jobs.push_back(std::move(job));
        accepted = true;
      }
    }
    if (accepted) {
      cv.notify_all();
      return;
    }
    const bool running = [&] {
      std::lock_guard lk(mu);
      return thread.joinable() && !stop_requested;
    }();
    fail_job(job, running ? Error{ErrorCode::kBusy,
                                  "request queue full (" + std::to_string(cfg.max_queue) + ")", 0}
                          : Error{ErrorCode::kShutdown, "driver not started", 0});
  }

  // ---- delivery ----
  void deliver(std::function<void()> f) {
    if (cfg.dispatcher) {
      cfg.dispatcher(std::move(f));
    } else {
      f();
    }
  }
  void fail_job(Job& j, const Error& e) {
    switch (j.kind) {
      case JobKind::kRead:
        if (j.pose_cb) deliver([cb = std::move(j.pose_cb), e] { cb(robot::PoseResult{std::nullopt, e}); });
        break;
      case JobKind::kMove:
        if (j.move_cb) deliver([cb = std::move(j.move_cb), e] { cb(robot::MoveResult{e, milliseconds{0}}); });
        break;
      case JobKind::kStop:
        if (j.stop_cb) deliver([cb = std::move(j.stop_cb), e] { cb(e); });
        break;
    }
  }

  // ---- the driver thread ----
  void run() {
    transport.connect_now();
    while (true) {
      std::deque<Job> batch;
      {
        std::unique_lock lk(mu);
        Clock::time_point wake = Clock::now() + milliseconds(500);
        wake = std::min(wake, transport.connected() ? handshake.next_poll() : transport.next_connect());
        cv.wait_until(lk, wake, [&] { return stop_requested || !jobs.empty(); });
        if (stop_requested) break;
        batch.swap(jobs);
      }
      if (!transport.connected() && Clock::now() >= transport.next_connect()) connect();
      if (transport.connected()) (void)handshake.deliver_owed_stop();  // a stop that failed on a link still up
      for (auto& j : batch) handle(j);
      handshake.poll_due();
    }
    handshake.shut_down();
    transport.disconnect("driver shut down", false);
  }

  void connect() {
    if (!transport.connect()) return;
    heartbeat.reset();
    handshake.on_connected();
  }

  void handle(Job& j) {
    if (!transport.connected()) {
      const std::string why = link.get().reason;
      if (j.kind == JobKind::kStop) handshake.owe_stop("a stop was asked for while the link was down");
      fail_job(j, {ErrorCode::kNotConnected,
                   "not connected: " + why + (j.kind == JobKind::kStop ? " (the stop is sent first when the link is back)" : ""), 0});
      return;
    }
    switch (j.kind) {
      case JobKind::kRead: read_pose(j); break;
      case JobKind::kMove: handshake.start_move(j.request, std::move(j.move_cb)); break;
      case JobKind::kStop: handshake.stop(std::move(j.stop_cb)); break;
    }
  }

  void read_pose(Job& j) {
    Error err;
    if (transport.read(pose_plan, err) != detail::Io::kOk) {
      fail_job(j, err);
      return;
    }
    const auto now = Clock::now();
    heartbeat.observe(transport.image(), now);
    if (auto stale = heartbeat.stale(now)) {
      fail_job(j, *stale);
      return;
    }
    robot::FlangeSample s;
    try {
      s.base_T_flange = detail::decode_pose(cfg.map, tool, transport.image());
    } catch (const std::exception& e) {
      fail_job(j, {ErrorCode::kProtocol, std::string("decoding the pose: ") + e.what(), 0});
      return;
    }
    s.stamp = now;
    s.sequence = ++sequence;
    heartbeat.fill(s, now);
    deliver([cb = std::move(j.pose_cb), s] { cb(robot::PoseResult{s, Error::none()}); });
  }

  ModbusRobotConfig cfg;
  robot::ToolOffset tool;
  detail::LinkBoard link;
  detail::Transport transport;
  detail::Heartbeat heartbeat;
  detail::Handshake handshake;
  std::vector<detail::Block> pose_plan;

  std::mutex mu;
  std::condition_variable cv;
  std::deque<Job> jobs;
  bool stop_requested = false;
  std::thread thread;

  std::uint64_t sequence = 0;  ///< pose readings delivered (driver thread)
};

ModbusRobot::ModbusRobot(ModbusRobotConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}
ModbusRobot::~ModbusRobot() { impl_->shutdown(); }
void ModbusRobot::start() { impl_->start(); }
void ModbusRobot::shutdown() { impl_->shutdown(); }
robot::LinkStatus ModbusRobot::status() const { return impl_->link.get(); }
robot::SpeedResolution ModbusRobot::speed_resolution() const { return modbus::speed_resolution(impl_->cfg.map); }

void ModbusRobot::async_read_pose(robot::PoseCallback done) {
  Impl::Job j{Impl::JobKind::kRead, std::move(done), {}, {}, {}};
  impl_->enqueue(std::move(j));
}

void ModbusRobot::async_move(const robot::MoveRequest& request, robot::MoveCallback done) {
  Impl::Job j{Impl::JobKind::kMove, {}, request, std::move(done), {}};
  Error e = robot::check_move(request, impl_->cfg.limits);
  if (e.ok()) e = robot::check_speed_resolution(request.speed_m_s, speed_resolution());
  if (!e.ok()) {
    spdlog::warn("robot[{}]: move refused: {}", impl_->cfg.map.name, e.message);
    impl_->fail_job(j, e);
    return;
  }
  impl_->enqueue(std::move(j));
}

void ModbusRobot::async_stop(robot::StopCallback done) {
  Impl::Job j{Impl::JobKind::kStop, {}, {}, {}, std::move(done)};
  impl_->enqueue(std::move(j));
}

}  // namespace handeye::modbus
