// The result and check records as JSON values, for code that speaks JSON already (the service's
// answers and events): the same documents result_to_json and check_record_line write as text, built
// once as a value, so that a caller that sends them on and stores them never parses its own output
// back. Like pose_json.hpp, a header with a JSON type in it: its users link handeye::io_json (which
// brings nlohmann_json) beside handeye::io; session.hpp and check_history.hpp stay free of JSON types.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "handeye/core/verify.hpp"
#include "handeye/io/check_history.hpp"
#include "handeye/io/session.hpp"

namespace handeye::io {

/// The result as a handeye-result/1 document (what result_to_json writes, key for key).
nlohmann::ordered_json result_json(const core::CalibrationResult& result, const ResultContext& context);

/// Adds the comparison with the result `document` replaces as its key since_previous (docs/formats.md):
/// the per-axis changes, in sigmas, the previous result's stamp and the sentence ("moved 4.1 sigma
/// in translation z since 20261201T101500Z"). `document` must be an object (result_json's is).
void add_since_previous(nlohmann::ordered_json& document, const core::ResultComparison& comparison,
                        const std::string& previous_stamp);

/// A result document as the text of a result file (indented by 2, ending in a newline; bytes that
/// are not UTF-8 replaced, never a reason to throw).
std::string result_file_text(const nlohmann::ordered_json& document);

/// One check record as a handeye-check/1 object (what check_record_line writes, without the newline).
nlohmann::ordered_json check_record_json(const CheckRecord& record);

}  // namespace handeye::io
