// Solve and validate: the one step from a Recording (session.hpp) to a calibration result that
// the daemon stores, `handeyectl solve` prints and the benchmarks report. It converts the
// recording with session_problem, solves with core::calibrate, then validates: the reprojection
// RMS against a limit, and leave-one-view-out (core::leave_one_out: the stability check and the
// jackknife) against a limit in standard deviations.
//
// It lives in io because io is the lowest room that knows both the recording and the solver; it
// writes no file. The outcome is typed: a status, the result and its context (with the
// leave-one-out figures, the validation's evidence), and a sentence for the operator.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "handeye/core/calibrate.hpp"
#include "handeye/io/session.hpp"

namespace handeye::io {

struct SolveOptions {
  core::CalibrationOptions calibration;
  /// Leave-one-view-out is computed when on, the solve refined and used 4 views or more (fewer
  /// leave too little to compare); its figures go into the context (validation.leave_one_out).
  bool leave_one_out = true;
  /// Validation: a larger reprojection RMS fails the solve (0: not checked).
  double max_reprojection_rms_px = 0.0;
  /// Validation: leaving out any one view may move flange_T_camera by at most this many of its
  /// standard deviations on any axis (0: not checked).
  double max_leave_one_out_sigma = 0.0;
};

enum class SolveStatus {
  kSolved,            ///< solved and, where asked, validated
  kNoViews,           ///< no view has usable points (none recorded, or none detected)
  kDegenerate,        ///< core::calibrate refused the views (CalibrationError)
  kValidationFailed,  ///< solved, but the RMS or the leave-one-out check failed (`result` holds it)
};
/// "solved", "no_views", "degenerate", "validation_failed".
std::string_view to_string(SolveStatus status);

struct SolveOutcome {
  SolveStatus status = SolveStatus::kNoViews;
  /// The solution: set when solved, and when validation failed (what failed it).
  std::optional<core::CalibrationResult> result;
  /// Session indices of the solver's views, the views rejected before the solve with reasons, the
  /// image size, and the leave-one-out figures when computed.
  ResultContext context;
  /// Empty when solved; otherwise what failed, for the operator ("calibration refused: ...",
  /// "validation failed: ...", "views: no view has usable points").
  std::string message;
};

/// Converts, solves and validates; never throws for bad data (the status says it). `detector`
/// finds the mask in views that hold only an image (empty: such views are rejected). The
/// recording's given translation (Recording::given_flange_translation_m) is held where
/// options.calibration.given_flange_translation_m gives no value for that component.
SolveOutcome solve_and_validate(const Recording& recording, const ViewDetector& detector, const SolveOptions& options);

}  // namespace handeye::io
