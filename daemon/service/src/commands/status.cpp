// status: the daemon's state, the robot link, the camera, the stored result, the last check.
// watch: every calibration's events, whoever started it, until the client closes.
#include <nlohmann/json.hpp>

#include <algorithm>

#include "../service_parts.hpp"
#include "handeye/io/result_json.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

namespace {

constexpr std::size_t kMaxWatchers = 256;

}  // namespace

void Service::cmd_status(Call& call) {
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
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!last_error_.empty()) j["last_error"] = last_error_;
    if (last_check_) j["last_check"] = io::check_record_json(*last_check_);
    if (!check_history_error_.empty()) j["check_history_error"] = check_history_error_;
    if (!since_previous_.empty()) j["since_previous"] = since_previous_;
  }
  call.respond(encode(j), true);
}

void Service::cmd_watch(Call& call) {
  // Every calibration's events, whoever started it, until the client closes (client_closed()
  // ends the watch with its final line). A second watch on a connection replaces the first.
  const Peer& peer = call.peer;
  std::optional<Responder> replaced;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = std::find_if(watchers_.begin(), watchers_.end(), [&](const Watcher& w) { return peer.connection != 0 && w.connection == peer.connection; });
    if (it != watchers_.end()) {
      replaced = it->respond;
      watchers_.erase(it);
    } else if (watchers_.size() >= kMaxWatchers) {
      return call.respond(error_line(wire::ErrorKind::kBusy, "watch: " + std::to_string(kMaxWatchers) + " clients are watching already"), true);
    }
    watchers_.push_back({peer.connection, call.respond});
  }
  if (replaced) (*replaced)(encode(json{{"ok", true}, {"watching", false}, {"reason", "replaced by a new watch"}}), true);
  call.respond(encode(json{{"event", "accepted"}, {"watching", true}}), false);
}

}  // namespace handeye::service
