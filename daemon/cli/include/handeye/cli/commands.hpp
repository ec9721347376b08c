// handeyectl's offline commands as functions (the program's main only parses the command line),
// so that tests run them in-process.
#pragma once

#include <filesystem>
#include <functional>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "handeye/core/problem.hpp"
#include "handeye/io/export.hpp"
#include "handeye/io/session.hpp"
#include "handeye/wire/error_kind.hpp"

namespace handeye::cli {

/// Exit statuses (sysexits.h).
enum ExitStatus : int {
  kExitOk = 0,
  kExitFailed = 1,      ///< handeyed answered: the command failed in the cell (the robot, the camera, the limits, ...)
  kExitUsage = 64,      ///< EX_USAGE
  kExitDataError = 65,  ///< EX_DATAERR: malformed or degenerate input
  kExitNoInput = 66,    ///< EX_NOINPUT: a file cannot be read
  kExitUnavailable = 69,  ///< EX_UNAVAILABLE: handeyed cannot be reached
  kExitSoftware = 70,   ///< EX_SOFTWARE: internal error
  kExitCantCreate = 73, ///< EX_CANTCREAT: the output cannot be written
  kExitIoError = 74,    ///< EX_IOERR: handeyed's state directory failed (a stored file unreadable, a write)
  kExitTempFail = 75,   ///< EX_TEMPFAIL: handeyed is busy or stopping: the same request may succeed later
  kExitNoPermission = 77,  ///< EX_NOPERM: handeyed refused the token or the peer
  kExitConfig = 78,     ///< EX_CONFIG
};

/// handeyectl's exit status for a failed answer of handeyed, by its kind (docs/daemon.md's table).
int exit_status_of(wire::ErrorKind kind);

/// Finds the mask in an image file: returns the labelled points, or nullopt with `reason` set.
using ImageDetector = std::function<std::optional<std::vector<core::PointObservation>>(
    const std::filesystem::path& image, const io::Session& session, std::string& reason)>;

struct SolveArgs {
  std::filesystem::path session;        ///< directory holding session.json, or the file
  std::optional<std::filesystem::path> output;  ///< also write the result here (atomically)
  std::optional<std::filesystem::path> truth;   ///< print a comparison against this truth file
  bool estimate_focal_length = true;
  bool estimate_principal_point = false;
  bool estimate_distortion = false;
  bool estimate_aspect = false;
  bool refine = true;
  double huber_threshold_px = 0.0;      ///< 0: automatic; a large value: plain least squares
  ImageDetector detector;               ///< empty: views without points are refused
};

/// The detector `solve` uses for views that carry an image but no points: the vision library's
/// where this build has it, otherwise an empty function (such views are refused).
ImageDetector default_image_detector();

struct DetectArgs {
  std::filesystem::path image;
  std::string mask_type = "modified_circle_grid";
  int rows = 0;
  int cols = 0;
  double pitch_m = 0.0;
  std::optional<std::filesystem::path> overlay;  ///< PNG with the points, labels and mask axes
};

/// `handeyectl detect IMAGE --mask TYPE --rows R --cols C --pitch P [--overlay OUT.png]`: the
/// detected points as JSON on `out` (exit 0), or the rejection with its reason (exit 65).
int run_detect(const DetectArgs& args, std::ostream& out, std::ostream& err);

/// `handeyectl solve DIR`: result JSON on `out`, messages on `err`; returns an ExitStatus.
int run_solve(const SolveArgs& args, std::ostream& out, std::ostream& err);

struct ReportArgs {
  /// A result file (handeye-result/1), or a session: its directory or its session.json.
  std::filesystem::path input;
  std::filesystem::path output;                  ///< the HTML page, written atomically
  /// The result's session when it is not found beside the result (see docs/formats.md).
  std::optional<std::filesystem::path> session;
  io::ExportFrames frames;                       ///< frame names of the exports shown
  ImageDetector detector;                        ///< for session views with an image only
};

/// `handeyectl report RESULT_OR_SESSION --output FILE.html`: the calibration report. A session
/// without a result.json beside it is solved first, as `solve` does with its defaults. Messages on
/// `err`, the path written on `out`; returns an ExitStatus (73 when the page cannot be written,
/// the previous file intact).
int run_report(const ReportArgs& args, std::ostream& out, std::ostream& err);

struct SimulateArgs {
  std::filesystem::path directory;      ///< written: session.json and truth.json
  std::string plan = "translations";    ///< "translations" (taught mask) or "tilted" (unknown mask)
  std::string setup = "eye_in_hand";    ///< or "eye_to_hand": a fixed camera, the mask on the flange
  double pixel_noise_px = 0.3;
  int views = 15;
  double camera_spin_deg = 0.0;
  unsigned long long seed = 1;
};

/// `handeyectl simulate DIR`: a synthetic session with its ground truth.
int run_simulate(const SimulateArgs& args, std::ostream& out, std::ostream& err);

}  // namespace handeye::cli
