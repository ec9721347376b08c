// The kind of a failed command on the control protocol: handeyed's answer `{"ok": false, "kind":
// KIND, "error": MESSAGE}` (and a failed `done` event) names one, handeyectl chooses its exit status
// from it (cli/commands.hpp exit_status_of), never from the message. docs/daemon.md lists them.
#pragma once

#include <array>
#include <optional>
#include <string_view>
#include <utility>

namespace handeye::wire {

enum class ErrorKind {
  kBadRequest,        ///< not JSON, no or unknown "cmd", a field missing or out of its range
  kUnauthenticated,   ///< TCP without (or with a wrong) auth token
  kNotPermitted,      ///< the peer may not run the command (control.* permissions)
  kBusy,              ///< a calibration or check runs, the request queue or the watchers are full
  kStopping,          ///< handeyed is shutting down
  kTimedOut,          ///< the connection idled past control.idle_timeout_ms (closed)
  kNotFound,          ///< nothing to answer with: no calibration result stored
  kRefusedByLimits,   ///< a motion or plan outside the configured limits (nothing was sent)
  kRobotFailed,       ///< the robot or its link: fault, timeout, pose unreadable, never settled
  kCameraFailed,      ///< no frame, or the camera faulted
  kMaskNotFound,      ///< the start view: the mask not detected or no pose from it
  kTooFewViews,       ///< fewer views detected than the solve or the check needs
  kDegenerate,        ///< the solver refused the views (core::CalibrationError)
  kValidationFailed,  ///< solved, but the validation (RMS, leave-one-out) failed: nothing stored
  kDrifted,           ///< verify: the stored result no longer predicts the views
  kAborted,           ///< stopped by abort / stop (or the client's connection closing)
  kStorageFailed,     ///< the state directory: a result or file unreadable or not writable
  kInternal,          ///< a bug: an exception the command did not expect
};

inline constexpr std::array<std::pair<ErrorKind, std::string_view>, 18> kErrorKindNames{{
    {ErrorKind::kBadRequest, "bad_request"},
    {ErrorKind::kUnauthenticated, "unauthenticated"},
    {ErrorKind::kNotPermitted, "not_permitted"},
    {ErrorKind::kBusy, "busy"},
    {ErrorKind::kStopping, "stopping"},
    {ErrorKind::kTimedOut, "timed_out"},
    {ErrorKind::kNotFound, "not_found"},
    {ErrorKind::kRefusedByLimits, "refused_by_limits"},
    {ErrorKind::kRobotFailed, "robot_failed"},
    {ErrorKind::kCameraFailed, "camera_failed"},
    {ErrorKind::kMaskNotFound, "mask_not_found"},
    {ErrorKind::kTooFewViews, "too_few_views"},
    {ErrorKind::kDegenerate, "degenerate"},
    {ErrorKind::kValidationFailed, "validation_failed"},
    {ErrorKind::kDrifted, "drifted"},
    {ErrorKind::kAborted, "aborted"},
    {ErrorKind::kStorageFailed, "storage_failed"},
    {ErrorKind::kInternal, "internal"},
}};

/// The kind's name on the wire ("bad_request", ...).
constexpr std::string_view to_string(ErrorKind kind) {
  for (const auto& [k, name] : kErrorKindNames) {
    if (k == kind) return name;
  }
  return "internal";
}

/// The kind a wire name names; nullopt for a name this build does not know (a newer daemon).
constexpr std::optional<ErrorKind> error_kind_from_string(std::string_view name) {
  for (const auto& [k, n] : kErrorKindNames) {
    if (n == name) return k;
  }
  return std::nullopt;
}

}  // namespace handeye::wire
