// The calibration report: one self-contained HTML page for a person to look at and keep with the
// cell's documentation. It opens from disk with no network: its script (the vendored uPlot and the
// page's own), styles and images (JPEG thumbnails as data: URIs) are inline, and a
// Content-Security-Policy forbids anything else.
//
// Sections: the result with its standard deviations; the error budget and verdict, the camera model
// chosen, the estimated noise components and the jackknife figures ("not in this result" when the
// result has none); the convergence (each stddev and the estimate against the number of views:
// needs the session); residuals per view (bar chart) and per point (vectors drawn magnified on each
// view's thumbnail: needs the session and its images); the planned and visited flange positions;
// the exports. Plots of numbers are drawn by uPlot in the page; the residual vectors are SVG that
// the program writes over each thumbnail (docs/formats.md says why).
#pragma once

#include <optional>
#include <span>
#include <string>

#include "handeye/io/export.hpp"
#include "handeye/io/session.hpp"
#include "handeye/vision/image.hpp"

namespace handeye::report {

struct ReportInput {
  std::string result_json;             ///< the handeye-result/1 text (required)
  std::string result_name;             ///< where it is stored, shown as the source and in messages
  std::optional<io::Session> session;  ///< the session it was solved from; absent: the sections that need it say so
  /// The session's frames in session order (the daemon has them in memory; they must outlive the
  /// call); empty: read from the session's image files where its views name one.
  std::span<const vision::Image> images;
  io::ViewDetector detector;           ///< for session views that carry an image but no points
  io::ExportFrames frames;             ///< frame names of the exports shown
  std::string generator;               ///< e.g. "handeyectl report", shown in the footer
};

/// The HTML page. Throws io::InputError when the result text is malformed; a session view whose
/// image cannot be read or whose mask cannot be found is shown with the reason, never fatal.
std::string render_report(const ReportInput& input);

}  // namespace handeye::report
