#include "handeye/io/check_history.hpp"

#include <nlohmann/json.hpp>

#include <sstream>

#include "handeye/io/result_json.hpp"
#include "handeye/io/session.hpp"

namespace handeye::io {

namespace {

using json = nlohmann::ordered_json;

const char* const kOutcomes[] = {"holds", "drifted", "failed", "aborted"};

CheckRecord record_of(const json& j, const std::string& file, const std::string& where) {
  auto fail = [&](const std::string& key, const std::string& problem) -> void { throw InputError(file, where + key, problem); };
  if (!j.is_object()) fail("", "expected a JSON object");
  if (!j.contains("format") || j["format"] != kCheckFormat) fail("format", std::string("expected \"") + kCheckFormat + "\"");
  CheckRecord r;
  auto str = [&](const char* key, std::string& out, bool required) {
    if (!j.contains(key)) {
      if (required) fail(key, "missing");
      return;
    }
    if (!j[key].is_string()) fail(key, "expected a string");
    out = j[key].get<std::string>();
  };
  auto num = [&](const char* key, double& out) {
    if (!j.contains(key)) return;
    if (!j[key].is_number()) fail(key, "expected a number");
    out = j[key].get<double>();
  };
  auto integer = [&](const char* key, int& out) {
    if (!j.contains(key)) return;
    if (!j[key].is_number_integer() || j[key].get<long long>() < 0 || j[key].get<long long>() > 1000000) fail(key, "expected a count");
    out = j[key].get<int>();
  };
  str("time_utc", r.time_utc, true);
  str("outcome", r.outcome, true);
  bool known = false;
  for (const char* o : kOutcomes) known = known || r.outcome == o;
  if (!known) fail("outcome", "\"" + r.outcome + "\" is not holds, drifted, failed or aborted");
  str("result", r.result, false);
  str("message", r.message, false);
  integer("views", r.views);
  integer("points", r.points);
  integer("degrees_of_freedom", r.degrees_of_freedom);
  num("rms_px", r.rms_px);
  num("expected_rms_px", r.expected_rms_px);
  num("rms_mm", r.rms_mm);
  num("expected_rms_mm", r.expected_rms_mm);
  num("statistic", r.statistic);
  num("threshold", r.threshold);
  num("variance_dof", r.variance_dof);
  num("false_alarm_rate", r.false_alarm_rate);
  num("p_value", r.p_value);
  return r;
}

}  // namespace

json check_record_json(const CheckRecord& r) {
  json j{{"format", kCheckFormat}, {"time_utc", r.time_utc}, {"result", r.result}, {"outcome", r.outcome}, {"message", r.message}};
  if (r.outcome == "holds" || r.outcome == "drifted") {
    j["views"] = r.views;
    j["points"] = r.points;
    j["rms_px"] = r.rms_px;
    j["expected_rms_px"] = r.expected_rms_px;
    j["rms_mm"] = r.rms_mm;
    j["expected_rms_mm"] = r.expected_rms_mm;
    j["statistic"] = r.statistic;
    j["degrees_of_freedom"] = r.degrees_of_freedom;
    j["variance_dof"] = r.variance_dof;
    j["threshold"] = r.threshold;
    j["false_alarm_rate"] = r.false_alarm_rate;
    j["p_value"] = r.p_value;
  }
  return j;
}

std::string check_record_line(const CheckRecord& r) {
  return check_record_json(r).dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
}

std::vector<CheckRecord> parse_check_history(const std::string& text, const std::string& file) {
  std::vector<CheckRecord> out;
  std::istringstream in(text);
  int n = 0;
  for (std::string line; std::getline(in, line);) {
    ++n;
    if (line.empty()) continue;
    const std::string where = "line " + std::to_string(n) + ": ";
    json j;
    try {
      j = json::parse(line);
    } catch (const json::exception& e) {
      throw InputError(file, where + "(line)", std::string("not valid JSON: ") + e.what());
    }
    out.push_back(record_of(j, file, where));
  }
  if (!text.empty() && text.back() != '\n') throw InputError(file, "line " + std::to_string(n) + ": (line)", "truncated (no end of line)");
  return out;
}

std::string append_check_line(const std::string& text, const std::string& line, std::size_t max_bytes) {
  std::string out = text;
  if (!out.empty() && out.back() != '\n') out += '\n';  // a truncated last line stays apart from the new one
  out += line;
  while (out.size() > max_bytes && out.size() > line.size()) {  // the newest line is always kept
    const auto nl = out.find('\n');
    if (nl == std::string::npos || nl + 1 > out.size() - line.size()) break;
    out.erase(0, nl + 1);
  }
  return out;
}

std::string since_previous_sentence(const core::ResultComparison& c, const std::string& previous_stamp) {
  std::ostringstream o;
  o.setf(std::ios::fixed);
  o.precision(1);
  const std::string since = previous_stamp.empty() ? "the previous result" : previous_stamp;
  if (c.largest.empty()) return "unchanged since " + since;
  o << "moved " << c.max_sigma << " sigma in " << c.largest << " since " << since;
  return o.str();
}

void add_since_previous(json& doc, const core::ResultComparison& c, const std::string& previous_stamp) {
  auto v = [](const Eigen::Vector3d& x) { return json::array({x.x(), x.y(), x.z()}); };
  doc["since_previous"] = {{"previous", previous_stamp},
                           {"translation_m", v(c.translation_m)},
                           {"rotation_deg", v(c.rotation_deg)},
                           {"translation_sigma", v(c.translation_sigma)},
                           {"rotation_sigma", v(c.rotation_sigma)},
                           {"max_sigma", c.max_sigma},
                           {"largest", c.largest},
                           {"sentence", since_previous_sentence(c, previous_stamp)}};
}

}  // namespace handeye::io
