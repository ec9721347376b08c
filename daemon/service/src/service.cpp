#include "handeye/service/service.hpp"

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>
#include <future>

#include "handeye/core/rotation.hpp"
#include "handeye/io/export.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/overlay.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;

struct Service::Request {
  nlohmann::ordered_json body;
};

std::filesystem::path result_path(const Config& c) { return c.state_dir / "result.json"; }
std::filesystem::path history_dir(const Config& c) { return c.state_dir / "history"; }
std::filesystem::path sessions_dir(const Config& c) { return c.state_dir / "sessions"; }
std::filesystem::path exports_dir(const Config& c) { return c.state_dir / "exports"; }

namespace {

json pose_json(const core::Pose& p) {
  const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(p.linear());
  return {{"translation_m", {p.translation().x(), p.translation().y(), p.translation().z()}},
          {"quaternion_xyzw", {q[0], q[1], q[2], q[3]}}};
}

std::string error_line(const std::string& message) { return json{{"ok", false}, {"error", message}}.dump(); }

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

template <typename T>
std::optional<T> wait(std::future<T>& f, std::chrono::milliseconds timeout) {
  if (f.wait_for(timeout) != std::future_status::ready) return std::nullopt;
  return f.get();
}

}  // namespace

Service::Service(Config config, std::unique_ptr<robot::Robot> robot, std::unique_ptr<camera::Camera> camera,
                 procedure::Detector detector)
    : config_(std::move(config)), robot_(std::move(robot)), camera_(std::move(camera)), detector_(std::move(detector)) {
  std::filesystem::create_directories(history_dir(config_));
  std::filesystem::create_directories(sessions_dir(config_));
  std::filesystem::create_directories(exports_dir(config_));
  remove_stale_temporaries();
  worker_ = std::thread([this] { worker_loop(); });
}

Service::~Service() { shutdown(); }

void Service::remove_stale_temporaries() {
  // A daemon killed while writing (write_file_atomic) leaves its temporary file: never a result,
  // and nothing else writes here before the worker starts.
  std::vector<std::filesystem::path> dirs{config_.state_dir, history_dir(config_), exports_dir(config_)};
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(sessions_dir(config_), ec)) {
    if (e.is_directory(ec)) dirs.push_back(e.path());
  }
  for (const auto& d : dirs) {
    try {
      for (const auto& f : io::remove_stale_temporaries(d)) {
        spdlog::warn("removed {}: a temporary file left by a write that was interrupted", f.string());
      }
    } catch (const std::exception& e) {
      spdlog::warn("{}", e.what());
    }
  }
}

void Service::shutdown() {
  abort_ = true;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopping_) return;
    stopping_ = true;
  }
  cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (robot_) {
    auto pr = std::make_shared<std::promise<robot::Error>>();  // outlives a timed-out wait
    auto f = pr->get_future();
    robot_->async_stop([pr](const robot::Error& e) { pr->set_value(e); });
    (void)wait(f, std::chrono::milliseconds(1500));
    robot_->shutdown();
  }
}

void Service::enqueue(std::function<void()> job) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    jobs_.push_back(std::move(job));
  }
  cv_.notify_one();
}

void Service::worker_loop() {
  for (;;) {
    std::function<void()> job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (stopping_ && jobs_.empty()) return;
      job = std::move(jobs_.front());
      jobs_.pop_front();
    }
    try {
      job();
    } catch (const std::exception& e) {
      spdlog::error("request failed: {}", e.what());
    }
  }
}

bool Service::healthy() const {
  const auto st = robot_->status();
  return st.state != robot::LinkState::kDisconnected && worker_.joinable();
}

std::string Service::status_line() const {
  const auto st = robot_->status();
  std::string s = calibrating_ ? "calibrating" : "idle";
  s += "; robot " + std::string(robot::to_string(st.state));
  if (!st.reason.empty()) s += " (" + st.reason + ")";
  std::lock_guard<std::mutex> lock(mutex_);
  if (!last_event_.empty()) s += "; " + last_event_;
  return s;
}

std::string Service::status_json() const {
  const auto st = robot_->status();
  json j{{"ok", true},
         {"state", calibrating_ ? "calibrating" : "idle"},
         {"robot", {{"link", std::string(robot::to_string(st.state))}, {"reason", st.reason}, {"reconnects", st.reconnects}}},
         {"camera", camera_->device()}};
  std::error_code ec;
  j["result_available"] = std::filesystem::exists(result_path(config_), ec);
  std::lock_guard<std::mutex> lock(mutex_);
  if (!last_error_.empty()) j["last_error"] = last_error_;
  return j.dump();
}

std::string describe(const Peer& peer) {
  if (peer.transport == Peer::Transport::kTcp) return "tcp " + (peer.address.empty() ? std::string("peer") : peer.address);
  return "uid " + std::to_string(peer.uid);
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
    respond(error_line(std::string("malformed request: ") + e.what()), true);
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
    spdlog::warn("control: {}: request before auth refused", describe(peer));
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
      spdlog::warn("control: {} refused: {} (connection closed)", describe(peer), has_token ? "wrong token" : "auth without a token string");
      respond(error_line(has_token ? "auth: wrong token (connection closed)" : "auth: needs a \"token\" string (connection closed)"), true);
      return Next::kClose;
    }
    const bool already = peer.authenticated;
    peer.authenticated = true;
    peer.may_move = true;  // the token is the permission to move the robot
    if (!already) spdlog::info("control: {} authenticated", describe(peer));
    respond(json{{"ok", true}, {"authenticated", true}, {"may_move", true}}.dump(), true);
    return Next::kRead;
  }
  const bool moves = cmd == "jog" || cmd == "calibrate";
  if (moves && !peer.may_move) {
    const std::string who = config_.control.group.empty()
                                ? std::string("only root may move the robot (control.group is not set)")
                                : "only root and the group \"" + config_.control.group + "\" may move the robot";
    spdlog::warn("control: {} refused to {} (gid {}): {}", cmd, describe(peer), peer.gid, who);
    respond(error_line(cmd + ": not permitted: " + who + " (peer " + describe(peer) + ")"), true);
    return Next::kRead;
  }
  handle_command(cmd, Request{std::move(req)}, respond);
  return Next::kRead;
}

void Service::handle_command(const std::string& cmd, const Request& request, const Responder& respond) {
  const json& req = request.body;
  if (cmd == "status") {
    respond(status_json(), true);
  } else if (cmd == "watch") {
    // Every calibration's events, whoever started it, until the client goes away.
    std::lock_guard<std::mutex> lock(mutex_);
    if (watchers_.size() >= 64) watchers_.erase(watchers_.begin());
    watchers_.push_back(respond);
    respond(json{{"event", "accepted"}, {"watching", true}}.dump(), false);
  } else if (cmd == "abort") {
    const bool was = calibrating_.load();
    abort_ = true;
    respond(json{{"ok", true}, {"aborting", was}}.dump(), true);
  } else if (cmd == "result" || cmd == "export") {
    std::string text;
    try {
      text = io::read_file(result_path(config_));
    } catch (const std::exception&) {
      respond(error_line("no calibration result stored yet"), true);
      return;
    }
    std::string format = req.value("format", std::string("json"));
    io::ExportFormat f;
    try {
      f = io::parse_export_format(format);
    } catch (const std::exception& e) {
      respond(error_line(e.what()), true);
      return;
    }
    std::string out = text;
    if (f != io::ExportFormat::kJson) {
      const core::Pose X = io::result_flange_T_camera(text, result_path(config_).string());
      out = f == io::ExportFormat::kRos ? io::to_ros_yaml(X) : f == io::ExportFormat::kUrdf ? io::to_urdf_joint(X) : io::to_opencv_yaml(X);
    }
    json j{{"ok", true}, {"format", format}, {"text", out}};
    if (cmd == "export") {
      const std::string name = req.value("name", std::string("flange_T_camera.") + (format == "urdf" ? "urdf" : format == "json" ? "json" : "yaml"));
      if (!safe_name(name)) {
        respond(error_line("export: name \"" + name + "\" must be a plain file name (it is written under the state directory's exports/)"), true);
        return;
      }
      try {
        io::write_file_atomic(exports_dir(config_) / name, out);
      } catch (const std::exception& e) {
        respond(error_line(e.what()), true);
        return;
      }
      j["path"] = (exports_dir(config_) / name).string();
    }
    respond(j.dump(), true);
  } else if (cmd == "history") {
    json list = json::array();
    std::error_code ec;
    std::vector<std::string> names;
    for (const auto& e : std::filesystem::directory_iterator(history_dir(config_), ec)) {
      const std::string n = e.path().filename().string();
      if (!n.empty() && n[0] != '.') names.push_back(n);  // not a write in progress (.NAME.tmp.XXXXXX)
    }
    std::sort(names.begin(), names.end());
    for (const auto& n : names) list.push_back(n);
    respond(json{{"ok", true}, {"history", list}}.dump(), true);
  } else if (cmd == "pose") {
    enqueue([this, respond] {
      auto pr = std::make_shared<std::promise<robot::PoseResult>>();  // outlives a timed-out wait
      auto f = pr->get_future();
      robot_->async_read_pose([pr](const robot::PoseResult& r) { pr->set_value(r); });
      const auto r = wait(f, config_.robot.response_timeout * 4 + std::chrono::milliseconds(500));
      if (!r) return respond(error_line("pose: no reply from the robot driver"), true);
      if (!r->ok()) return respond(error_line("pose: " + r->error.message), true);
      respond(json{{"ok", true}, {"base_T_flange", pose_json(r->sample->base_T_flange)}, {"sequence", r->sample->sequence},
                   {"heartbeat", r->sample->heartbeat}}
                  .dump(),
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
    enqueue([this, respond, frame, dt, dr, speed] {
      auto pr = std::make_shared<std::promise<robot::PoseResult>>();  // outlives a timed-out wait
      auto f = pr->get_future();
      robot_->async_read_pose([pr](const robot::PoseResult& r) { pr->set_value(r); });
      const auto r = wait(f, std::chrono::milliseconds(2000));
      if (!r || !r->ok()) return respond(error_line("jog: cannot read the flange pose" + (r ? ": " + r->error.message : "")), true);
      core::Pose target = r->sample->base_T_flange;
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
      auto pm = std::make_shared<std::promise<robot::MoveResult>>();  // outlives a timed-out wait
      auto fm = pm->get_future();
      robot_->async_move({target, speed, config_.procedure.move_timeout}, [pm](const robot::MoveResult& m) { pm->set_value(m); });
      const auto m = wait(fm, config_.procedure.move_timeout + std::chrono::milliseconds(1000));
      if (!m) {
        auto ps = std::make_shared<std::promise<robot::Error>>();  // outlives a timed-out wait
        auto fs = ps->get_future();
        robot_->async_stop([ps](const robot::Error& e) { ps->set_value(e); });
        (void)wait(fs, std::chrono::milliseconds(1500));
        return respond(error_line("jog: move not completed in time (robot stopped)"), true);
      }
      if (!m->ok()) return respond(error_line("jog: " + m->error.message), true);
      respond(json{{"ok", true}, {"base_T_flange", pose_json(target)}}.dump(), true);
    });
  } else if (cmd == "grab") {
    if (calibrating_) return respond(error_line("grab: a calibration is running"), true);
    const std::string overlay = req.value("overlay", std::string());
    if (!overlay.empty() && !safe_name(overlay)) {
      return respond(error_line("grab: overlay \"" + overlay + "\" must be a plain file name (written under exports/)"), true);
    }
    enqueue([this, respond, overlay] {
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
          vision::write_overlay(img, d, exports_dir(config_) / overlay);
          j["overlay"] = (exports_dir(config_) / overlay).string();
        } catch (const std::exception& e) {
          j["overlay_error"] = e.what();
        }
      }
      respond(j.dump(), true);
    });
  } else if (cmd == "calibrate") {
    if (calibrating_.exchange(true)) return respond(error_line("calibrate: a calibration is already running"), true);
    abort_ = false;
    respond(json{{"event", "accepted"}}.dump(), false);
    enqueue([this, respond] {
      try {
        run_calibration(respond);
      } catch (const std::exception& e) {  // never leave the daemon "calibrating" for ever
        spdlog::error("calibration: {}", e.what());
        calibrating_ = false;
        broadcast(respond, json{{"event", "done"}, {"ok", false}, {"error", std::string("internal error: ") + e.what()}}.dump(), true);
      }
    });
  } else {
    respond(error_line("unknown cmd \"" + cmd + "\" (status, pose, jog, grab, calibrate, watch, abort, result, history, export, auth)"), true);
  }
}

void Service::run_calibration(const Responder& respond) {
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
  s.speed_m_s = config_.procedure.speed_m_s;
  s.move_timeout = config_.procedure.move_timeout;
  // A pose read waits behind the driver's transaction in progress and takes one or two of its own,
  // each bounded by robot.response_timeout_ms: the procedure gives it no less than four of them.
  s.read_timeout = std::max(s.read_timeout, 4 * config_.robot.response_timeout);
  s.settle = config_.procedure.settle;
  s.grab_timeout = config_.camera.grab_timeout;
  // A software-triggered frame is exposed after its trigger: no frame from the move can slip in.
  s.discard_first_frame = config_.camera.trigger != "software";
  s.min_views = config_.procedure.min_views;
  s.target_rotation_deg = config_.procedure.target_rotation_deg;
  s.target_translation_m = config_.procedure.target_translation_m;
  s.max_reprojection_rms_px = config_.procedure.max_reprojection_rms_px;
  s.max_leave_one_out_sigma = config_.procedure.max_leave_one_out_sigma;
  s.flange_translation_sigma_m = config_.robot.pose_sigma_m;
  s.flange_rotation_sigma_deg = config_.robot.pose_sigma_deg;
  procedure::CalibrationProcedure proc(*robot_, *camera_, detector_, s, [this, &respond](const procedure::Progress& p) {
    json e{{"event", "progress"}, {"stage", p.stage}, {"view", p.view}, {"views_planned", p.views_planned},
           {"views_used", p.views_used}, {"message", p.message}};
    if (p.flange_T_camera) {
      e["flange_T_camera"] = pose_json(*p.flange_T_camera);
      e["stddev"] = {{"rotation_deg", {p.stddev_rotation_deg.x(), p.stddev_rotation_deg.y(), p.stddev_rotation_deg.z()}},
                     {"translation_m", {p.stddev_translation_m.x(), p.stddev_translation_m.y(), p.stddev_translation_m.z()}}};
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_event_ = p.stage + (p.view ? " " + std::to_string(p.view) + "/" + std::to_string(p.views_planned) : std::string());
    }
    broadcast(respond, e.dump(), false);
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
    std::error_code ec;
    const std::string base = stamp;
    for (int n = 2; n < 1000 && (std::filesystem::exists(sessions_dir(config_) / stamp, ec) ||
                                 std::filesystem::exists(history_dir(config_) / (stamp + ".json"), ec));
         ++n) {
      stamp = base + "-" + std::to_string(n);
    }
  }
  // The recorded session is kept whatever happened (a failed run's partial session too).
  json done{{"event", "done"}, {"ok", out.ok}};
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
    const auto dir = sessions_dir(config_) / stamp;
    try {
      procedure::write_recorded_session(dir, out.session, out.images);
      done["session"] = dir.string();
    } catch (const std::exception& e) {
      // An incomplete session (a full disk, say) is removed: it could not be replayed, and it
      // would keep the disk full. The folder is this run's own (the stamp is new).
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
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
    broadcast(respond, done.dump(), true);
    return;
  }
  const std::string text = io::result_to_json(*out.result, out.context);
  try {
    io::write_file_atomic(history_dir(config_) / (stamp + ".json"), text);
    io::write_file_atomic(result_path(config_), text);  // the previous result stays until this rename
  } catch (const std::exception& e) {
    done["ok"] = false;
    done["error"] = std::string("cannot store the result: ") + e.what();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_error_ = done["error"].get<std::string>();
    }
    spdlog::error("{} (the previous result is kept)", done["error"].get<std::string>());
    broadcast(respond, done.dump(), true);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    last_error_.clear();
  }
  spdlog::info("calibration stored: rms {:.3f} px, {} views", out.result->reprojection_rms_px, out.result->views_used);
  done["result"] = json::parse(text);
  broadcast(respond, done.dump(), true);
}

void Service::broadcast(const Responder& respond, const std::string& line, bool last) {
  respond(line, last);
  // For watchers the stream never ends: a calibration's end reaches them as a progress line with
  // stage "done" (and the outcome).
  json j = json::parse(line);
  const std::string event = j.value("event", std::string());
  if (event == "done") {
    j["event"] = "progress";
    j["stage"] = "done";
    j["message"] = j.value("ok", false) ? "calibration stored" : "calibration failed: " + j.value("error", std::string());
    j.erase("result");
  } else if (event != "progress") {
    return;
  }
  std::vector<Responder> w;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    w = watchers_;
  }
  for (const auto& r : w) r(j.dump(), false);
}

}  // namespace handeye::service
