// auth: a TCP peer proves the token (control.token_file) before anything else is served; the
// token is the permission to move the robot. On the Unix socket the peer's credentials decide.
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "../service_parts.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

void Service::cmd_auth(Call& call) {
  Peer& peer = call.peer;
  if (peer.transport != Peer::Transport::kTcp) {
    return call.respond(error_line(wire::ErrorKind::kBadRequest, "auth: only TCP peers authenticate; on the Unix socket the peer's credentials decide"), true);
  }
  const auto it = call.req.find("token");
  const bool has_token = it != call.req.end() && it->is_string();
  const bool right = has_token && !config_.control.token.empty() && constant_time_equal(config_.control.token, it->get<std::string>());
  if (!right) {
    peer.authenticated = false;
    peer.may_move = false;
    peer_log_.log(LogLimiter::Level::kWarn, source_of(peer),
                  "control: " + describe(peer) + " refused: " + (has_token ? "wrong token" : "auth without a token string") +
                      " (connection closed)");
    call.respond(error_line(wire::ErrorKind::kUnauthenticated, has_token ? "auth: wrong token (connection closed)" : "auth: needs a \"token\" string (connection closed)"), true);
    call.next = Next::kClose;
    return;
  }
  const bool already = peer.authenticated;
  peer.authenticated = true;
  peer.may_move = true;  // the token is the permission to move the robot
  if (!already) spdlog::info("control: {} authenticated", describe(peer));
  call.respond(encode(json{{"ok", true}, {"authenticated", true}, {"may_move", true}}), true);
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

}  // namespace handeye::service
