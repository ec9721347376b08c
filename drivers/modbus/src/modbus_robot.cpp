#include "handeye/modbus/modbus_robot.hpp"

#include <modbus/modbus.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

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

namespace {

struct Block {
  Table table;
  int start;
  int count;
  std::string names;  // for messages
};

// Groups registers into as few reads as possible (<= 125 registers, gaps <= 16).
std::vector<Block> plan_reads(std::vector<const RegisterSpec*> regs) {
  std::sort(regs.begin(), regs.end(), [](const RegisterSpec* a, const RegisterSpec* b) {
    return std::pair(a->table, a->address) < std::pair(b->table, b->address);
  });
  std::vector<Block> out;
  for (const RegisterSpec* r : regs) {
    const int end = r->address + r->width();
    if (!out.empty() && out.back().table == r->table &&
        r->address <= out.back().start + out.back().count + 16 &&
        end - out.back().start <= MODBUS_MAX_READ_REGISTERS) {
      Block& b = out.back();
      b.count = std::max(b.count, end - b.start);
      b.names += "," + r->name;
    } else {
      out.push_back({r->table, r->address, r->width(), r->name});
    }
  }
  return out;
}

std::string block_text(const Block& b) {
  std::ostringstream os;
  os << to_string(b.table) << " registers " << b.start << "-" << (b.start + b.count - 1) << " ("
     << b.names << ")";
  return os.str();
}

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

struct ModbusRobot::Impl {
  enum class JobKind { kRead, kMove, kStop };
  struct Job {
    JobKind kind;
    robot::PoseCallback pose_cb;
    robot::MoveRequest request;
    robot::MoveCallback move_cb;
    robot::StopCallback stop_cb;
  };
  struct ActiveMove {
    robot::MoveRequest request;
    robot::MoveCallback cb;
    Clock::time_point started;
    Clock::time_point deadline;
    std::optional<int> expected_ack;
    bool seen_moving = false;
    bool stop_sent = false;
    std::string last_status = "none";
  };
  enum class Io { kOk, kProtocol, kLinkDown };

  explicit Impl(ModbusRobotConfig c) : cfg(std::move(c)) {
    validate(cfg);
    tool.controller_uses_tcp = cfg.map.reports_tcp;
    tool.flange_T_tcp = cfg.flange_T_tcp;
    std::vector<const RegisterSpec*> pose_regs;
    for (const auto& r : cfg.map.pose) pose_regs.push_back(&r);
    if (cfg.map.heartbeat) pose_regs.push_back(&*cfg.map.heartbeat);
    pose_plan = plan_reads(pose_regs);
    std::vector<const RegisterSpec*> status_regs{&cfg.map.status};
    for (const auto* o : {&cfg.map.reason, &cfg.map.ack, &cfg.map.fault_flags, &cfg.map.heartbeat}) {
      if (o->has_value()) status_regs.push_back(&**o);
    }
    status_plan = plan_reads(status_regs);
    backoff = cfg.backoff_initial;
  }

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
      link.state = LinkState::kDisconnected;
      link.reason = "driver shut down";
    }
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

  robot::LinkStatus status() const {
    std::lock_guard lk(mu);
    return link;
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
  void finish_move(const Error& e) {
    if (!move) return;
    const auto dur = std::chrono::duration_cast<milliseconds>(Clock::now() - move->started);
    auto cb = std::move(move->cb);
    move.reset();
    if (e.ok()) {
      spdlog::info("robot[{}]: move done in {} ms", cfg.map.name, dur.count());
    } else {
      spdlog::warn("robot[{}]: move failed ({}): {}", cfg.map.name, robot::to_string(e.code), e.message);
    }
    if (cb) deliver([cb = std::move(cb), e, dur] { cb(robot::MoveResult{e, dur}); });
  }
  void set_link(LinkState s, std::string reason, int code) {
    std::lock_guard lk(mu);
    link.state = s;
    link.reason = std::move(reason);
    link.reason_code = code;
  }

  // ---- the driver thread ----
  void run() {
    next_connect = Clock::now();
    while (true) {
      std::deque<Job> batch;
      {
        std::unique_lock lk(mu);
        Clock::time_point wake = Clock::now() + milliseconds(500);
        if (ctx == nullptr) wake = std::min(wake, next_connect);
        if (ctx != nullptr) wake = std::min(wake, move ? next_poll : next_status);
        cv.wait_until(lk, wake, [&] { return stop_requested || !jobs.empty(); });
        if (stop_requested) break;
        batch.swap(jobs);
      }
      const auto now = Clock::now();
      if (ctx == nullptr && now >= next_connect) connect();
      if (ctx != nullptr) (void)deliver_owed_stop();  // a stop that failed on a link still up
      for (auto& j : batch) handle(j);
      if (ctx != nullptr && move && Clock::now() >= next_poll) poll_move();
      if (ctx != nullptr && !move && Clock::now() >= next_status) poll_status();
    }
    // Leaving: never leave the robot moving on our command.
    if (ctx != nullptr && move) {
      Error ignored;
      send_command(cfg.map.stop_code, ignored);
    }
    finish_move({ErrorCode::kShutdown, "driver shut down during the move", 0});
    disconnect("driver shut down", false);
  }

  void connect() {
    ctx = modbus_new_tcp(cfg.host.c_str(), cfg.port);
    if (ctx == nullptr) {
      schedule_reconnect(std::string("modbus_new_tcp: ") + modbus_strerror(errno));
      return;
    }
    const auto us = std::chrono::duration_cast<std::chrono::microseconds>(cfg.response_timeout).count();
    modbus_set_response_timeout(ctx, static_cast<std::uint32_t>(us / 1000000),
                                static_cast<std::uint32_t>(us % 1000000));
    modbus_set_slave(ctx, cfg.unit_id);
    if (modbus_connect(ctx) != 0) {
      const std::string why = modbus_strerror(errno);
      modbus_free(ctx);
      ctx = nullptr;
      schedule_reconnect("connect to " + cfg.host + ":" + std::to_string(cfg.port) + " failed: " + why);
      return;
    }
    consecutive_timeouts = 0;
    proven = false;  // the backoff resets only once a transaction has succeeded
    hb_value.reset();
    set_link(LinkState::kReady, "", 0);
    spdlog::info("robot[{}]: connected to {}:{}", cfg.map.name, cfg.host, cfg.port);
    // Continue the controller's request counter rather than restarting it.
    if (cfg.map.request) {
      Error e;
      const Block b{Table::kHolding, cfg.map.request->address, 1, cfg.map.request->name};
      if (read_block(b, e) == Io::kOk) {
        request_counter = static_cast<int>(image.get(*cfg.map.request));
      } else {
        return;
      }
    }
    // Before anything else: the stop owed since the link dropped during a move.
    if (!deliver_owed_stop()) return;
    next_status = Clock::now();
  }

  // Sends stop; a stop that cannot be sent is owed (sent first on the next connection).
  void send_stop(const std::string& why) {
    Error err;
    if (send_command(cfg.map.stop_code, err) == Io::kOk) return;
    owe_stop(why + " (stop not sent: " + err.message + ")");
  }
  void owe_stop(const std::string& why) {
    if (!stop_owed) spdlog::warn("robot[{}]: a stop is owed to the controller: {}", cfg.map.name, why);
    stop_owed = true;
    stop_owed_why = why;
  }
  // Sends the owed stop, if any; false while it is still owed (the link may be down again).
  bool deliver_owed_stop() {
    if (!stop_owed) return true;
    if (ctx == nullptr) return false;
    Error err;
    if (send_command(cfg.map.stop_code, err) != Io::kOk) {
      spdlog::warn("robot[{}]: the owed stop could not be sent: {}", cfg.map.name, err.message);
      return false;
    }
    stop_owed = false;
    spdlog::warn("robot[{}]: stop sent before any other command on the new connection ({})", cfg.map.name, stop_owed_why);
    return true;
  }

  void schedule_reconnect(const std::string& why) {
    spdlog::warn("robot[{}]: {}; retrying in {} ms", cfg.map.name, why, backoff.count());
    set_link(LinkState::kDisconnected, why, 0);
    next_connect = Clock::now() + backoff;
    backoff = std::min(backoff * 2, cfg.backoff_max);
  }

  void disconnect(const std::string& why, bool reconnect) {
    if (ctx != nullptr) {
      modbus_close(ctx);
      modbus_free(ctx);
      ctx = nullptr;
    }
    if (move) {
      owe_stop("the link dropped during a move");
      finish_move({ErrorCode::kNotConnected,
                   "link lost during the move: " + why + " (a stop is sent first when the link is back)", 0});
    }
    if (reconnect) {
      schedule_reconnect(why);
    } else {
      set_link(LinkState::kDisconnected, why, 0);
    }
  }

  // Classifies a libmodbus failure; fills err (naming what) and drops the link when needed.
  Io io_failure(const std::string& what, Error& err) {
    const int e = errno;
    const std::string msg = what + ": " + modbus_strerror(e);
    if (e >= EMBXILFUN && e <= EMBXGTAR) {  // the device answered with an exception
      consecutive_timeouts = 0;
      err = {ErrorCode::kProtocol, msg, 0};
      return Io::kProtocol;
    }
    if (e == ETIMEDOUT || e == EMBBADDATA || e == EMBMDATA || e == EMBBADEXC || e == EMBUNKEXC) {
      if (ctx != nullptr) modbus_flush(ctx);  // drop a late reply so it is not taken for the next
      if (++consecutive_timeouts < cfg.max_consecutive_timeouts) {
        err = {ErrorCode::kTimeout, msg, 0};
        return Io::kProtocol;
      }
    }
    err = {e == ETIMEDOUT ? ErrorCode::kTimeout : ErrorCode::kNotConnected, msg, 0};
    disconnect(msg, true);
    return Io::kLinkDown;
  }

  Io read_block(const Block& b, Error& err) {
    auto& t = image.table(b.table);
    const int rc = b.table == Table::kHolding
                       ? modbus_read_registers(ctx, b.start, b.count, t.data() + b.start)
                       : modbus_read_input_registers(ctx, b.start, b.count, t.data() + b.start);
    if (rc != b.count) {
      if (rc >= 0) errno = EMBMDATA;
      return io_failure("reading " + block_text(b), err);
    }
    succeeded();
    return Io::kOk;
  }

  // A transaction succeeded: the connection is proven, the backoff starts again from the bottom.
  void succeeded() {
    consecutive_timeouts = 0;
    if (proven) return;
    proven = true;
    backoff = cfg.backoff_initial;
    std::lock_guard lk(mu);
    if (ever_connected) ++link.reconnects;
    ever_connected = true;
  }

  Io read_plan(const std::vector<Block>& plan, Error& err) {
    for (const Block& b : plan) {
      const Io io = read_block(b, err);
      if (io != Io::kOk) return io;
    }
    return Io::kOk;
  }

  // Writes values (holding registers) in contiguous runs, in ascending address order.
  Io write_values(const std::vector<std::pair<const RegisterSpec*, double>>& values, Error& err) {
    std::map<int, std::uint16_t> words;
    std::map<int, std::string> names;
    for (const auto& [spec, v] : values) {
      std::uint16_t w[2] = {0, 0};
      encode(*spec, v, std::span<std::uint16_t>(w, 2));  // may throw RegisterError
      for (int i = 0; i < spec->width(); ++i) {
        words[spec->address + i] = w[i];
        names[spec->address + i] = spec->name;
      }
    }
    auto it = words.begin();
    while (it != words.end()) {
      const int start = it->first;
      std::vector<std::uint16_t> run;
      std::string run_names;
      while (it != words.end() && it->first == start + static_cast<int>(run.size()) &&
             run.size() < MODBUS_MAX_WRITE_REGISTERS) {
        run.push_back(it->second);
        if (run_names.find(names[it->first]) == std::string::npos) {
          run_names += (run_names.empty() ? "" : ",") + names[it->first];
        }
        ++it;
      }
      const int n = static_cast<int>(run.size());
      const int rc = n == 1 ? modbus_write_register(ctx, start, run[0])
                            : modbus_write_registers(ctx, start, n, run.data());
      if (rc != (n == 1 ? 1 : n)) {
        if (rc >= 0) errno = EMBMDATA;
        std::ostringstream os;
        os << "writing holding registers " << start << "-" << (start + n - 1) << " (" << run_names << ")";
        return io_failure(os.str(), err);
      }
      succeeded();
    }
    return Io::kOk;
  }

  // Writes the command register, then bumps the request counter (if the map has one).
  Io send_command(int code, Error& err) {
    Io io = write_values({{&cfg.map.command, static_cast<double>(code)}}, err);
    if (io != Io::kOk || !cfg.map.request) return io;
    request_counter = (request_counter + 1) & 0xFFFF;
    return write_values({{&*cfg.map.request, static_cast<double>(request_counter)}}, err);
  }

  void observe_heartbeat(Clock::time_point now) {
    if (!cfg.map.heartbeat) return;
    const double v = image.get(*cfg.map.heartbeat);
    if (!hb_value || *hb_value != v) {
      hb_value = v;
      hb_changed = now;
    }
  }
  std::optional<Error> heartbeat_stale(Clock::time_point now) const {
    if (!cfg.map.heartbeat || !hb_value) return std::nullopt;
    const double age = ms_between(hb_changed, now);
    if (age <= cfg.map.heartbeat_stale_ms) return std::nullopt;
    std::ostringstream os;
    os << cfg.map.heartbeat->describe() << " unchanged at " << *hb_value << " for " << age
       << " ms (bound " << cfg.map.heartbeat_stale_ms << " ms): controller data is stale";
    return Error{ErrorCode::kStale, os.str(), 0};
  }

  void handle(Job& j) {
    if (ctx == nullptr) {
      std::string why;
      {
        std::lock_guard lk(mu);
        why = link.reason;
      }
      if (j.kind == JobKind::kStop) owe_stop("a stop was asked for while the link was down");
      fail_job(j, {ErrorCode::kNotConnected,
                   "not connected: " + why + (j.kind == JobKind::kStop ? " (the stop is sent first when the link is back)" : ""), 0});
      return;
    }
    switch (j.kind) {
      case JobKind::kRead: read_pose(j); break;
      case JobKind::kMove: start_move(j); break;
      case JobKind::kStop: stop(j); break;
    }
  }

  void read_pose(Job& j) {
    Error err;
    if (read_plan(pose_plan, err) != Io::kOk) {
      fail_job(j, err);
      return;
    }
    const auto now = Clock::now();
    observe_heartbeat(now);
    if (auto stale = heartbeat_stale(now)) {
      fail_job(j, *stale);
      return;
    }
    robot::FlangeSample s;
    try {
      std::vector<double> v;
      for (const auto& r : cfg.map.pose) v.push_back(image.get(r));
      s.base_T_flange = tool.flange_from_reported(values_to_pose(v, cfg.map.pose_rotation));
    } catch (const std::exception& e) {
      fail_job(j, {ErrorCode::kProtocol, std::string("decoding the pose: ") + e.what(), 0});
      return;
    }
    s.stamp = now;
    s.sequence = ++sequence;
    s.heartbeat_available = cfg.map.heartbeat.has_value();
    if (hb_value) {
      s.heartbeat = static_cast<std::uint64_t>(*hb_value);
      s.heartbeat_age_ms = ms_between(hb_changed, now);
    }
    deliver([cb = std::move(j.pose_cb), s] { cb(robot::PoseResult{s, Error::none()}); });
  }

  void start_move(Job& j) {
    if (move) {
      fail_job(j, {ErrorCode::kBusy, "another move is in progress", 0});
      return;
    }
    if (!deliver_owed_stop()) {
      fail_job(j, {ErrorCode::kNotConnected, "move not sent: the stop owed to the controller (" + stop_owed_why +
                                                 ") could not be sent yet", 0});
      return;
    }
    if (auto stale = heartbeat_stale(Clock::now())) {
      fail_job(j, {ErrorCode::kStale, "move not sent: " + stale->message, 0});
      return;
    }
    // Encode everything first: a value that does not fit is refused before anything is sent.
    std::vector<std::pair<const RegisterSpec*, double>> values;
    try {
      const auto wire = tool.reported_from_flange(j.request.base_T_flange);
      const auto v = pose_to_values(wire, cfg.map.target_rotation);
      for (std::size_t i = 0; i < v.size(); ++i) values.emplace_back(&cfg.map.target[i], v[i]);
      // The speed is rounded down to the register's resolution: the controller never receives
      // more than was requested (and checked against the limit), and never 0 (a speed below the
      // resolution was refused before it was queued).
      if (cfg.map.speed) {
        const double q = cfg.map.speed->quantum_si();
        const double speed = q > 0 ? std::floor(j.request.speed_m_s / q + 1e-9) * q : j.request.speed_m_s;
        if (!(speed > 0)) throw RegisterError(robot::check_speed_resolution(j.request.speed_m_s, modbus::speed_resolution(cfg.map)).message);
        values.emplace_back(&*cfg.map.speed, speed);
      }
      if (cfg.map.angular_speed) values.emplace_back(&*cfg.map.angular_speed, cfg.map.angular_speed_rad_s);
      for (const auto& k : cfg.map.move_constants) values.emplace_back(&k.reg, k.value);
      std::uint16_t scratch[2];
      for (const auto& [spec, val] : values) encode(*spec, val, std::span<std::uint16_t>(scratch, 2));
    } catch (const RegisterError& e) {
      fail_job(j, {ErrorCode::kOutOfLimits, std::string("move not sent: ") + e.what(), 0});
      return;
    }
    Error err;
    if (write_values(values, err) != Io::kOk || send_command(cfg.map.move_code, err) != Io::kOk) {
      fail_job(j, err);
      return;
    }
    ActiveMove m;
    m.request = j.request;
    m.cb = std::move(j.move_cb);
    m.started = Clock::now();
    m.deadline = m.started + j.request.timeout;
    if (cfg.map.ack) m.expected_ack = request_counter;
    move = std::move(m);
    next_poll = Clock::now() + cfg.poll_period;
    set_link(LinkState::kMoving, "", 0);
    spdlog::info("robot[{}]: move sent (speed {} m/s)", cfg.map.name, j.request.speed_m_s);
  }

  void stop(Job& j) {
    Error err;
    if (send_command(cfg.map.stop_code, err) != Io::kOk) {
      owe_stop("a stop asked for could not be sent: " + err.message);
      fail_job(j, err);
      return;
    }
    stop_owed = false;
    if (move) {
      move->stop_sent = true;
      if (cfg.map.ack) move->expected_ack = request_counter;
      next_poll = Clock::now();
    }
    spdlog::info("robot[{}]: stop sent", cfg.map.name);
    deliver([cb = std::move(j.stop_cb)] {
      if (cb) cb(Error::none());
    });
  }

  // Reads status/reason/ack/flags/heartbeat. Returns the classified status or an error.
  std::optional<Error> read_status(std::optional<StatusKind>& kind, int& raw, std::string& reason,
                                   int& reason_code, std::optional<int>& ack) {
    Error err;
    if (read_plan(status_plan, err) != Io::kOk) return err;
    const auto now = Clock::now();
    observe_heartbeat(now);
    if (auto stale = heartbeat_stale(now)) return stale;
    try {
      raw = static_cast<int>(image.get(cfg.map.status));
      kind = cfg.map.classify_status(raw);
      if (cfg.map.ack) ack = static_cast<int>(image.get(*cfg.map.ack));
      if (cfg.map.reason) {
        reason_code = static_cast<int>(image.get(*cfg.map.reason));
        if (reason_code != 0) reason = cfg.map.reason_text(reason_code);
      }
      if (cfg.map.fault_flags) {
        const auto flags = static_cast<std::uint32_t>(image.get(*cfg.map.fault_flags));
        if (flags != 0) {
          bool estop = false;
          for (int b : cfg.map.estop_bits) estop = estop || ((flags >> b) & 1u) != 0;
          kind = estop ? StatusKind::kEmergencyStop : StatusKind::kFault;
          reason = cfg.map.fault_flags_text(flags);
          reason_code = static_cast<int>(flags);
        }
      }
    } catch (const std::exception& e) {
      return Error{ErrorCode::kProtocol, std::string("decoding the status: ") + e.what(), 0};
    }
    if (!kind) {
      return Error{ErrorCode::kProtocol,
                   cfg.map.status.describe() + ": value " + std::to_string(raw) +
                       " is not a status code of map '" + cfg.map.name + "'",
                   0};
    }
    return std::nullopt;
  }

  void poll_status() {
    next_status = Clock::now() + cfg.status_period;
    std::optional<StatusKind> kind;
    int raw = 0, code = 0;
    std::string reason;
    std::optional<int> ack;
    if (auto e = read_status(kind, raw, reason, code, ack)) {
      if (ctx != nullptr) set_link(e->code == ErrorCode::kStale ? LinkState::kFault : link_state_now(), e->message, 0);
      return;
    }
    switch (*kind) {
      case StatusKind::kFault: set_link(LinkState::kFault, reason.empty() ? "fault" : reason, code); break;
      case StatusKind::kEmergencyStop:
        set_link(LinkState::kEmergencyStop, reason.empty() ? "emergency stop" : reason, code);
        break;
      case StatusKind::kMoving: set_link(LinkState::kMoving, "", 0); break;
      default: set_link(LinkState::kReady, "", 0); break;
    }
  }

  LinkState link_state_now() const {
    std::lock_guard lk(mu);
    return link.state;
  }

  void poll_move() {
    next_poll = Clock::now() + cfg.poll_period;
    std::optional<StatusKind> kind;
    int raw = 0, code = 0;
    std::string reason;
    std::optional<int> ack;
    const auto now = Clock::now();
    if (auto e = read_status(kind, raw, reason, code, ack)) {
      if (!move) return;  // the link dropped and the move already completed
      if (e->code == ErrorCode::kStale || e->code == ErrorCode::kProtocol) {
        send_stop("the move failed: " + e->message);
        set_link(LinkState::kFault, e->message, 0);
        finish_move(*e);
        return;
      }
      if (now < move->deadline) return;  // a lone timeout: try again on the next poll
    }
    if (!move) return;
    if (kind) move->last_status = std::string(to_string(*kind)) + " (" + std::to_string(raw) + ")";
    const bool acknowledged = !move->expected_ack || (ack && *ack == *move->expected_ack);
    if (kind && acknowledged) {
      switch (*kind) {
        case StatusKind::kMoving: move->seen_moving = true; break;
        case StatusKind::kDone:
          if (move->expected_ack || move->seen_moving || now - move->started >= cfg.start_grace) {
            set_link(LinkState::kReady, "", 0);
            finish_move(move->stop_sent ? Error{ErrorCode::kAborted, "stopped on request", 0}
                                        : Error::none());
            return;
          }
          break;
        case StatusKind::kAborted:
          set_link(LinkState::kReady, "", 0);
          finish_move({ErrorCode::kAborted,
                       (move->stop_sent ? "stopped on request" : "aborted by the controller") +
                           (reason.empty() ? std::string() : ": " + reason),
                       code});
          return;
        case StatusKind::kFault:
          set_link(LinkState::kFault, reason.empty() ? "fault" : reason, code);
          finish_move({ErrorCode::kFault, "controller fault during the move: " + (reason.empty() ? "no reason given" : reason), code});
          return;
        case StatusKind::kEmergencyStop:
          set_link(LinkState::kEmergencyStop, reason.empty() ? "emergency stop" : reason, code);
          finish_move({ErrorCode::kEmergencyStop, "emergency stop during the move: " + (reason.empty() ? "no reason given" : reason), code});
          return;
        case StatusKind::kRefused:
          set_link(LinkState::kReady, "", 0);
          finish_move({ErrorCode::kRefused, "controller refused the move: " + (reason.empty() ? "no reason given" : reason), code});
          return;
        case StatusKind::kIdle: break;
      }
    }
    if (now >= move->deadline) {
      send_stop("the move timed out");
      if (!move) return;
      std::ostringstream os;
      os << "move did not complete within " << move->request.timeout.count()
         << " ms (last status " << move->last_status
         << (acknowledged ? "" : ", command never acknowledged") << "); stop sent";
      set_link(LinkState::kReady, "", 0);
      finish_move({ErrorCode::kTimeout, os.str(), 0});
    }
  }

  ModbusRobotConfig cfg;
  robot::ToolOffset tool;
  std::vector<Block> pose_plan, status_plan;

  mutable std::mutex mu;
  std::condition_variable cv;
  std::deque<Job> jobs;
  bool stop_requested = false;
  robot::LinkStatus link;
  std::thread thread;

  // Driver-thread state.
  modbus_t* ctx = nullptr;
  RegisterImage image;
  std::optional<ActiveMove> move;
  Clock::time_point next_connect, next_poll, next_status;
  milliseconds backoff{100};
  int consecutive_timeouts = 0;
  bool ever_connected = false;
  bool proven = false;
  int request_counter = 0;
  bool stop_owed = false;      ///< a stop to send before any other command (the link dropped during a move)
  std::string stop_owed_why;
  std::optional<double> hb_value;
  Clock::time_point hb_changed;
  std::uint64_t sequence = 0;
};

ModbusRobot::ModbusRobot(ModbusRobotConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}
ModbusRobot::~ModbusRobot() { impl_->shutdown(); }
void ModbusRobot::start() { impl_->start(); }
void ModbusRobot::shutdown() { impl_->shutdown(); }
robot::LinkStatus ModbusRobot::status() const { return impl_->status(); }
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
