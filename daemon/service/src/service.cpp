#include "handeye/service/service.hpp"

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>
#include <map>
#include <set>

#include "handeye/core/rotation.hpp"
#include "handeye/io/export.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/io/session.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/overlay.hpp"
#include "report_hook.hpp"
#include "service_parts.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;

std::filesystem::path result_path(const Config& c) { return c.state_dir / "result.json"; }
std::filesystem::path history_dir(const Config& c) { return c.state_dir / "history"; }
std::filesystem::path sessions_dir(const Config& c) { return c.state_dir / "sessions"; }
std::filesystem::path exports_dir(const Config& c) { return c.state_dir / "exports"; }

// Who wrote which file in exports/ since the daemon started, by source_of(peer).
struct Service::Exports {
  std::mutex mutex;
  std::map<std::string, std::set<std::string>> by_source;
};

namespace {

constexpr std::size_t kMaxStoredResultBytes = 16u << 20;  // a result is a few kilobytes
constexpr std::size_t kMaxWatchers = 256;

// Every line a client or watcher receives is encoded here: bytes that are not UTF-8 (from a file,
// a controller's reason, a peer's request) are replaced, never a reason to throw.
std::string encode(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

std::string error_line(const std::string& message) { return encode(json{{"ok", false}, {"error", message}}); }

std::string timestamp() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y%m%dT%H%M%SZ", &tm);
  return b;
}

// A plain file name for exports: letters, digits, '-', '_', '.', not starting with '.'.
bool safe_name(const std::string& s) {
  if (s.empty() || s.size() > 100 || s[0] == '.') return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) return false;
  }
  return true;
}

}  // namespace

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
  drop_jobs([](const Job&) { return true; }, "dropped: handeyed is stopping");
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
  respond(error_line(stopping_ ? "handeyed is stopping"
                               : "busy: " + std::to_string(config_.control.max_queued_requests) +
                                     " requests of this client are already waiting (control.max_queued_requests)"),
          true);
  return false;
}

int Service::drop_jobs(const std::function<bool(const Job&)>& which, const std::string& why) {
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
  for (auto& j : dropped) j.drop(why);  // outside the lock: a drop may broadcast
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
      job.drop(std::string("internal error: ") + e.what());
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

std::string Service::status_json() const {
  const auto st = robot_->status();
  json j{{"ok", true},
         {"state", verifying_ ? "verifying" : calibrating_ ? "calibrating" : "idle"},
         {"robot", {{"link", std::string(robot::to_string(st.state))}, {"reason", st.reason}, {"reconnects", st.reconnects}}}};
  const camera::CameraHealth cam = camera_->health();
  j["camera"] = {{"device", camera_->device()}, {"state", std::string(camera::to_string(cam.state))}, {"reason", cam.reason},
                 {"reopens", cam.reopens}, {"failed_grabs", cam.failed_grabs}};
  try {
    j["result_available"] = dirs_->root.kind("result.json") == io::ConfinedDir::Kind::kFile;
  } catch (const std::exception&) {
    j["result_available"] = false;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (!last_error_.empty()) j["last_error"] = last_error_;
  if (last_check_) j["last_check"] = json::parse(io::check_record_line(*last_check_));
  if (!check_history_error_.empty()) j["check_history_error"] = check_history_error_;
  if (!since_previous_.empty()) j["since_previous"] = since_previous_;
  return encode(j);
}

std::string describe(const Peer& peer) {
  if (peer.transport == Peer::Transport::kTcp) return "tcp " + (peer.address.empty() ? std::string("peer") : peer.address);
  return "uid " + std::to_string(peer.uid);
}

std::string source_of(const Peer& peer) {
  if (peer.transport != Peer::Transport::kTcp) return describe(peer);
  const auto colon = peer.address.rfind(':');
  return "tcp " + (colon == std::string::npos ? peer.address : peer.address.substr(0, colon));
}

bool constant_time_equal(const std::string& secret, const std::string& candidate) {
  // No early exit: every candidate byte is compared (with the secret repeated), lengths included.
  std::size_t diff = secret.size() ^ candidate.size();
  if (secret.empty()) return candidate.empty();
  for (std::size_t i = 0; i < candidate.size(); ++i) {
    diff |= static_cast<unsigned char>(secret[i % secret.size()]) ^ static_cast<unsigned char>(candidate[i]);
  }
  return diff == 0;
}

Next Service::handle(const std::string& line, Peer& peer, Responder respond) {
  // Anything malformed in a request (a field of the wrong type, say) is answered, never fatal.
  try {
    return handle_request(line, peer, respond);
  } catch (const std::exception& e) {
    try {
      respond(error_line(std::string("malformed request: ") + e.what()), true);
    } catch (const std::exception&) {  // encoding cannot fail; a responder out of memory might
      respond("{\"ok\":false,\"error\":\"malformed request\"}", true);
    }
  }
  return Next::kRead;
}

Next Service::handle_request(const std::string& line, Peer& peer, const Responder& respond) {
  json req;
  std::string parse_error;
  try {
    req = json::parse(line);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for number overflow
    parse_error = e.what();
  }
  const bool has_cmd = parse_error.empty() && req.is_object() && req.contains("cmd") && req["cmd"].is_string();
  const bool is_auth = has_cmd && req["cmd"].get<std::string>() == "auth";
  // A TCP peer proves the token before anything else is served.
  if (peer.transport == Peer::Transport::kTcp && !peer.authenticated && !is_auth) {
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer), "control: " + describe(peer) + ": request before auth refused");
    respond(error_line("not authenticated: on TCP the first request must be {\"cmd\": \"auth\", \"token\": \"...\"} "
                       "(control.token_file holds the token)"),
            true);
    return Next::kRead;
  }
  if (!parse_error.empty()) {
    respond(error_line("request is not valid JSON: " + parse_error), true);
    return Next::kRead;
  }
  if (!has_cmd) {
    respond(error_line("request needs a \"cmd\" string"), true);
    return Next::kRead;
  }
  const std::string cmd = req["cmd"];
  if (cmd == "auth") {
    if (peer.transport != Peer::Transport::kTcp) {
      respond(error_line("auth: only TCP peers authenticate; on the Unix socket the peer's credentials decide"), true);
      return Next::kRead;
    }
    const auto it = req.find("token");
    const bool has_token = it != req.end() && it->is_string();
    const bool right = has_token && !config_.control.token.empty() &&
                       constant_time_equal(config_.control.token, it->get<std::string>());
    if (!right) {
      peer.authenticated = false;
      peer.may_move = false;
      peer_log_.log(LogLimiter::Level::kWarn, source_of(peer),
                    "control: " + describe(peer) + " refused: " + (has_token ? "wrong token" : "auth without a token string") +
                        " (connection closed)");
      respond(error_line(has_token ? "auth: wrong token (connection closed)" : "auth: needs a \"token\" string (connection closed)"), true);
      return Next::kClose;
    }
    const bool already = peer.authenticated;
    peer.authenticated = true;
    peer.may_move = true;  // the token is the permission to move the robot
    if (!already) spdlog::info("control: {} authenticated", describe(peer));
    respond(encode(json{{"ok", true}, {"authenticated", true}, {"may_move", true}}), true);
    return Next::kRead;
  }
  const bool moves = cmd == "jog" || cmd == "calibrate" || cmd == "verify";
  if (moves && !peer.may_move) {
    const std::string who = config_.control.group.empty()
                                ? std::string("only root may move the robot (control.group is not set)")
                                : "only root and the group \"" + config_.control.group + "\" may move the robot";
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer),
                  "control: " + cmd + " refused to " + describe(peer) + " (gid " + std::to_string(peer.gid) + "): " + who);
    respond(error_line(cmd + ": not permitted: " + who + " (peer " + describe(peer) + ")"), true);
    return Next::kRead;
  }
  handle_command(cmd, Request{std::move(req)}, peer, respond);
  return Next::kRead;
}

void Service::handle_command(const std::string& cmd, const Request& request, const Peer& peer, const Responder& respond) {
  const json& req = request.body;
  if (cmd == "status") {
    respond(status_json(), true);
  } else if (cmd == "watch") {
    watch(peer, respond);
  } else if (cmd == "abort" || cmd == "stop") {
    halt(cmd, peer, respond);
  } else if (cmd == "result" || cmd == "export") {
    answer_stored(cmd, request, peer, respond);
  } else if (cmd == "history") {
    answer_history(respond);
  } else if (cmd == "pose") {
    // Answered from the driver's callback, not queued behind a calibration or a jog.
    auto answered = std::make_shared<std::atomic<bool>>(false);
    robot_->async_read_pose([respond, answered](const robot::PoseResult& r) {
      if (answered->exchange(true)) return;
      if (!r.ok()) return respond(error_line("pose: " + r.error.message), true);
      respond(encode(json{{"ok", true}, {"base_T_flange", io::pose_to_json(r.sample->base_T_flange)}, {"sequence", r.sample->sequence},
                          {"heartbeat", r.sample->heartbeat}}),
              true);
    });
  } else if (cmd == "jog") {
    if (calibrating_) return respond(error_line("jog: a calibration is running"), true);
    const std::string frame = req.value("frame", std::string("base"));
    if (frame != "base" && frame != "tool") return respond(error_line("jog: frame must be \"base\" or \"tool\""), true);
    Eigen::Vector3d dt = Eigen::Vector3d::Zero(), dr = Eigen::Vector3d::Zero();
    try {
      if (req.contains("translation_m")) {
        const auto v = req.at("translation_m").get<std::vector<double>>();
        if (v.size() != 3) throw std::invalid_argument("translation_m");
        dt = {v[0], v[1], v[2]};
      }
      if (req.contains("rotation_deg")) {
        const auto v = req.at("rotation_deg").get<std::vector<double>>();
        if (v.size() != 3) throw std::invalid_argument("rotation_deg");
        dr = {v[0], v[1], v[2]};
      }
    } catch (const std::exception&) {
      return respond(error_line("jog: translation_m and rotation_deg must be arrays of 3 numbers"), true);
    }
    const double speed = req.value("speed_m_s", config_.procedure.speed_m_s);
    if (!dt.allFinite() || !dr.allFinite() || dt.norm() > config_.limits.jog_max_step_m + 1e-12 ||
        dr.norm() > config_.limits.jog_max_step_deg + 1e-12) {
      return respond(error_line("jog: step too large (limits: " + std::to_string(config_.limits.jog_max_step_m) + " m, " +
                                std::to_string(config_.limits.jog_max_step_deg) + " deg)"),
                     true);
    }
    if (!(speed > 0) || speed > config_.limits.max_speed_m_s) {
      return respond(error_line("jog: speed_m_s must be in (0, " + std::to_string(config_.limits.max_speed_m_s) + "]"), true);
    }
    if (const robot::Error e = robot::check_speed_resolution(speed, robot_->speed_resolution()); !e.ok()) {
      return respond(error_line("jog: speed_m_s: " + e.message), true);  // it would reach the controller as 0
    }
    const MotionGate::Ticket ticket = gate_.ticket();  // a stop from now on refuses this jog
    enqueue({peer.connection, Job::Kind::kJog, false, ticket, [this, ticket, respond, frame, dt, dr, speed] { run_jog(ticket, respond, frame, dt, dr, speed); },
             [respond](const std::string& why) { respond(error_line("jog: " + why), true); }},
            respond);
  } else if (cmd == "grab") {
    if (calibrating_) return respond(error_line("grab: a calibration is running"), true);
    const std::string overlay = req.value("overlay", std::string());
    if (!overlay.empty() && !safe_name(overlay)) {
      return respond(error_line("grab: overlay \"" + overlay + "\" must be a plain file name (written under exports/)"), true);
    }
    enqueue({peer.connection, Job::Kind::kOther, false, 0, [this, source = source_of(peer), respond, overlay] { run_grab(source, respond, overlay); },
             [respond](const std::string& why) { respond(error_line("grab: " + why), true); }},
            respond);
  } else if (cmd == "calibrate") {
    start_calibration(request, peer, respond);
  } else if (cmd == "verify") {
    start_check(request, peer, respond);
  } else {
    respond(error_line("unknown cmd \"" + cmd + "\" (status, pose, jog, grab, calibrate, verify, watch, abort, stop, result, history, export, auth)"), true);
  }
}

void Service::watch(const Peer& peer, const Responder& respond) {
  // Every calibration's events, whoever started it, until the client closes (client_closed()
  // ends the watch with its final line). A second watch on a connection replaces the first.
  std::optional<Responder> replaced;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = std::find_if(watchers_.begin(), watchers_.end(), [&](const Watcher& w) { return peer.connection != 0 && w.connection == peer.connection; });
    if (it != watchers_.end()) {
      replaced = it->respond;
      watchers_.erase(it);
    } else if (watchers_.size() >= kMaxWatchers) {
      return respond(error_line("watch: " + std::to_string(kMaxWatchers) + " clients are watching already"), true);
    }
    watchers_.push_back({peer.connection, respond});
  }
  if (replaced) (*replaced)(encode(json{{"ok", true}, {"watching", false}, {"reason", "replaced by a new watch"}}), true);
  respond(encode(json{{"event", "accepted"}, {"watching", true}}), false);
}

void Service::halt(const std::string& cmd, const Peer& peer, const Responder& respond) {
  const bool was_calibrating = calibrating_.load();
  abort_ = true;  // the procedure stops at its next step; reset by the next calibrate
  const std::string who = describe(peer);
  const int dropped = drop_jobs([](const Job& j) { return j.kind != Job::Kind::kOther; }, "dropped: the robot was stopped by " + cmd + " from " + who +
                                                                           " before it started");
  bool jog_stopped = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    jog_stopped = running_kind_ == Job::Kind::kJog;
  }
  // Any peer may stop the robot, so this line is limited like every line a peer can cause.
  peer_log_.log(LogLimiter::Level::kWarn, source_of(peer),
                "control: " + cmd + " by " + who + ": " + (was_calibrating ? "calibration aborted" : "no calibration running") +
                    (jog_stopped ? ", jog stopped" : "") + ", " + std::to_string(dropped) + " queued motion request" + (dropped == 1 ? "" : "s") +
                    " dropped; stopping the robot");
  gate_.stop(cmd + " from " + who, [respond, cmd, was_calibrating, jog_stopped, dropped](const robot::Error& e) {
    json j{{"ok", e.ok()}, {"aborting", was_calibrating}, {"jog_stopped", jog_stopped}, {"dropped", dropped}};
    if (!e.ok()) {
      j["error"] = cmd + ": " + (was_calibrating ? "the calibration is aborted" : std::string("nothing more will move")) +
                   ", but the stop command did not reach the robot: " + e.message;
    }
    respond(encode(j), true);
  });
}

void Service::start_calibration(const Request& request, const Peer& peer, const Responder& respond) {
  const json& req = request.body;
  const auto detach_it = req.find("detach");
  if (detach_it != req.end() && !detach_it->is_boolean()) return respond(error_line("calibrate: \"detach\" must be true or false"), true);
  const bool detach = detach_it != req.end() && detach_it->get<bool>();
  if (calibrating_.exchange(true)) {
    return respond(error_line(verifying_ ? "calibrate: a check (verify) is running" : "calibrate: a calibration is already running"), true);
  }
  abort_ = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    calibration_owner_ = peer.connection;
    calibration_detached_ = detach;
  }
  const MotionGate::Ticket ticket = gate_.ticket();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    calibration_ticket_ = ticket;
  }
  respond(encode(json{{"event", "accepted"}, {"detached", detach}}), false);
  const bool queued = enqueue({peer.connection, Job::Kind::kCalibration, detach, ticket,
           [this, respond, ticket] {
             try {
               run_calibration(respond, ticket);
             } catch (const std::exception& e) {  // never leave the daemon "calibrating" for ever
               spdlog::error("calibration: {}", e.what());
               calibrating_ = false;
               broadcast(respond, Event{json{{"event", "done"}, {"ok", false}, {"error", std::string("internal error: ") + e.what()}}}, true);
             }
           },
           [this, respond](const std::string& why) {
             calibrating_ = false;
             broadcast(respond, Event{json{{"event", "done"}, {"ok", false}, {"error", "calibration " + why}}}, true);
           }},
          respond);
  if (!queued) calibrating_ = false;  // refused (busy, stopping): its final line is sent
}

void Service::answer_stored(const std::string& cmd, const Request& request, const Peer& peer, const Responder& respond) {
  const json& req = request.body;
  const std::string format = req.value("format", std::string("json"));
  io::ExportFormat f;
  try {
    f = io::parse_export_format(format);
  } catch (const std::exception& e) {
    return respond(error_line(cmd + ": " + e.what()), true);
  }
  const std::string where = (dirs_->root.path() / "result.json").string();
  std::string text, out;
  try {
    const auto stored = dirs_->root.read_file("result.json", kMaxStoredResultBytes);
    if (!stored) return respond(error_line("no calibration result stored yet"), true);
    text = *stored;
    const json parsed = json::parse(text);  // a file that is not JSON, or not UTF-8, is refused here
    out = io::export_result(text, where, f, config_.export_frames);
  } catch (const std::exception& e) {
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer), where + " is unreadable: " + e.what());  // any peer may ask, often
    return respond(error_line(cmd + ": " + where + " is unreadable: " + e.what()), true);
  }
  json j{{"ok", true}, {"format", format}, {"text", out}};
  if (cmd == "export") {
    const std::string name = req.value("name", io::default_export_name(f));
    if (!safe_name(name)) {
      return respond(error_line("export: name \"" + name + "\" must be a plain file name (it is written under the state directory's exports/)"), true);
    }
    try {
      write_export(source_of(peer), name, out);
    } catch (const std::exception& e) {
      return respond(error_line(std::string("export: ") + e.what()), true);
    }
    j["path"] = (dirs_->exports.path() / name).string();
  }
  respond(encode(j), true);
}

void Service::answer_history(const Responder& respond) {
  json list = json::array();
  try {
    for (const auto& n : dirs_->history.list()) {
      // Results only: not a write in progress (.NAME.tmp.XXXXXX), not a result's report (STAMP.html).
      if (!n.empty() && n[0] != '.' && std::filesystem::path(n).extension() == ".json") list.push_back(n);
    }
  } catch (const std::exception& e) {
    return respond(error_line(std::string("history: ") + e.what()), true);
  }
  respond(encode(json{{"ok", true}, {"history", list}}), true);
}

void Service::write_export(const std::string& source, const std::string& name, const std::string& data) {
  const ExportLimits& lim = config_.exports;
  std::lock_guard<std::mutex> lock(exports_->mutex);
  std::set<std::string>& mine = exports_->by_source[source];
  std::int64_t my_files = 0, my_bytes = 0, all_bytes = 0;
  for (auto it = mine.begin(); it != mine.end();) {  // what the operator removed no longer counts
    if (dirs_->exports.kind(*it) != io::ConfinedDir::Kind::kFile) {
      it = mine.erase(it);
      continue;
    }
    if (*it != name) {
      ++my_files;
      my_bytes += static_cast<std::int64_t>(dirs_->exports.file_size(*it));
    }
    ++it;
  }
  for (const auto& n : dirs_->exports.list()) {
    if (n != name) all_bytes += static_cast<std::int64_t>(dirs_->exports.file_size(n));
  }
  const auto size = static_cast<std::int64_t>(data.size());
  const std::string who = "the exports of " + source;
  if (my_files + 1 > lim.max_files_per_peer) {
    throw std::runtime_error(who + " would pass storage.export_max_files_per_peer = " + std::to_string(lim.max_files_per_peer) +
                             " (it wrote " + std::to_string(my_files) + " files still in exports/): remove some, or reuse a name");
  }
  if (my_bytes + size > lim.max_bytes_per_peer) {
    throw std::runtime_error(who + " would pass storage.export_max_bytes_per_peer = " + std::to_string(lim.max_bytes_per_peer) + " (its files hold " +
                             std::to_string(my_bytes) + " bytes, this one " + std::to_string(size) + ")");
  }
  if (all_bytes + size > lim.max_bytes) {
    throw std::runtime_error("exports/ would pass storage.exports_max_bytes = " + std::to_string(lim.max_bytes) + " (it holds " +
                             std::to_string(all_bytes) + " bytes, this file " + std::to_string(size) + ")");
  }
  dirs_->exports.write_file(name, data);
  for (auto& [other, names] : exports_->by_source) {
    if (other != source) names.erase(name);  // replaced: it counts for its new writer
  }
  mine.insert(name);
}

robot::WaitRule Service::wait_rule() const {
  robot::WaitRule w;
  // A pose read waits behind the driver's transaction in progress and takes one or two of its own,
  // each bounded by robot.response_timeout_ms: four of them.
  w.response_timeout = config_.robot.response_timeout;
  w.read_factor = 4;
  w.settle = config_.procedure.settle;
  // A link configured slow (a loaded cell PC, a slow controller) gets a move margin to match: at
  // least 2 s, and twice the read bound (2 s at the default 250 ms response timeout).
  w.margin = std::max(w.margin, 2 * w.read_bound());
  w.max_move = config_.procedure.move_timeout;
  return w;
}

void Service::run_jog(MotionGate::Ticket ticket, const Responder& respond, const std::string& frame, const Eigen::Vector3d& dt,
                      const Eigen::Vector3d& dr, double speed) {
  const std::unique_ptr<robot::Robot> gated = gate_.gated(ticket);
  robot::BlockingRobot arm(*gated, wait_rule());
  const robot::PoseResult r = arm.read_pose();
  if (!r.ok()) return respond(error_line("jog: cannot read the flange pose: " + r.error.message), true);
  const core::Pose from = r.sample->base_T_flange;
  core::Pose target = from;
  const Eigen::Matrix3d dR = core::rotation_vector_to_matrix(dr * M_PI / 180.0);
  if (frame == "base") {
    target.translation() += dt;
    target.linear() = dR * target.linear();
  } else {
    target.translation() += target.linear() * dt;
    target.linear() = target.linear() * dR;
  }
  const auto& lim = config_.limits.plan;
  for (int i = 0; i < 3; ++i) {
    if (target.translation()[i] < lim.workspace_min_m[i] || target.translation()[i] > lim.workspace_max_m[i]) {
      return respond(error_line(std::string("jog: target flange ") + "xyz"[i] + " = " + std::to_string(target.translation()[i]) +
                                " m is outside the workspace"),
                     true);
    }
  }
  const robot::MoveResult m = arm.move(arm.rule().request(from, target, speed));  // stopped if not done in time
  if (m.error.code == robot::ErrorCode::kAborted) return respond(error_line("jog: stopped: " + m.error.message), true);
  if (!m.ok()) return respond(error_line("jog: " + m.error.message), true);
  respond(encode(json{{"ok", true}, {"base_T_flange", io::pose_to_json(target)}}), true);
}

void Service::run_grab(const std::string& source, const Responder& respond, const std::string& overlay) {
  vision::Image img;
  try {
    img = camera_->grab(camera::system_now_ns(), config_.camera.grab_timeout);
  } catch (const std::exception& e) {
    return respond(error_line(std::string("grab: ") + e.what()), true);
  }
  const vision::Detection d = vision::detect(img, config_.mask);
  json j{{"ok", true}, {"width_px", img.width}, {"height_px", img.height}, {"detected", d.ok()}};
  if (!d.ok()) j["reason"] = std::string(vision::to_string(d.status)) + ": " + d.reason;
  j["points"] = d.points.size();
  if (!overlay.empty()) {
    try {
      write_export(source, overlay, vision::encode_png(vision::draw_overlay(img, d)));
      j["overlay"] = (dirs_->exports.path() / overlay).string();
    } catch (const std::exception& e) {
      j["overlay_error"] = e.what();
    }
  }
  respond(encode(j), true);
}

procedure::ProcedureSettings Service::procedure_settings() const {
  procedure::ProcedureSettings s;
  s.camera.focal_length_px = config_.camera.focal_length_px;
  s.camera.principal_point_px = config_.camera.principal_point_px;
  s.image_width_px = config_.camera.width_px;
  s.image_height_px = config_.camera.height_px;
  s.mask = config_.mask;
  s.base_T_mask = config_.base_T_mask;
  s.flange_T_camera_guess = config_.procedure.flange_T_camera_guess;
  s.plan = config_.procedure.plan;
  s.force_plan_kind = config_.procedure.force_plan_kind;
  s.limits = config_.limits.plan;
  s.flange_t_camera_given_m = config_.procedure.flange_t_camera_given_m;
  s.speed_m_s = config_.procedure.speed_m_s;
  s.wait = wait_rule();
  s.settle = config_.procedure.settle;
  s.grab_timeout = config_.camera.grab_timeout;
  // A software-triggered frame is exposed after its trigger: no frame from the move can slip in.
  s.discard_first_frame = config_.camera.trigger != "software";
  s.min_views = config_.procedure.min_views;
  s.max_frameless_views = config_.procedure.max_frameless_views;
  s.target_rotation_deg = config_.procedure.target_rotation_deg;
  s.target_translation_m = config_.procedure.target_translation_m;
  s.max_reprojection_rms_px = config_.procedure.max_reprojection_rms_px;
  s.max_leave_one_out_sigma = config_.procedure.max_leave_one_out_sigma;
  s.flange_translation_sigma_m = config_.robot.pose_sigma_m;
  s.flange_rotation_sigma_deg = config_.robot.pose_sigma_deg;
  return s;
}

void Service::run_calibration(const Responder& respond, MotionGate::Ticket ticket) {
  const procedure::ProcedureSettings s = procedure_settings();
  // Its moves pass the gate with the ticket of its request: after an abort none is sent.
  const std::unique_ptr<robot::Robot> gated = gate_.gated(ticket);
  procedure::CalibrationProcedure proc(*gated, *camera_, detector_, s, [this, &respond](const procedure::Progress& p) {
    json e{{"event", "progress"}, {"stage", p.stage}, {"view", p.view}, {"views_planned", p.views_planned},
           {"views_used", p.views_used}, {"message", p.message}};
    if (p.flange_T_camera) {
      e["flange_T_camera"] = io::pose_to_json(*p.flange_T_camera);
      e["stddev"] = {{"rotation_deg", {p.stddev_rotation_deg.x(), p.stddev_rotation_deg.y(), p.stddev_rotation_deg.z()}},
                     {"translation_m", {p.stddev_translation_m.x(), p.stddev_translation_m.y(), p.stddev_translation_m.z()}}};
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_event_ = p.stage + (p.view ? " " + std::to_string(p.view) + "/" + std::to_string(p.views_planned) : std::string());
    }
    broadcast(respond, Event{e}, false);
  });
  spdlog::info("calibration started");
  const std::uint64_t incomplete_before = camera_->incomplete_frames();
  const procedure::Outcome out = proc.run(abort_);
  store_result(out, camera_->incomplete_frames() - incomplete_before, respond);
  calibrating_ = false;
}

void Service::store_result(const procedure::Outcome& out, std::uint64_t incomplete_frames, const Responder& respond) {
  // A stamp no stored session or result has yet (two runs ending in the same second would
  // otherwise replace the first one's history entry and session).
  std::string stamp = timestamp();
  {
    const std::string base = stamp;
    auto taken = [&](const std::string& st) {
      try {
        return dirs_->sessions.kind(st) != io::ConfinedDir::Kind::kNone || dirs_->history.kind(st + ".json") != io::ConfinedDir::Kind::kNone;
      } catch (const std::exception&) {
        return true;
      }
    };
    for (int n = 2; n < 1000 && taken(stamp); ++n) stamp = base + "-" + std::to_string(n);
  }
  // The recorded session is kept whatever happened (a failed run's partial session too).
  json done{{"event", "done"}, {"ok", out.ok}};
  // Idle before the outcome is sent: a client that reads it and closes (or asks the status) must
  // not find the calibration still running.
  auto finish = [&] {
    calibrating_ = false;
    broadcast(respond, Event{done}, true);
  };
  const procedure::Timing& t = out.timing;
  done["timing"] = {{"total_s", t.total_s}, {"move_s", t.move_s}, {"settle_s", t.settle_s}, {"grab_s", t.grab_s},
                    {"detect_s", t.detect_s}, {"estimate_s", t.estimate_s}, {"solve_s", t.solve_s},
                    {"frames", t.frames}, {"incomplete_frames", incomplete_frames}, {"views", t.views}};
  spdlog::info("calibration took {:.2f} s: moves {:.2f} s, settling {:.2f} s, {} frames {:.2f} s, detection {:.2f} s, "
               "live estimates {:.2f} s, solve {:.2f} s ({} views)",
               t.total_s, t.move_s, t.settle_s, t.frames, t.grab_s, t.detect_s, t.estimate_s, t.solve_s, t.views);
  if (incomplete_frames > 0) {
    spdlog::warn("{} incomplete frames from {} were discarded (lost packets)", incomplete_frames, camera_->device());
  }
  if (!out.session.views.empty()) {
    const auto dir = dirs_->sessions.path() / stamp;
    try {
      done["session"] = procedure::write_recorded_session(dirs_->sessions, stamp, out.session, out.images).string();
    } catch (const std::exception& e) {
      // An incomplete session (a full disk, say) is removed: it could not be replayed, and it
      // would keep the disk full. The folder is this run's own (the stamp is new).
      try {
        dirs_->sessions.remove_tree(stamp);
      } catch (const std::exception& re) {
        spdlog::error("{}", re.what());
      }
      spdlog::error("cannot record the session in {} (removed): {}", dir.string(), e.what());
      done["session_error"] = std::string("cannot record the session in ") + dir.string() + ": " + e.what();
    }
  }
  if (!out.ok) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_error_ = out.error;
    }
    spdlog::warn("calibration failed: {}", out.error);
    done["error"] = out.error;
    finish();
    return;
  }
  const std::string text = with_comparison(io::result_to_json(*out.result, out.context));
  try {
    dirs_->history.write_file(stamp + ".json", text);
    dirs_->root.write_file("result.json", text);  // the previous result stays until this rename
  } catch (const std::exception& e) {
    done["ok"] = false;
    done["error"] = std::string("cannot store the result: ") + e.what();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_error_ = done["error"].get<std::string>();
    }
    spdlog::error("{} (the previous result is kept)", done["error"].get<std::string>());
    finish();
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    last_error_.clear();
    since_previous_.clear();
    try {
      const nlohmann::json stored = nlohmann::json::parse(text);
      if (stored.contains("since_previous")) since_previous_ = stored["since_previous"].value("sentence", std::string());
    } catch (const std::exception&) {
    }
  }
  if (!since_previous_.empty()) spdlog::info("calibration stored: {}", since_previous_);
  spdlog::info("calibration stored: rms {:.3f} px, {} views", out.result->reprojection_rms_px, out.result->views_used);
  // The calibration report beside the result (report_hook.hpp); its failure is reported, not fatal.
  if (const ReportWritten rep = write_calibration_report(config_, dirs_->root, dirs_->history, stamp, out, text); rep.error.empty()) {
    done["report"] = rep.path.string();
  } else {
    done["report_error"] = rep.error;
  }
  done["result"] = json::parse(text);
  finish();
}

void Service::broadcast(const Responder& respond, const Event& event, bool last) {
  respond(encode(event.body), last);
  // For watchers the stream never ends: a calibration's end reaches them as a progress line with
  // stage "done" (and the outcome).
  json j = event.body;
  const std::string kind = j.value("event", std::string());
  if (kind == "done") {
    j["event"] = "progress";
    j["stage"] = "done";
    j["message"] = j.value("ok", false) ? "calibration stored" : "calibration failed: " + j.value("error", std::string());
    j.erase("result");
  } else if (kind != "progress") {
    return;
  }
  std::vector<Responder> w;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& watcher : watchers_) w.push_back(watcher.respond);
  }
  const std::string line = encode(j);
  for (const auto& r : w) r(line, false);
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
  const int dropped = drop_jobs([id](const Job& j) { return j.owner == id && j.kind != Job::Kind::kOther && !j.detached; },
                                "dropped: its client (" + who + ") closed the connection");
  if (!stop_jog && !abort_calibration && dropped == 0) return;
  if (abort_calibration) abort_ = true;
  const std::string what = abort_calibration ? "its calibration" : stop_jog ? "its jog" : "its queued jogs";
  spdlog::warn("control: {} closed the connection during {}: {}{}", who, what, abort_calibration ? "calibration aborted, " : "",
               stop_jog || abort_calibration ? "robot stopped" : std::to_string(dropped) + " dropped");
  // Only that client's motion: another client's queued jog still runs.
  if (stop_jog || abort_calibration) gate_.stop_one(ticket, who + " closed the connection during " + what, [](const robot::Error&) {});
}

}  // namespace handeye::service
