#include "handeye/report/report.hpp"

#include <ctime>
#include <stdexcept>

#include "handeye/io/files.hpp"
#include "page.hpp"
#include "page_parts.hpp"

#ifndef HANDEYE_VERSION
#define HANDEYE_VERSION "unknown"
#endif
#ifndef HANDEYE_UPLOT_VERSION
#define HANDEYE_UPLOT_VERSION "unknown"
#endif

namespace handeye::report {

namespace {

// Text inside <script>: "</" would end the element early.
std::string script_safe(std::string text) {
  for (std::size_t i = text.find("</"); i != std::string::npos; i = text.find("</", i + 3)) text.replace(i, 2, "<\\/");
  return text;
}

// Vendored code is inlined as it is: it must not close its own element.
std::string_view checked_script(std::string_view code, const char* what) {
  if (code.find("</script") != std::string_view::npos || code.find("</SCRIPT") != std::string_view::npos) {
    throw std::logic_error(std::string("report: the embedded ") + what + " contains </script");
  }
  return code;
}

}  // namespace

std::string render_report(const ReportInput& in) {
  const detail::Page p = detail::compute_page(in);
  std::string h = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
                  "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
                  "style-src 'unsafe-inline'; script-src 'unsafe-inline'\">\n"
                  "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>Hand-eye calibration report: " +
                  detail::esc(in.result_name) + "</title>\n<style>\n";
  h += detail::uplot_css();
  h += "\n";
  h += detail::report_css();
  h += "</style></head>\n<body>\n";
  h += detail::header_html(p);
  h += detail::result_section(p);
  h += detail::budget_section(p);
  h += detail::model_section(p);
  h += detail::noise_section(p);
  h += detail::convergence_section(p);
  h += detail::residuals_section(p);
  h += detail::poses_section(p);
  h += detail::exports_section(p);
  h += detail::other_section(p);
  h += "<footer>Written by " + detail::esc(in.generator.empty() ? "handeye" : in.generator) + " (handeye " HANDEYE_VERSION ") on " +
       io::utc_now("%Y-%m-%d %H:%M:%S UTC") + ". Plots drawn by uPlot " HANDEYE_UPLOT_VERSION " (MIT licence, Leon Sorokin), inlined in this page.</footer>\n";
  h += "<script id=\"report-data\" type=\"application/json\">" + script_safe(detail::plot_data(p).dump()) + "</script>\n<script>";
  h += checked_script(detail::uplot_js(), "uPlot");
  h += "</script>\n<script>";
  h += checked_script(detail::report_js(), "report script");
  h += "</script>\n</body></html>\n";
  return h;
}

}  // namespace handeye::report
