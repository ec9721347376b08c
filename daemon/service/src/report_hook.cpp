#include "report_hook.hpp"

#include <spdlog/spdlog.h>

#include "handeye/io/files.hpp"
#include "handeye/report/report.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

ReportWritten write_calibration_report(const Config& config, const io::ConfinedDir& root, const io::ConfinedDir& history,
                                       const std::string& stamp, const procedure::Outcome& out, const std::string& result_json) {
  ReportWritten w;
  try {
    report::ReportInput in;
    in.result_json = result_json;
    in.result_name = (history_dir(config) / (stamp + ".json")).string();
    in.session = out.recording;
    in.session->file = sessions_dir(config) / stamp / "session.json";
    in.images = out.images;
    in.frames = config.export_frames;
    in.generator = "handeyed";
    const std::string html = report::render_report(in);
    history.write_file(stamp + ".html", html);
    root.write_file("report.html", html);
    w.path = root.path() / "report.html";
    spdlog::info("calibration report: {}", w.path.string());
  } catch (const std::exception& e) {
    w.error = std::string("cannot write the calibration report: ") + e.what();
    spdlog::error("{} (the result is stored)", w.error);
  }
  return w;
}

}  // namespace handeye::service
