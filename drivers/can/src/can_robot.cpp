#include "handeye/can/can_robot.hpp"

#include <spdlog/spdlog.h>

#include <condition_variable>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

namespace handeye::can {

using robot::Clock;
using robot::Error;
using robot::ErrorCode;
using robot::LinkState;
using std::chrono::milliseconds;

namespace {
double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}
double epoch_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}
}  // namespace

robot::SpeedResolution speed_resolution(const PiperPreset& p) {
  std::ostringstream os;
  os << "PiPER speed percent, byte 2 of 0x" << std::hex << std::uppercase << p.motion_mode_id << std::dec << ": 1 % of "
     << p.full_speed_m_s << " m/s";
  return {p.full_speed_m_s / 100.0, os.str()};
}

struct CanRobot::Impl {
  /// How late a watchdog tick may be and still be taken as "this process was running".
  static constexpr milliseconds kLateTick{50};

  struct ActiveMove {
    robot::MoveRequest request;
    robot::MoveCallback cb;
    Clock::time_point started, deadline;
    bool seen_moving = false;
    /// Sent after our own stop: the arm reports the emergency stop until it has taken the resume.
    bool resuming = false;
  };

  Impl(CanRobotConfig c, std::unique_ptr<CanBus> b) : cfg(std::move(c)), bus(std::move(b)), assembler(cfg.preset) {
    tool.controller_uses_tcp = cfg.controller_uses_tcp;
    tool.flange_T_tcp = cfg.flange_T_tcp;
  }
  ~Impl() { shutdown(); }

  void deliver(std::function<void()> f) {
    if (cfg.dispatcher) {
      cfg.dispatcher(std::move(f));
    } else {
      f();
    }
  }

  void start() {
    {
      std::lock_guard lk(mu);
      if (running) return;
      running = true;
      started_at = Clock::now();
    }
    bus->start([this](const CanFrame& f, Clock::time_point t) { on_frame(f, t); },
               [this](const std::string& e) { on_bus_error(e); });
    watchdog = std::thread([this] { watch(); });
  }

  void shutdown() {
    {
      std::lock_guard lk(mu);
      if (!running) return;
      running = false;
    }
    cv.notify_all();
    if (watchdog.joinable()) watchdog.join();
    std::optional<ActiveMove> m;
    {
      std::lock_guard lk(mu);
      m.swap(move);
    }
    if (m) {
      send(encode_estop(true, cfg.preset));  // never leave the arm moving on our command
      finish(*m, {ErrorCode::kShutdown, "driver shut down during the move", 0});
    }
    bus->stop();
    std::lock_guard lk(mu);
    link.state = LinkState::kDisconnected;
    link.reason = "driver shut down";
  }

  std::string send(const CanFrame& f) {
    if (cfg.recorder) cfg.recorder({epoch_s(), bus->name(), f});
    return bus->send(f);
  }

  void finish(ActiveMove& m, const Error& e) {
    const auto dur = std::chrono::duration_cast<milliseconds>(Clock::now() - m.started);
    if (!e.ok()) spdlog::warn("robot[can {}]: move failed ({}): {}", bus->name(), robot::to_string(e.code), e.message);
    if (m.cb) deliver([cb = std::move(m.cb), e, dur] { cb(robot::MoveResult{e, dur}); });
  }

  // mu held: the link was lost during a move; the quick stop is owed until the arm is heard again.
  void owe_stop(const std::string& why) {
    if (!stop_owed) spdlog::warn("robot[can {}]: a quick stop is owed to the arm: {}", bus->name(), why);
    stop_owed = true;
    stop_owed_why = why;
  }

  // The arm is heard from again: the owed quick stop goes out before anything else.
  void send_owed_stop() {
    std::string why;
    {
      std::lock_guard lk(mu);
      if (!stop_owed) return;
      stop_owed = false;
      stopped_by_us = true;  // the next move resumes first
      why = stop_owed_why;
    }
    const std::string err = send(encode_estop(true, cfg.preset));
    if (!err.empty()) {
      std::lock_guard lk(mu);
      stop_owed = true;  // tried again with the next frame
      return;
    }
    spdlog::warn("robot[can {}]: the arm is heard from again: quick stop sent before anything else ({})", bus->name(), why);
  }

  // ---- bus thread ----
  void on_frame(const CanFrame& f, Clock::time_point t) {
    if (cfg.recorder) cfg.recorder({epoch_s(), bus->name(), f});
    if (!f.error) send_owed_stop();
    std::optional<ActiveMove> done;
    Error result;
    {
      std::lock_guard lk(mu);
      ++counters.frames;
      if (f.error) {
        ++counters.error_frames;
        counters.last_problem = "error frame " + to_candump(f) + ": " + error_frame_text(f);
        if ((f.id & kErrBusOff) != 0) {
          link.state = LinkState::kDisconnected;
          link.reason = "CAN " + bus->name() + ": bus-off (" + to_candump(f) + ")";
          bus_off = true;
          if (move) {
            done.swap(move);
            owe_stop("bus-off during a move");
            result = {ErrorCode::kNotConnected, link.reason + " during the move (a quick stop is sent first when the bus is back)", 0};
          }
        } else {
          spdlog::warn("robot[can {}]: {}", bus->name(), counters.last_problem);
        }
      } else {
        if (bus_off) {
          bus_off = false;  // traffic again: the controller recovered
          link.reason.clear();
        }
        std::string problem;
        std::optional<core::Pose> pose;
        try {
          pose = assembler.add(f, t, &problem);
        } catch (const CanCodecError& e) {
          problem = e.what();
        }
        if (!problem.empty()) {
          ++counters.discarded_cycles;
          counters.last_problem = problem;
        }
        if (pose) {
          ++counters.cycles;
          latest = tool.flange_from_reported(*pose);
          latest_at = t;
        }
        if (f.id == cfg.preset.status_id) {
          try {
            status_frame(decode_status(f, cfg.preset), t, done, result);
          } catch (const CanCodecError& e) {
            counters.last_problem = e.what();
          }
        }
      }
    }
    if (done) finish(*done, result);
  }

  // mu held. Updates link state from a status frame; completes the move if it is over.
  void status_frame(const PiperStatus& s, Clock::time_point t, std::optional<ActiveMove>& done, Error& result) {
    last_status = s;
    last_status_at = t;
    const bool faulted = s.arm_status != 0x00 && (s.arm_status < 0x0B || s.arm_status > 0x0D);
    std::string reason;
    if (faulted) {
      std::ostringstream os;
      os << "arm status 0x" << std::hex << int{s.arm_status} << ": " << arm_status_text(s.arm_status);
      if (s.err_code != 0) os << " (error code 0x" << s.err_code << ")";
      reason = os.str();
    }
    if (move && move->resuming) {
      // Status frames sent before the arm took our resume still show our stop: not a new one,
      // for at most start_grace.
      if (s.arm_status == 0x01 && t - move->started < cfg.start_grace) return;
      move->resuming = false;
    }
    if (s.arm_status == 0x01) {
      link.state = LinkState::kEmergencyStop;
      link.reason = reason;
      link.reason_code = s.arm_status;
    } else if (faulted) {
      link.state = LinkState::kFault;
      link.reason = reason;
      link.reason_code = s.arm_status;
    } else {
      link.state = move ? LinkState::kMoving : LinkState::kReady;
      link.reason.clear();
      link.reason_code = 0;
    }
    if (!move) return;
    if (s.arm_status == 0x01) {
      result = stopped_by_us ? Error{ErrorCode::kAborted, "stopped on request", 0}
                             : Error{ErrorCode::kEmergencyStop, "emergency stop during the move: " + reason, s.arm_status};
      done.swap(move);
      return;
    }
    if (faulted) {
      result = {ErrorCode::kFault, "controller fault during the move: " + reason, s.arm_status};
      done.swap(move);
      return;
    }
    if (s.motion_status == 0x01) {
      move->seen_moving = true;
    } else if (s.motion_status == 0x00 && (move->seen_moving || t - move->started >= cfg.start_grace)) {
      result = Error::none();
      link.state = LinkState::kReady;
      done.swap(move);
    }
  }

  void on_bus_error(const std::string& e) {
    std::optional<ActiveMove> done;
    {
      std::lock_guard lk(mu);
      link.state = LinkState::kDisconnected;
      link.reason = e;
      bus_off = true;
      done.swap(move);
      if (done) owe_stop("the CAN socket failed during a move");
    }
    spdlog::error("robot[can]: {}", e);
    if (done) finish(*done, {ErrorCode::kNotConnected, e, 0});
  }

  // ---- watchdog thread: move deadlines, feedback loss ----
  void watch() {
    std::unique_lock lk(mu);
    Clock::time_point previous_tick = Clock::now();
    while (running) {
      cv.wait_for(lk, cfg.watchdog_period, [&] { return !running; });
      if (!running) break;
      const auto now = Clock::now();
      // A tick that comes late means this process was not running: the arm's frames may be waiting
      // in the socket, unread. Silence is judged only on a tick that came on time.
      const bool on_time = now - previous_tick <= cfg.watchdog_period + kLateTick;
      previous_tick = now;
      const auto last = std::max(latest_at.value_or(started_at), last_status_at.value_or(started_at));
      if (!bus_off && ms_between(last, now) > static_cast<double>(cfg.stale_after.count()) &&
          link.state != LinkState::kDisconnected) {
        link.state = LinkState::kDisconnected;
        link.reason = "no feedback from the arm on " + bus->name() + " for more than " +
                      std::to_string(cfg.stale_after.count()) + " ms";
      }
      const auto lost_after = std::max(cfg.lost_after, cfg.stale_after);
      if (move && (bus_off || (on_time && ms_between(last, now) > static_cast<double>(lost_after.count())))) {
        // The link is lost during the move: it fails now, and the arm is told to stop now (it may
        // not hear it) and again, before anything else, once it is heard from.
        ActiveMove m = std::move(*move);
        move.reset();
        owe_stop("the link was lost during a move");
        const std::string why = link.reason;
        lk.unlock();
        const std::string err = send(encode_estop(true, cfg.preset));
        finish(m, {ErrorCode::kNotConnected, "link lost during the move: " + why + "; quick stop sent" +
                                                 (err.empty() ? "" : " (failed: " + err + ")") +
                                                 ", and sent again first when the arm is heard from",
                   0});
        lk.lock();
        continue;
      }
      if (move && now >= move->deadline) {
        ActiveMove m = std::move(*move);
        move.reset();
        stopped_by_us = true;
        lk.unlock();
        const std::string err = send(encode_estop(true, cfg.preset));
        std::ostringstream os;
        os << "move did not complete within " << m.request.timeout.count() << " ms; quick stop sent"
           << (err.empty() ? "" : " (failed: " + err + ")");
        finish(m, {ErrorCode::kTimeout, os.str(), 0});
        lk.lock();
      }
    }
  }

  // ---- caller side ----
  void read_pose(robot::PoseCallback cb) {
    robot::PoseResult r;
    {
      std::lock_guard lk(mu);
      const auto now = Clock::now();
      if (!running) {
        r.error = {ErrorCode::kShutdown, "driver not started", 0};
      } else if (!latest_at) {
        r.error = {ErrorCode::kNotConnected,
                   "no complete feedback cycle yet on " + bus->name() +
                       (counters.last_problem.empty() ? "" : "; last problem: " + counters.last_problem),
                   0};
      } else if (ms_between(*latest_at, now) > static_cast<double>(cfg.stale_after.count())) {
        std::ostringstream os;
        os << "last complete feedback cycle (0x" << std::hex << cfg.preset.pose_xy_id << "-0x"
           << cfg.preset.pose_ryrz_id << std::dec << ") is " << ms_between(*latest_at, now) << " ms old (bound "
           << cfg.stale_after.count() << " ms)"
           << (counters.last_problem.empty() ? "" : "; last problem: " + counters.last_problem);
        r.error = {ErrorCode::kStale, os.str(), 0};
      } else {
        robot::FlangeSample s;
        s.base_T_flange = latest;
        s.stamp = *latest_at;
        s.sequence = ++sequence;
        s.heartbeat = counters.cycles;
        s.heartbeat_available = true;
        s.heartbeat_age_ms = ms_between(*latest_at, now);
        r.sample = s;
      }
    }
    deliver([cb = std::move(cb), r] { cb(r); });
  }

  void start_move(const robot::MoveRequest& req, robot::MoveCallback cb) {
    auto fail = [&](Error e) { deliver([cb = std::move(cb), e] { cb(robot::MoveResult{e, milliseconds{0}}); }); };
    if (Error e = robot::check_move(req, cfg.limits); !e.ok()) return fail(e);
    if (Error e = robot::check_speed_resolution(req.speed_m_s, can::speed_resolution(cfg.preset)); !e.ok()) return fail(e);
    std::array<CanFrame, 3> target;
    try {
      target = encode_pose(tool.reported_from_flange(req.base_T_flange), cfg.preset.target_xy_id,
                           cfg.preset.target_zrx_id, cfg.preset.target_ryrz_id, cfg.preset);
    } catch (const CanCodecError& e) {
      return fail({ErrorCode::kOutOfLimits, std::string("move not sent: ") + e.what(), 0});
    }
    bool resume = false;
    {
      std::lock_guard lk(mu);
      if (!running) return fail({ErrorCode::kShutdown, "driver not started", 0});
      if (move) return fail({ErrorCode::kBusy, "another move is in progress", 0});
      if (stop_owed) {
        return fail({ErrorCode::kNotConnected, "move not sent: the quick stop owed to the arm (" + stop_owed_why +
                                                   ") goes first, once the arm is heard from", 0});
      }
      if (!latest_at || ms_between(*latest_at, Clock::now()) > static_cast<double>(cfg.stale_after.count())) {
        return fail({ErrorCode::kStale, "move not sent: no fresh feedback from the arm", 0});
      }
      if (link.state == LinkState::kFault || (link.state == LinkState::kEmergencyStop && !stopped_by_us)) {
        return fail({ErrorCode::kRefused, "move not sent: " + link.reason, link.reason_code});
      }
      resume = stopped_by_us;
      ActiveMove m;
      m.request = req;
      m.cb = std::move(cb);
      m.started = Clock::now();
      m.deadline = m.started + req.timeout;
      m.resuming = stopped_by_us;
      move = std::move(m);
      stopped_by_us = false;
      link.state = LinkState::kMoving;
    }
    std::string err;
    if (resume) err = send(encode_estop(false, cfg.preset));
    if (err.empty()) err = send(encode_motion_mode(speed_percent(req.speed_m_s, cfg.preset), cfg.preset));
    for (const auto& f : target) {
      if (err.empty()) err = send(f);
    }
    if (!err.empty()) {
      std::optional<ActiveMove> m;
      {
        std::lock_guard lk(mu);
        m.swap(move);
      }
      if (m) finish(*m, {ErrorCode::kNotConnected, err, 0});
    }
  }

  void stop(robot::StopCallback cb) {
    const std::string err = send(encode_estop(true, cfg.preset));
    std::optional<ActiveMove> m;
    {
      std::lock_guard lk(mu);
      if (err.empty()) {
        stopped_by_us = true;
        stop_owed = false;  // an owed stop is this one
        m.swap(move);
      }
    }
    if (m) finish(*m, {ErrorCode::kAborted, "stopped on request", 0});
    const Error e = err.empty() ? Error::none() : Error{ErrorCode::kNotConnected, err, 0};
    if (cb) deliver([cb = std::move(cb), e] { cb(e); });
  }

  CanRobotConfig cfg;
  std::unique_ptr<CanBus> bus;
  robot::ToolOffset tool;

  mutable std::mutex mu;
  std::condition_variable cv;
  bool running = false;
  Clock::time_point started_at{};
  std::thread watchdog;
  FeedbackAssembler assembler;
  robot::LinkStatus link;
  Counters counters;
  core::Pose latest = core::Pose::Identity();
  std::optional<Clock::time_point> latest_at, last_status_at;
  std::optional<PiperStatus> last_status;
  std::optional<ActiveMove> move;
  bool stopped_by_us = false;
  bool stop_owed = false;  ///< the link was lost during a move: a quick stop before anything else
  std::string stop_owed_why;
  bool bus_off = false;
  std::uint64_t sequence = 0;
};

CanRobot::CanRobot(CanRobotConfig config, std::unique_ptr<CanBus> bus)
    : impl_(std::make_unique<Impl>(std::move(config), std::move(bus))) {}
CanRobot::~CanRobot() { impl_->shutdown(); }
void CanRobot::start() { impl_->start(); }
void CanRobot::shutdown() { impl_->shutdown(); }
robot::LinkStatus CanRobot::status() const {
  std::lock_guard lk(impl_->mu);
  return impl_->link;
}
robot::SpeedResolution CanRobot::speed_resolution() const { return can::speed_resolution(impl_->cfg.preset); }
void CanRobot::async_read_pose(robot::PoseCallback done) { impl_->read_pose(std::move(done)); }
void CanRobot::async_move(const robot::MoveRequest& request, robot::MoveCallback done) {
  impl_->start_move(request, std::move(done));
}
void CanRobot::async_stop(robot::StopCallback done) { impl_->stop(std::move(done)); }
CanRobot::Counters CanRobot::counters() const {
  std::lock_guard lk(impl_->mu);
  return impl_->counters;
}

}  // namespace handeye::can
