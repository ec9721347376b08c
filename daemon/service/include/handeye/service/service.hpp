// handeyed's logic, free of the event loop's types: requests in, responses and events out.
//
// Requests are JSON objects, one per line (docs/daemon.md lists them). handle() answers at once
// what needs no hardware (status, abort, result, history, export) and queues the rest (pose, jog,
// grab, calibrate) on the service's one worker thread, so that nothing waits on the robot or the
// camera on the caller's thread. Responses and events go to the Responder, from either thread.
// Requests that move the robot (jog, calibrate) are allowed to root and to the configured group.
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
  int uid = -1;
  int gid = -1;
  std::vector<int> groups;  ///< supplementary groups
  bool may_move = false;    ///< set by the server from uid, gid and the configured group
};

/// Sends one JSON line to the requesting client; `last` ends that request's stream.
using Responder = std::function<void(const std::string& json_line, bool last)>;

class Service {
 public:
  Service(Config config, std::unique_ptr<robot::Robot> robot, std::unique_ptr<camera::Camera> camera,
          procedure::Detector detector);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  /// One request line from a client.
  void handle(const std::string& line, const Peer& peer, Responder respond);

  /// Aborts a calibration in progress and stops the robot; waits (bounded) for the worker.
  void shutdown();

  /// True while the robot link is up and the worker is alive (the watchdog pings only then).
  [[nodiscard]] bool healthy() const;
  /// One line for systemd's STATUS=.
  [[nodiscard]] std::string status_line() const;
  [[nodiscard]] bool calibrating() const { return calibrating_.load(); }

  const Config& config() const { return config_; }

 private:
  void handle_request(const std::string& line, const Peer& peer, const Responder& respond);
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
