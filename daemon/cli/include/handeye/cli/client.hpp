// handeyectl's client side: one JSON request line to handeyed's control socket, the response
// lines back. A line is the final one of its request unless its "event" is "accepted" or
// "progress" (docs/daemon.md).
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>

namespace handeye::cli {

struct ClientOptions {
  std::filesystem::path socket = "/run/handeye/control.sock";
  /// "HOST:PORT" ("[::1]:PORT" for IPv6): handeyed's TCP listener instead of the socket.
  std::string tcp;
  std::filesystem::path token_file;  ///< with tcp: its first line is sent as {"cmd": "auth"}
  std::chrono::milliseconds timeout{60000};  ///< without any line from the daemon
  /// For a request that moves the robot: SIGINT and SIGTERM (Ctrl-C) send {"cmd": "abort"} on the
  /// same connection, and the answers to both are awaited (at most 10 s; a second signal leaves
  /// at once). The exit status is then 128 + the signal.
  bool abort_on_interrupt = false;
  /// Return once the "accepted" event came (a detached calibration).
  bool until_accepted = false;
};

/// Sends `request` (one JSON object) and calls on_line for every response line, the final one
/// last; over TCP, authenticates first. Returns 0 if the final line has "ok": true, else the
/// status of its "kind" (exit_status_of, commands.hpp; 1 for a line naming no known kind),
/// 69 (EX_UNAVAILABLE) if the daemon cannot be reached or goes silent, 66 (EX_NOINPUT) if the token
/// file cannot be read, 77 (EX_NOPERM) if the daemon refused the token, 64 for a malformed --tcp,
/// 128 + N when signal N interrupted it (abort_on_interrupt); messages on err.
int request(const ClientOptions& options, const std::string& request_json,
            const std::function<void(const std::string& line)>& on_line, std::ostream& err);

/// Human-readable rendering of a response or progress line (the --json flag prints raw lines).
std::string describe_line(const std::string& line);

/// `handeyectl compare RESULT TRUTH`: the result next to the ground truth.
int run_compare(const std::filesystem::path& result, const std::filesystem::path& truth, std::ostream& out,
                std::ostream& err);

}  // namespace handeye::cli
