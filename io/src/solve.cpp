#include "handeye/io/solve.hpp"

#include <algorithm>
#include <sstream>

namespace handeye::io {

std::string_view to_string(SolveStatus status) {
  switch (status) {
    case SolveStatus::kSolved: return "solved";
    case SolveStatus::kNoViews: return "no_views";
    case SolveStatus::kDegenerate: return "degenerate";
    case SolveStatus::kValidationFailed: return "validation_failed";
  }
  return "unknown";
}

namespace {

// The sentence for a leave-one-out check that failed: which view the result rests on, and how.
std::string rests_on(const core::LeaveOneOut& loo, double limit_sigma, const std::vector<int>& session_index) {
  const auto& w = *std::find_if(loo.views.begin(), loo.views.end(), [&](const core::LeaveOneOutView& v) { return v.view == loo.worst_view; });
  const int view = w.view >= 0 && w.view < static_cast<int>(session_index.size()) ? session_index[static_cast<std::size_t>(w.view)] : w.view;
  std::ostringstream m;
  m.precision(3);
  m << "validation failed: the result rests on recorded view " << view << ": ";
  if (!w.refused.empty()) {
    m << "without it the calibration is refused (" << w.refused << ")";
  } else {
    m << "without it flange_T_camera moves by " << w.normalised << " standard deviations (" << w.rotation_deg << " deg, "
      << w.translation_m * 1e3 << " mm; the limit is " << limit_sigma << ")";
  }
  return m.str();
}

}  // namespace

SolveOutcome solve_and_validate(const Recording& recording, const ViewDetector& detector, const SolveOptions& options) {
  SolveOutcome out;
  SessionProblem sp = session_problem(recording, detector);
  out.context = std::move(sp.context);
  if (sp.problem.views.empty()) {
    out.status = SolveStatus::kNoViews;
    out.message = "views: no view has usable points";
    return out;
  }
  // The recording's given values, where the options give none (a replay holds what the run held).
  core::CalibrationOptions calibration = options.calibration;
  for (std::size_t i = 0; i < 3; ++i) {
    if (!calibration.given_flange_translation_m[i]) calibration.given_flange_translation_m[i] = recording.given_flange_translation_m[i];
  }
  try {
    out.result = core::calibrate(sp.problem, calibration);
  } catch (const core::CalibrationError& e) {
    out.status = SolveStatus::kDegenerate;
    out.message = std::string("calibration refused: ") + e.what();
    return out;
  }
  const core::CalibrationResult& r = *out.result;
  out.status = SolveStatus::kSolved;
  if (options.max_reprojection_rms_px > 0 && r.reprojection_rms_px > options.max_reprojection_rms_px) {
    out.status = SolveStatus::kValidationFailed;
    out.message = "validation failed: reprojection RMS " + std::to_string(r.reprojection_rms_px) + " px exceeds " +
                  std::to_string(options.max_reprojection_rms_px) + " px";
    return out;
  }
  if (!options.leave_one_out || !calibration.refine || r.views_used < 4) return out;
  out.context.leave_one_out = core::leave_one_out(sp.problem, r, calibration);
  const core::LeaveOneOut& loo = *out.context.leave_one_out;
  if (options.max_leave_one_out_sigma > 0 && loo.max_normalised > options.max_leave_one_out_sigma) {
    out.status = SolveStatus::kValidationFailed;
    out.message = rests_on(loo, options.max_leave_one_out_sigma, out.context.session_index);
  }
  return out;
}

}  // namespace handeye::io
