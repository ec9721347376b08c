// handeyed's logic, free of the event loop's types: requests in, responses and events out.
//
// Requests are JSON objects, one per line (docs/daemon.md lists them). handle() answers at once
// what needs no hardware (status, abort, result, history, export) and queues the rest (pose, jog,
// grab, calibrate) on the service's one worker thread, so that nothing waits on the robot or the
// camera on the caller's thread. Responses and events go to the Responder, from either thread.
// Requests that move the robot (jog, calibrate) are allowed to root and to the configured group on
// the Unix socket, and to TCP peers that sent the token. A TCP peer's first request must be
// {"cmd": "auth", "token": "..."}: until then every request is refused, and a wrong token ends the
// connection (handle() says so).
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "handeye/camera/camera.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/robot/robot.hpp"
#include "handeye/service/config.hpp"

namespace handeye::service {

struct Peer {
  enum class Transport { kUnix, kTcp };
  Transport transport = Transport::kUnix;
  int uid = -1;             ///< Unix socket: SO_PEERCRED; TCP: -1
  int gid = -1;
  std::vector<int> groups;  ///< supplementary groups
  bool may_move = false;    ///< Unix: set by the server from uid, gid and the group; TCP: after auth
  bool authenticated = false;  ///< TCP: the token was sent (handle() sets it)
  std::string address;      ///< TCP: "ADDRESS:PORT" of the peer
};

/// How a peer is named in logs and messages: "uid 1000" or "tcp 127.0.0.1:41234".
std::string describe(const Peer& peer);

/// Compares a secret with a candidate in time that depends only on the candidate's length.
bool constant_time_equal(const std::string& secret, const std::string& candidate);

/// Sends one JSON line to the requesting client; `last` ends that request's stream.
using Responder = std::function<void(const std::string& json_line, bool last)>;

/// What the connection does after a request line.
enum class Next {
  kRead,   ///< read the next request
  kClose,  ///< the answer just sent is the last: close once it is written (a wrong token)
};

class Service {
 public:
  Service(Config config, std::unique_ptr<robot::Robot> robot, std::unique_ptr<camera::Camera> camera,
          procedure::Detector detector);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  /// One request line from a client. `peer` is the connection's state (an auth request
  /// authenticates a TCP peer). Never throws: a malformed request is answered with an error line.
  Next handle(const std::string& line, Peer& peer, Responder respond);

  /// Aborts a calibration in progress and stops the robot; waits (bounded) for the worker.
  void shutdown();

  /// True while the robot link is up and the worker is alive (the watchdog pings only then).
  [[nodiscard]] bool healthy() const;
  /// One line for systemd's STATUS=.
  [[nodiscard]] std::string status_line() const;
  [[nodiscard]] bool calibrating() const { return calibrating_.load(); }

  const Config& config() const { return config_; }

 private:
  struct Request;  ///< a parsed request (service.cpp)
  Next handle_request(const std::string& line, Peer& peer, const Responder& respond);
  void handle_command(const std::string& cmd, const Request& request, const Responder& respond);
  void enqueue(std::function<void()> job);
  void worker_loop();
  std::string status_json() const;
  void run_calibration(const Responder& respond);
  void store_result(const procedure::Outcome& out, std::uint64_t incomplete_frames, const Responder& respond);
  /// Removes the temporary files of interrupted writes from the state directory (at start).
  void remove_stale_temporaries();
  /// Sends an event line to the requesting client and to every watcher.
  void broadcast(const Responder& respond, const std::string& line, bool last);

  Config config_;
  std::unique_ptr<robot::Robot> robot_;
  std::unique_ptr<camera::Camera> camera_;
  procedure::Detector detector_;

  std::atomic<bool> calibrating_{false};
  std::atomic<bool> abort_{false};
  std::atomic<bool> stopping_{false};
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> jobs_;
  std::vector<Responder> watchers_;  ///< clients that asked to watch every calibration
  std::string last_error_;
  std::string last_event_;
  std::thread worker_;
};

/// Where results live under the state directory.
std::filesystem::path result_path(const Config& c);      ///< state_dir/result.json
std::filesystem::path history_dir(const Config& c);      ///< state_dir/history
std::filesystem::path sessions_dir(const Config& c);     ///< state_dir/sessions
std::filesystem::path exports_dir(const Config& c);      ///< state_dir/exports

}  // namespace handeye::service
