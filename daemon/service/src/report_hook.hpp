// The calibration report handeyed writes beside every stored result: history/STAMP.html next to
// history/STAMP.json, and report.html next to result.json (replaced like it). Internal to the
// service.
#pragma once

#include <filesystem>
#include <string>

#include "handeye/io/files.hpp"
#include "handeye/procedure/procedure.hpp"
#include "handeye/service/config.hpp"

namespace handeye::service {

struct ReportWritten {
  std::filesystem::path path;  ///< state_dir/report.html when written
  std::string error;           ///< why not (the result is stored all the same)
};

/// Renders the report of a stored result from the run's session and frames and writes both files
/// atomically through the state directory's confined handles (`root`: the state directory,
/// `history`: its history/). Never throws: a report that cannot be made is an error string, never
/// a failed calibration.
ReportWritten write_calibration_report(const Config& config, const io::ConfinedDir& root, const io::ConfinedDir& history,
                                       const std::string& stamp, const procedure::Outcome& out, const std::string& result_json);

}  // namespace handeye::service
