// The service's core: the state directory at start, the queue and its one worker, health and
// the STATUS line, and what a closing client ends. Each command is answered in commands/ (the
// table in commands/table.cpp).
#include "handeye/service/service.hpp"

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>

#include "handeye/io/files.hpp"
#include "service_parts.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;

std::filesystem::path result_path(const Config& c) { return c.state_dir / "result.json"; }
std::filesystem::path history_dir(const Config& c) { return c.state_dir / "history"; }
std::filesystem::path sessions_dir(const Config& c) { return c.state_dir / "sessions"; }
std::filesystem::path exports_dir(const Config& c) { return c.state_dir / "exports"; }

using wire::encode;
using wire::error_line;

Service::Service(Config config, std::unique_ptr<robot::Robot> robot, std::unique_ptr<camera::Camera> camera,
                 procedure::Detector detector)
    : config_(std::move(config)),
      robot_(std::move(robot)),
      camera_(std::move(camera)),
      detector_(std::move(detector)),
      dirs_(StateDirs::open(config_.state_dir)),
      exports_(std::make_unique<Exports>()),
      gate_(*robot_),
      peer_log_(LogLimits{config_.control.log_lines_per_source, config_.control.log_lines_total}) {
  remove_stale_temporaries();
  load_check_state();
  worker_ = std::thread([this] { worker_loop(); });
}

Service::~Service() { shutdown(); }

void Service::remove_stale_temporaries() {
  // A daemon killed while writing leaves its temporary file: never a result, and nothing else
  // writes here before the worker starts.
  auto clean = [](const io::ConfinedDir& d) {
    try {
      for (const auto& f : d.remove_stale_temporaries()) {
        spdlog::warn("removed {}: a temporary file left by a write that was interrupted", (d.path() / f).string());
      }
    } catch (const std::exception& e) {
      spdlog::warn("{}", e.what());
    }
  };
  clean(dirs_->root);
  clean(dirs_->history);
  clean(dirs_->exports);
  try {
    for (const auto& n : dirs_->sessions.list()) {
      if (dirs_->sessions.kind(n) == io::ConfinedDir::Kind::kDirectory) clean(dirs_->sessions.subdir(n));
    }
  } catch (const std::exception& e) {
    spdlog::warn("{}", e.what());
  }
}

void Service::shutdown() {
  abort_ = true;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopping_) return;
    stopping_ = true;
  }
  // Whatever moves is stopped first, and nothing queued will run: the worker ends with its job.
  gate_.stop("handeyed is stopping", [](const robot::Error&) {});
  drop_jobs([](const Job&) { return true; }, wire::ErrorKind::kStopping, "dropped: handeyed is stopping");
  cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (robot_) {
    (void)robot::BlockingRobot(*robot_, wait_rule()).stop();
    robot_->shutdown();
  }
}

bool Service::enqueue(Job job, const Responder& respond) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto queued = std::count_if(jobs_.begin(), jobs_.end(), [&](const Job& j) { return j.owner == job.owner; });
    if (!stopping_ && queued < config_.control.max_queued_requests) {
      jobs_.push_back(std::move(job));
      cv_.notify_one();
      return true;
    }
  }
  respond(error_line(stopping_ ? wire::ErrorKind::kStopping : wire::ErrorKind::kBusy,
                     stopping_ ? "handeyed is stopping"
                               : "busy: " + std::to_string(config_.control.max_queued_requests) +
                                     " requests of this client are already waiting (control.max_queued_requests)"),
          true);
  return false;
}

int Service::drop_jobs(const std::function<bool(const Job&)>& which, wire::ErrorKind kind, const std::string& why) {
  std::vector<Job> dropped;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = jobs_.begin(); it != jobs_.end();) {
      if (which(*it)) {
        dropped.push_back(std::move(*it));
        it = jobs_.erase(it);
      } else {
        ++it;
      }
    }
  }
  for (auto& j : dropped) j.drop(kind, why);  // outside the lock: a drop may broadcast
  return static_cast<int>(dropped.size());
}

void Service::worker_loop() {
  for (;;) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (jobs_.empty()) return;  // stopping, and shutdown() has answered what was queued
      job = std::move(jobs_.front());
      jobs_.pop_front();
      running_owner_ = job.owner;
      running_kind_ = job.kind;
      running_ticket_ = job.ticket;
    }
    try {
      job.run();
    } catch (const std::exception& e) {  // the request still gets its final line
      spdlog::error("request failed: {}", e.what());
      job.drop(wire::ErrorKind::kInternal, std::string("internal error: ") + e.what());
    }
    std::lock_guard<std::mutex> lock(mutex_);
    running_owner_ = 0;
    running_kind_ = Job::Kind::kOther;
    running_ticket_ = 0;
  }
}

bool Service::healthy() const {
  const auto st = robot_->status();
  return st.state != robot::LinkState::kDisconnected && worker_.joinable();
}

std::string Service::status_line() const {
  const auto st = robot_->status();
  std::string s = verifying_ ? "verifying" : calibrating_ ? "calibrating" : "idle";
  s += "; robot " + std::string(robot::to_string(st.state));
  if (!st.reason.empty()) s += " (" + st.reason + ")";
  // The camera, when it is not well (issue 12: a lost camera stayed lost, silently).
  const camera::CameraHealth cam = camera_->health();
  if (cam.state != camera::CameraState::kOk) {
    s += "; camera " + std::string(camera::to_string(cam.state)) + (cam.reason.empty() ? "" : " (" + cam.reason + ")");
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (!last_event_.empty()) s += "; " + last_event_;
  if (last_check_) {
    s += "; last check " + last_check_->time_utc + ": " + last_check_->outcome;
    if (last_check_->outcome == "holds" || last_check_->outcome == "drifted") {
      char b[96];
      std::snprintf(b, sizeof b, " (%.2f px RMS, %.2f expected)", last_check_->rms_px, last_check_->expected_rms_px);
      s += b;
    }
  } else if (!check_history_error_.empty()) {
    s += "; check history unreadable";
  }
  return s;
}

Next Service::handle(const std::string& line, Peer& peer, Responder respond) {
  // Anything malformed in a request (a field of the wrong type, say) is answered, never fatal.
  try {
    return handle_request(line, peer, respond);
  } catch (const std::exception& e) {
    try {
      respond(error_line(wire::ErrorKind::kBadRequest, std::string("malformed request: ") + e.what()), true);
    } catch (const std::exception&) {  // encoding cannot fail; a responder out of memory might
      respond("{\"ok\":false,\"kind\":\"bad_request\",\"error\":\"malformed request\"}", true);
    }
  }
  return Next::kRead;
}

void Service::client_closed(const Peer& peer) {
  const std::uint64_t id = peer.connection;
  std::vector<Responder> ended;
  bool stop_jog = false, abort_calibration = false;
  MotionGate::Ticket ticket = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = watchers_.begin(); it != watchers_.end();) {
      if (it->connection == id) {
        ended.push_back(it->respond);
        it = watchers_.erase(it);
      } else {
        ++it;
      }
    }
    stop_jog = running_owner_ == id && running_kind_ == Job::Kind::kJog;
    abort_calibration = calibrating_ && calibration_owner_ == id && !calibration_detached_;
    if (stop_jog) ticket = running_ticket_;
    if (abort_calibration) ticket = calibration_ticket_;
  }
  for (const auto& r : ended) r(encode(json{{"ok", true}, {"watching", false}}), true);
  const std::string who = describe(peer);
  const int dropped = drop_jobs([id](const Job& j) { return j.owner == id && j.kind != Job::Kind::kOther && !j.detached; }, wire::ErrorKind::kAborted,
                                "dropped: its client (" + who + ") closed the connection");
  if (!stop_jog && !abort_calibration && dropped == 0) return;
  if (abort_calibration) abort_ = true;
  const bool check = abort_calibration && verifying_;  // a verify runs as a calibration does, and ends the same way
  const std::string what = abort_calibration ? (check ? "its check (verify)" : "its calibration") : stop_jog ? "its jog" : "its queued jogs";
  spdlog::warn("control: {} closed the connection during {}: {}{}", who, what,
               abort_calibration ? (check ? "check aborted, " : "calibration aborted, ") : "",
               stop_jog || abort_calibration ? "robot stopped" : std::to_string(dropped) + " dropped");
  // Only that client's motion: another client's queued jog still runs.
  if (stop_jog || abort_calibration) gate_.stop_one(ticket, who + " closed the connection during " + what, [](const robot::Error&) {});
}

}  // namespace handeye::service
