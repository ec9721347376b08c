// The history of checks of the stored result (docs/formats.md, "check history"): one JSON object
// per line (handeye-check/1), oldest first, in state_dir/checks.jsonl beside result.json. A check
// that failed or was aborted is recorded too, with its reason. JSON stays inside io/.
#pragma once

#include <optional>

#include "handeye/core/verify.hpp"
#include <string>
#include <vector>

namespace handeye::io {

inline constexpr const char* kCheckFormat = "handeye-check/1";

struct CheckRecord {
  std::string time_utc;      ///< "2026-12-15T05:02:11Z"
  std::string result;        ///< the checked result's history stamp ("20261215T045501Z"), "" if unknown
  /// "holds", "drifted" (figures below filled), "failed" or "aborted" (message says why).
  std::string outcome;
  std::string message;       ///< the verdict's sentence, or why it failed
  int views = 0;
  int points = 0;
  double rms_px = 0.0;
  double expected_rms_px = 0.0;
  double rms_mm = 0.0;
  double expected_rms_mm = 0.0;
  double statistic = 0.0;
  int degrees_of_freedom = 0;
  double variance_dof = 0.0;  ///< the noise estimates' (0: known, chi-square)
  double threshold = 0.0;
  double false_alarm_rate = 0.0;
  double p_value = 0.0;
};

/// One line (with its '\n') of the history file.
std::string check_record_line(const CheckRecord& record);

/// The records of a history file. Throws InputError naming `file`, the line number and what is
/// wrong (not JSON, another format, a missing or mistyped field); an empty text has no record.
std::vector<CheckRecord> parse_check_history(const std::string& text, const std::string& file);

/// `text` with `line` appended, the oldest lines dropped so that the result stays under max_bytes
/// (the newest line always kept). Lines are kept as they are: a corrupt one is not repaired here.
std::string append_check_line(const std::string& text, const std::string& line, std::size_t max_bytes);

/// The sentence of a comparison.
std::string since_previous_sentence(const core::ResultComparison& comparison, const std::string& previous_stamp);

}  // namespace handeye::io
