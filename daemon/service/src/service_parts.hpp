// The parts of Service that its source files share (service.cpp, commands/*.cpp): a parsed
// request, an event, a command being handled and the command table's row, the state directory,
// and the encoding of every line a client receives.
#pragma once

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <cctype>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "handeye/io/files.hpp"
#include "handeye/service/service.hpp"
#include "handeye/wire/error_kind.hpp"

namespace handeye::service {

struct Service::Request {
  nlohmann::ordered_json body;
};

struct Service::Event {
  nlohmann::ordered_json body;
};

// Who wrote which file in exports/ since the daemon started, by source_of(peer).
struct Service::Exports {
  std::mutex mutex;
  std::map<std::string, std::set<std::string>> by_source;
};

/// One command being handled: what its handler reads, and what it tells the connection.
struct Service::Call {
  const std::string& cmd;             ///< the command's name ("abort" and "stop" share a handler)
  const nlohmann::ordered_json& req;  ///< the request object
  Peer& peer;                         ///< the connection's state (auth changes it)
  const Responder& respond;
  Next next = Next::kRead;            ///< what the connection does after it (auth may close it)
};

/// Who may run a command (docs/daemon.md, "Who may do what").
enum class Permission {
  kBeforeAuth,  ///< anyone, also a TCP peer that has not sent the token (auth itself)
  kRead,        ///< any peer the server accepted (TCP: after the token): answers, files, the camera
  kControl,     ///< any accepted peer too: abort and stop halt the robot, whoever asks
  kMove,        ///< root and control.group on the Unix socket, TCP peers with the token
};

/// What a command does while a calibration or a check holds the robot.
enum class DuringRun {
  kAllowed,  ///< answered as ever
  kRefused,  ///< refused at once: "CMD: a calibration is running"
  kClaims,   ///< it starts a run itself and claims the robot (claim_run says why not)
};

/// A row of the command table (commands/table.cpp).
struct Service::Command {
  const char* name;
  Permission permission;
  DuringRun during_run;
  void (Service::*handler)(Call&);
};

namespace wire {

// The protocol's error kinds (handeye/wire/error_kind.hpp), as the service's wire helpers name them.
using ::handeye::wire::ErrorKind;
using ::handeye::wire::to_string;

/// Every line a client or watcher receives is encoded here: bytes that are not UTF-8 (from a file,
/// a controller's reason, a peer's request) are replaced, never a reason to throw.
inline std::string encode(const nlohmann::ordered_json& j) {
  return j.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
}

/// {"ok": false, "kind": KIND, "error": MESSAGE} (wire/error_kind.hpp: the kinds)
inline std::string error_line(wire::ErrorKind kind, const std::string& message) {
  return encode(nlohmann::ordered_json{{"ok", false}, {"kind", std::string(wire::to_string(kind))}, {"error", message}});
}

/// A robot call's error as the answer's kind: stopped, refused by the driver's limits, busy, or a
/// failure of the robot or its link.
inline wire::ErrorKind kind_of(const robot::Error& e) {
  switch (e.code) {
    case robot::ErrorCode::kAborted: return wire::ErrorKind::kAborted;
    case robot::ErrorCode::kOutOfLimits: return wire::ErrorKind::kRefusedByLimits;
    case robot::ErrorCode::kBusy: return wire::ErrorKind::kBusy;
    default: return wire::ErrorKind::kRobotFailed;
  }
}

/// A calibration's or a check's failed step as the answer's kind (kSolved never fails: internal).
inline wire::ErrorKind kind_of(procedure::OutcomeStatus status) {
  using S = procedure::OutcomeStatus;
  switch (status) {
    case S::kAborted: return wire::ErrorKind::kAborted;
    case S::kRobotFault: return wire::ErrorKind::kRobotFailed;
    case S::kCameraFailed: return wire::ErrorKind::kCameraFailed;
    case S::kMaskNotFound: return wire::ErrorKind::kMaskNotFound;
    case S::kPlanRefused: return wire::ErrorKind::kRefusedByLimits;
    case S::kTooFewViews: return wire::ErrorKind::kTooFewViews;
    case S::kDegenerate: return wire::ErrorKind::kDegenerate;
    case S::kValidationFailed: return wire::ErrorKind::kValidationFailed;
    case S::kStoreFailed: return wire::ErrorKind::kStorageFailed;
    case S::kSolved: break;
  }
  return wire::ErrorKind::kInternal;
}

/// Marks a `done` event (or any answer being built) failed: "ok" false, its kind and message.
template <class Json>
void set_error(Json& j, wire::ErrorKind kind, const std::string& message) {
  j["ok"] = false;
  j["kind"] = std::string(wire::to_string(kind));
  j["error"] = message;
}

/// A plain file name for exports and overlays: letters, digits, '-', '_', '.', not starting with '.'.
inline bool safe_name(const std::string& s) {
  if (s.empty() || s.size() > 100 || s[0] == '.') return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) return false;
  }
  return true;
}

/// Most a stored result may hold when read back (a result is a few kilobytes).
inline constexpr std::size_t kMaxStoredResultBytes = 16u << 20;

}  // namespace wire

// The state directory and its subdirectories, opened once at start, never through a link; every
// file the service reads or writes there goes through these (io::ConfinedDir). Directories get
// 0750 (the group reads results, nobody else anything; nobody but the service creates, renames
// or removes an entry, so nobody else can plant a link); one found more open is tightened.
struct Service::StateDirs {
  io::ConfinedDir root, history, sessions, exports;

  static io::ConfinedDir tightened(io::ConfinedDir d) {
    const unsigned mode = d.mode();
    if ((mode & 0027) != 0) {
      d.set_mode(mode & 0750);
      spdlog::warn("{}: mode {:04o} let the group write or others in: set to {:04o}", d.path().string(), mode, mode & 0750);
    }
    return d;
  }
  static std::unique_ptr<StateDirs> open(const std::filesystem::path& state_dir) {
    try {
      if (state_dir.has_parent_path()) std::filesystem::create_directories(state_dir.parent_path());
      io::ConfinedDir root = tightened(io::ConfinedDir::open(state_dir, true, 0750));
      io::ConfinedDir history = tightened(root.subdir("history", true, 0750));
      io::ConfinedDir sessions = tightened(root.subdir("sessions", true, 0750));
      io::ConfinedDir exports = tightened(root.subdir("exports", true, 0750));
      return std::make_unique<StateDirs>(StateDirs{std::move(root), std::move(history), std::move(sessions), std::move(exports)});
    } catch (const std::exception& e) {
      throw StateDirError(std::string("storage.state_dir: ") + e.what());
    }
  }
};

}  // namespace handeye::service
