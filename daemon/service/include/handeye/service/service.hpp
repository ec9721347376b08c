// handeyed's logic, free of the event loop's types: requests in, responses and events out.
//
// Requests are JSON objects, one per line (docs/daemon.md lists them). handle() answers at once
// what needs no hardware (status, abort, stop, result, history, export) and queues the rest (pose,
// jog, grab, calibrate, verify) on the service's one worker thread, so that nothing waits on the robot or
// the camera on the caller's thread. Responses and events go to the Responder, from either thread.
// Every request gets exactly one final line, whatever happens to it (answered, refused, dropped by
// an abort, or ended because its client closed); every line is encoded so that nothing a file or
// a peer holds can make encoding fail.
//
// A check of the stored result (verify, commands/verify.cpp) runs as a calibration does: one at a time,
// in place of a calibration, aborted by abort, stop and its client closing; each check is appended
// to state_dir/checks.jsonl (io/check_history.hpp) and reported by status and the STATUS line.
//
// Requests that move the robot (jog, calibrate, verify) are allowed to root and to the configured group on
// the Unix socket, and to TCP peers that sent the token. A TCP peer's first request must be
// {"cmd": "auth", "token": "..."}: until then every request is refused, and a wrong token ends the
// connection (handle() says so). Every motion passes the MotionGate: abort and stop halt whatever
// moves and drop the queued jogs; motion requested before a stop is never sent after it.
//
// Every file the service writes goes through the state directory's io::ConfinedDir (no link is
// followed below it); exports are bounded per peer and as a whole (storage.export_*).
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
#include "handeye/io/check_history.hpp"
#include "handeye/procedure/check.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/robot/blocking.hpp"
#include "handeye/robot/robot.hpp"
#include "handeye/service/config.hpp"
#include "handeye/service/log_limiter.hpp"
#include "handeye/service/motion_gate.hpp"
#include "handeye/wire/error_kind.hpp"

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
  std::uint64_t connection = 0;  ///< the server's number for the connection (0: none)
};

/// How a peer is named in logs and messages: "uid 1000" or "tcp 127.0.0.1:41234".
std::string describe(const Peer& peer);
/// Who a peer is for export quotas and log limits: "uid 1000", or "tcp 127.0.0.1" (without the
/// port: a reconnecting client is the same source).
std::string source_of(const Peer& peer);

/// Compares a secret with a candidate in time that depends only on the candidate's length.
bool constant_time_equal(const std::string& secret, const std::string& candidate);

/// The state directory cannot be used (a link or a file where a directory should be, no
/// permission): handeyed stops with exit status 73, and restarting would not help.
class StateDirError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Sends one JSON line to the requesting client; `last` ends that request's stream.
using Responder = std::function<void(const std::string& json_line, bool last)>;

/// What the connection does after a request line.
enum class Next {
  kRead,   ///< read the next request
  kClose,  ///< the answer just sent is the last: close once it is written (a wrong token)
};

class Service {
 public:
  /// Opens the state directory (StateDirError when it cannot be used) and starts the worker.
  Service(Config config, std::unique_ptr<robot::Robot> robot, std::unique_ptr<camera::Camera> camera,
          procedure::Detector detector);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  /// One request line from a client. `peer` is the connection's state (an auth request
  /// authenticates a TCP peer). Never throws: a malformed request is answered with an error line.
  Next handle(const std::string& line, Peer& peer, Responder respond);

  /// The client has sent its last request: it closed the connection or only its sending side
  /// (EOF). It can no longer abort what it started, so its jog is stopped, its queued jogs are
  /// dropped, its calibration is aborted unless it was started with "detach": true, and its watch
  /// ends (each with its final line); its other queued requests (pose, grab) are still answered.
  void client_closed(const Peer& peer);

  /// Aborts a calibration in progress, stops the robot, answers every queued request; waits
  /// (bounded) for the worker.
  void shutdown();

  /// The log of what peers cause (shared with the server); the daemon's tick flushes it.
  LogLimiter& peer_log() { return peer_log_; }

  /// True while the robot link is up and the worker is alive (the watchdog pings only then).
  [[nodiscard]] bool healthy() const;
  /// One line for systemd's STATUS=.
  [[nodiscard]] std::string status_line() const;
  [[nodiscard]] bool calibrating() const { return calibrating_.load(); }

  const Config& config() const { return config_; }

 private:
  struct Request;    ///< a parsed request (service_parts.hpp)
  struct Event;      ///< an event line before it is encoded (service_parts.hpp)
  struct StateDirs;  ///< the state directory and its subdirectories, opened once (service_parts.hpp)
  struct Exports;    ///< who wrote which export, for the quotas (service_parts.hpp)
  struct Call;       ///< one command being handled: its request, peer and responder (service_parts.hpp)
  struct Command;    ///< a row of the command table: name, permission, run rule, handler (service_parts.hpp)
  /// The command table (commands/table.cpp): every command the service answers, one row each.
  static const std::vector<Command>& commands();
  static const Command* find_command(const std::string& cmd);  ///< nullptr: no such command
  /// A request waiting for the worker.
  struct Job {
    std::uint64_t owner = 0;  ///< the connection that asked
    enum class Kind { kOther, kJog, kCalibration };
    Kind kind = Kind::kOther;  ///< jogs and calibrations move: dropped by abort, stop and their client closing
    bool detached = false;    ///< a calibration started with "detach": its client may close
    MotionGate::Ticket ticket = 0;  ///< a motion's ticket (0: none)
    std::function<void()> run;
    std::function<void(::handeye::wire::ErrorKind kind, const std::string& why)> drop;  ///< answers it when it will not run
  };
  Next handle_request(const std::string& line, Peer& peer, const Responder& respond);
  /// Finds `cmd` in the table, applies its permission and run rule, and calls its handler.
  Next dispatch(const std::string& cmd, const Request& request, Peer& peer, const Responder& respond);
  // The handlers, one per command (or pair of commands sharing one): commands/*.cpp.
  void cmd_auth(Call& call);       ///< commands/access.cpp
  void cmd_status(Call& call);     ///< commands/status.cpp
  void cmd_watch(Call& call);      ///< commands/status.cpp
  void cmd_history(Call& call);    ///< commands/stored.cpp
  void cmd_stored(Call& call);     ///< result and export: commands/stored.cpp
  void cmd_pose(Call& call);       ///< commands/motion.cpp
  void cmd_jog(Call& call);        ///< commands/motion.cpp
  void cmd_halt(Call& call);       ///< abort and stop: commands/motion.cpp
  void cmd_grab(Call& call);       ///< commands/grab.cpp
  void cmd_calibrate(Call& call);  ///< commands/calibrate.cpp
  void cmd_verify(Call& call);     ///< commands/verify.cpp
  /// Claims the robot for a calibration or a check (one at a time) for the connection `owner`
  /// (`detached`: its closing does not abort it): the run's motion ticket, or why not in `refused`
  /// ("calibrate: a check (verify) is running").
  struct Claim {
    std::string refused;
    MotionGate::Ticket ticket = 0;
  };
  Claim claim_run(const std::string& cmd, bool check, std::uint64_t owner, bool detached);
  /// The daemon's values of the blocking-call rule (robot/blocking.hpp): reads and stops wait four
  /// robot.response_timeout_ms, a move its travel + procedure.settle_ms + 2 s, at most
  /// procedure.move_timeout_ms.
  [[nodiscard]] robot::WaitRule wait_rule() const;
  void run_jog(MotionGate::Ticket ticket, const Responder& respond, const std::string& frame, const Eigen::Vector3d& dt,
               const Eigen::Vector3d& dr, double speed);
  void run_grab(const std::string& source, const Responder& respond, const std::string& overlay);
  /// Writes exports/NAME for `source` within the quotas; throws std::runtime_error saying which
  /// bound it would pass.
  void write_export(const std::string& source, const std::string& name, const std::string& data);
  /// Queues a job; false when refused (past control.max_queued_requests for its client, or
  /// stopping), the refusal sent to `respond` as its final line.
  bool enqueue(Job job, const Responder& respond);
  /// Removes the queued jobs `which` selects and answers each with `why`; returns how many.
  int drop_jobs(const std::function<bool(const Job&)>& which, ::handeye::wire::ErrorKind kind, const std::string& why);
  void worker_loop();
  void run_calibration(const Responder& respond, MotionGate::Ticket ticket);
  /// The procedure's settings from the configuration (calibration and check).
  [[nodiscard]] procedure::ProcedureSettings procedure_settings() const;
  // verify (commands/verify.cpp): queued like a calibration, run on the worker, recorded.
  void run_check_job(const Responder& respond, MotionGate::Ticket ticket, int views);
  /// Appends one record to checks.jsonl (atomically: the whole file replaced) and keeps it as the
  /// last check; a write that fails is logged and reported in the answer, the result untouched.
  std::string record_check(const io::CheckRecord& record);
  /// Reads the last check and the stored result's comparison with its predecessor (at start).
  void load_check_state();
  /// The history stamp of the stored result (the newest history/STAMP.json with its bytes); "" if none.
  [[nodiscard]] std::string stamp_of_stored(const std::string& result_text) const;
  /// A new result compared with the stored result it replaces, and that one's history stamp;
  /// nullopt when none is stored or it cannot be read (logged: no reason to lose the new result).
  struct Comparison {
    core::ResultComparison change;
    std::string previous_stamp;
  };
  [[nodiscard]] std::optional<Comparison> compare_with_stored(const core::CalibrationResult& result) const;
  /// A history stamp (the time, UTC) that no stored session or result has yet.
  [[nodiscard]] std::string fresh_stamp() const;
  void store_result(const procedure::Outcome& out, std::uint64_t incomplete_frames, const Responder& respond);
  /// Removes the temporary files of interrupted writes from the state directory (at start).
  void remove_stale_temporaries();
  /// Sends an event line to the requesting client and to every watcher.
  void broadcast(const Responder& respond, const Event& event, bool last);

  Config config_;
  std::unique_ptr<robot::Robot> robot_;
  std::unique_ptr<camera::Camera> camera_;
  procedure::Detector detector_;
  std::unique_ptr<StateDirs> dirs_;
  std::unique_ptr<Exports> exports_;
  MotionGate gate_;
  LogLimiter peer_log_;

  std::atomic<bool> calibrating_{false};  ///< a calibration or a check holds the robot
  std::atomic<bool> verifying_{false};    ///< ... and it is a check
  std::atomic<bool> abort_{false};
  std::atomic<bool> stopping_{false};
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Job> jobs_;
  std::uint64_t running_owner_ = 0;  ///< the job on the worker: whose, what, its ticket
  Job::Kind running_kind_ = Job::Kind::kOther;
  MotionGate::Ticket running_ticket_ = 0;
  std::uint64_t calibration_owner_ = 0;
  bool calibration_detached_ = false;
  MotionGate::Ticket calibration_ticket_ = 0;
  struct Watcher {
    std::uint64_t connection;
    Responder respond;
  };
  std::vector<Watcher> watchers_;  ///< clients that asked to watch every calibration
  std::string last_error_;
  std::string last_event_;
  std::optional<io::CheckRecord> last_check_;  ///< the newest line of checks.jsonl
  std::string check_history_error_;            ///< checks.jsonl cannot be read: why (named)
  std::string since_previous_;                 ///< the stored result's since_previous sentence
  std::thread worker_;
};

/// Where results live under the state directory.
std::filesystem::path result_path(const Config& c);      ///< state_dir/result.json
std::filesystem::path history_dir(const Config& c);      ///< state_dir/history
std::filesystem::path sessions_dir(const Config& c);     ///< state_dir/sessions
std::filesystem::path exports_dir(const Config& c);      ///< state_dir/exports

}  // namespace handeye::service
