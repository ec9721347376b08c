// The command table: every command the service answers, who may run it, what it does while a
// calibration or a check holds the robot, and its handler; and the way a request line reaches it
// (parsed, the TCP token first, the permission, the run rule). docs/daemon.md lists the commands.
#include <nlohmann/json.hpp>

#include <algorithm>

#include "../service_parts.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::error_line;

const std::vector<Service::Command>& Service::commands() {
  // In the order the unknown-command error lists them.
  static const std::vector<Command> table{
      {"status", Permission::kRead, DuringRun::kAllowed, &Service::cmd_status},
      {"pose", Permission::kRead, DuringRun::kAllowed, &Service::cmd_pose},
      {"jog", Permission::kMove, DuringRun::kRefused, &Service::cmd_jog},
      {"grab", Permission::kRead, DuringRun::kRefused, &Service::cmd_grab},
      {"calibrate", Permission::kMove, DuringRun::kClaims, &Service::cmd_calibrate},
      {"verify", Permission::kMove, DuringRun::kClaims, &Service::cmd_verify},
      {"watch", Permission::kRead, DuringRun::kAllowed, &Service::cmd_watch},
      {"abort", Permission::kControl, DuringRun::kAllowed, &Service::cmd_halt},
      {"stop", Permission::kControl, DuringRun::kAllowed, &Service::cmd_halt},
      {"result", Permission::kRead, DuringRun::kAllowed, &Service::cmd_stored},
      {"history", Permission::kRead, DuringRun::kAllowed, &Service::cmd_history},
      {"export", Permission::kRead, DuringRun::kAllowed, &Service::cmd_stored},
      {"auth", Permission::kBeforeAuth, DuringRun::kAllowed, &Service::cmd_auth},
  };
  return table;
}

const Service::Command* Service::find_command(const std::string& cmd) {
  const auto& table = commands();
  const auto it = std::find_if(table.begin(), table.end(), [&](const Command& c) { return cmd == c.name; });
  return it == table.end() ? nullptr : &*it;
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
  const Command* row = has_cmd ? find_command(req["cmd"].get<std::string>()) : nullptr;
  // A TCP peer proves the token before anything else is served.
  if (peer.transport == Peer::Transport::kTcp && !peer.authenticated && !(row && row->permission == Permission::kBeforeAuth)) {
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer), "control: " + describe(peer) + ": request before auth refused");
    respond(error_line(wire::ErrorKind::kUnauthenticated, "not authenticated: on TCP the first request must be {\"cmd\": \"auth\", \"token\": \"...\"} "
                       "(control.token_file holds the token)"),
            true);
    return Next::kRead;
  }
  if (!parse_error.empty()) {
    respond(error_line(wire::ErrorKind::kBadRequest, "request is not valid JSON: " + parse_error), true);
    return Next::kRead;
  }
  if (!has_cmd) {
    respond(error_line(wire::ErrorKind::kBadRequest, "request needs a \"cmd\" string"), true);
    return Next::kRead;
  }
  const std::string cmd = req["cmd"];
  return dispatch(cmd, Request{std::move(req)}, peer, respond);
}

Next Service::dispatch(const std::string& cmd, const Request& request, Peer& peer, const Responder& respond) {
  const Command* row = find_command(cmd);
  if (!row) {
    std::string known;
    for (const Command& c : commands()) known += (known.empty() ? "" : ", ") + std::string(c.name);
    respond(error_line(wire::ErrorKind::kBadRequest, "unknown cmd \"" + cmd + "\" (" + known + ")"), true);
    return Next::kRead;
  }
  if (row->permission == Permission::kMove && !peer.may_move) {
    const std::string who = config_.control.group.empty()
                                ? std::string("only root may move the robot (control.group is not set)")
                                : "only root and the group \"" + config_.control.group + "\" may move the robot";
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer),
                  "control: " + cmd + " refused to " + describe(peer) + " (gid " + std::to_string(peer.gid) + "): " + who);
    respond(error_line(wire::ErrorKind::kNotPermitted, cmd + ": not permitted: " + who + " (peer " + describe(peer) + ")"), true);
    return Next::kRead;
  }
  if (row->during_run == DuringRun::kRefused && calibrating_) {
    respond(error_line(wire::ErrorKind::kBusy, cmd + ": a calibration is running"), true);
    return Next::kRead;
  }
  Call call{cmd, request.body, peer, respond};
  (this->*row->handler)(call);
  return call.next;
}

Service::Claim Service::claim_run(const std::string& cmd, bool check, std::uint64_t owner, bool detached) {
  if (calibrating_.exchange(true)) {
    if (check) return {verifying_ ? cmd + ": a check is already running" : cmd + ": a calibration is running"};
    return {verifying_ ? cmd + ": a check (verify) is running" : cmd + ": a calibration is already running"};
  }
  verifying_ = check;
  abort_ = false;
  const MotionGate::Ticket ticket = gate_.ticket();
  std::lock_guard<std::mutex> lock(mutex_);
  calibration_owner_ = owner;
  calibration_detached_ = detached;
  calibration_ticket_ = ticket;
  return {{}, ticket};
}

}  // namespace handeye::service
