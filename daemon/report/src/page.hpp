// The report page's model (every figure computed once from the input) and its sections as HTML.
// Internal to the report module.
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

#include "handeye/report/report.hpp"
#include "handeye/report/report_data.hpp"

namespace handeye::report::detail {

/// One session view as the residual section shows it.
struct ViewPicture {
  int session_index = 0;
  std::optional<ViewResiduals> residuals;  ///< when the view has points
  std::string image_uri;                   ///< the thumbnail; empty when there is none
  std::string image_problem;               ///< why there is no thumbnail
  std::string rejected;                    ///< why the solve did not use the view
};

struct Page {
  const ReportInput* in = nullptr;
  io::StoredResult r;
  std::optional<io::SessionProblem> sp;    ///< with the session
  core::CalibrationOptions options;        ///< the result's model, for the convergence
  std::vector<ConvergenceStep> steps;
  std::vector<ViewPicture> pictures;       ///< one per session view
  int image_width_px = 0;
  int image_height_px = 0;
};

/// Parses the result (throws io::InputError) and, with a session, solves the convergence, the
/// residuals and the thumbnails.
Page compute_page(const ReportInput& in);
/// The figures the page's script plots (script#report-data).
nlohmann::ordered_json plot_data(const Page& p);

std::string header_html(const Page& p);
std::string result_section(const Page& p);
std::string budget_section(const Page& p);
std::string model_section(const Page& p);
std::string noise_section(const Page& p);
std::string convergence_section(const Page& p);
std::string residuals_section(const Page& p);
std::string poses_section(const Page& p);
std::string exports_section(const Page& p);
std::string other_section(const Page& p);

/// "v &plusmn; sd" with `decimals` digits.
std::string pm(double v, double sd, int decimals);
/// A paragraph saying what is missing.
std::string absent(const std::string& what);
/// A table row: the first cell a header, the others numbers.
std::string row(std::initializer_list<std::string> cells);

}  // namespace handeye::report::detail
