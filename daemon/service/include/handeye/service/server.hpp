// The control socket: JSON lines over a Unix stream socket, served on the daemon's event loop.
// The peer's credentials (SO_PEERCRED) decide whether it may move the robot. Optionally the same
// requests over TCP (control.tcp_port), whose peers must send the token first. Request size and the
// number of clients (per listener) are bounded. Boost.Asio stays in server.cpp.
#pragma once

#include <memory>

#include "handeye/service/service.hpp"

namespace handeye::service {

/// Runs the daemon: the control socket, signals (SIGTERM/SIGINT stop it cleanly), sd_notify
/// (READY once the robot link is up, STATUS lines, WATCHDOG pings while healthy). Returns the
/// process exit status.
int run_daemon(Service& service);

}  // namespace handeye::service
