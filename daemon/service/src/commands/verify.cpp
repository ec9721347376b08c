// verify: a check of the stored result on new views (procedure/check.hpp), its record in
// state_dir/checks.jsonl, and the comparison of a new result with the one it replaces.
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>

#include "../service_parts.hpp"
#include "handeye/io/check_history.hpp"
#include "handeye/io/session.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

namespace {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

constexpr std::size_t kMaxResultBytes = wire::kMaxStoredResultBytes;
constexpr std::size_t kMaxSessionBytes = 64u << 20;
constexpr std::size_t kMaxHistoryBytes = 1u << 20;  // about 2500 checks; the oldest are dropped
constexpr const char* kHistoryFile = "checks.jsonl";
constexpr int kMaxCheckViews = 20;

json figures_json(const core::PredictionCheck& c) {
  json views = json::array();
  for (const auto& v : c.per_view) {
    views.push_back({{"points", v.points}, {"rms_px", v.rms_px}, {"expected_rms_px", v.expected_rms_px}, {"rms_mm", v.rms_mm},
                     {"flange_correction_rotation_deg", {v.rotation_deg.x(), v.rotation_deg.y(), v.rotation_deg.z()}},
                     {"flange_correction_translation_mm", {v.translation_mm.x(), v.translation_mm.y(), v.translation_mm.z()}}});
  }
  return {{"verdict", core::to_string(c.verdict)}, {"sentence", c.sentence}, {"views", c.views}, {"points", c.points},
          {"rms_px", c.rms_px}, {"expected_rms_px", c.expected_rms_px}, {"rms_mm", c.rms_mm}, {"expected_rms_mm", c.expected_rms_mm},
          {"statistic", c.statistic}, {"degrees_of_freedom", c.degrees_of_freedom}, {"variance_dof", c.variance_dof}, {"threshold", c.threshold},
          {"false_alarm_rate", c.false_alarm_rate}, {"p_value", c.p_value}, {"per_view", views}};
}

io::CheckRecord record_of(const procedure::CheckOutcome& out, const std::string& stamp) {
  io::CheckRecord r;
  r.time_utc = io::utc_now("%Y-%m-%dT%H:%M:%SZ");
  r.result = stamp;
  if (out.kind != procedure::CheckOutcome::Kind::kChecked || !out.check) {
    r.outcome = out.kind == procedure::CheckOutcome::Kind::kAborted ? "aborted" : "failed";
    r.message = out.error;
    return r;
  }
  const core::PredictionCheck& c = *out.check;
  r.outcome = core::to_string(c.verdict);
  r.message = c.sentence;
  r.views = c.views;
  r.points = c.points;
  r.rms_px = c.rms_px;
  r.expected_rms_px = c.expected_rms_px;
  r.rms_mm = c.rms_mm;
  r.expected_rms_mm = c.expected_rms_mm;
  r.statistic = c.statistic;
  r.degrees_of_freedom = c.degrees_of_freedom;
  r.variance_dof = c.variance_dof;
  r.threshold = c.threshold;
  r.false_alarm_rate = c.false_alarm_rate;
  r.p_value = c.p_value;
  return r;
}

}  // namespace

void Service::cmd_verify(Call& call) {
  const json& req = call.req;
  const Responder& respond = call.respond;
  int views = config_.verify.views;
  if (const auto it = req.find("views"); it != req.end()) {
    if (!it->is_number_integer() || it->get<long long>() < 1 || it->get<long long>() > kMaxCheckViews) {
      return respond(error_line(wire::ErrorKind::kBadRequest, "verify: \"views\" must be an integer from 1 to " + std::to_string(kMaxCheckViews)), true);
    }
    views = it->get<int>();
  }
  const Claim claim = claim_run(call.cmd, true, call.peer.connection, false);
  if (!claim.refused.empty()) return respond(error_line(wire::ErrorKind::kBusy, claim.refused), true);
  const MotionGate::Ticket ticket = claim.ticket;
  respond(encode(json{{"event", "accepted"}, {"check", true}, {"views", views}}), false);
  auto idle = [this] {
    verifying_ = false;
    calibrating_ = false;
  };
  const bool queued = enqueue({call.peer.connection, Job::Kind::kCalibration, false, ticket,
                               [this, respond, ticket, views, idle] {
                                 try {
                                   run_check_job(respond, ticket, views);
                                 } catch (const std::exception& e) {  // never left "verifying" for ever
                                   spdlog::error("verify: {}", e.what());
                                   idle();
                                   json done{{"event", "done"}, {"check", true}};
                                   wire::set_error(done, wire::ErrorKind::kInternal, std::string("verify: internal error: ") + e.what());
                                   respond(encode(done), true);
                                 }
                               },
                               [respond, idle](wire::ErrorKind kind, const std::string& why) {
                                 idle();
                                 json done{{"event", "done"}, {"check", true}};
                                 wire::set_error(done, kind, "verify " + why);
                                 respond(encode(done), true);
                               }},
                              respond);
  if (!queued) idle();
}

void Service::run_check_job(const Responder& respond, MotionGate::Ticket ticket, int views) {
  json done{{"event", "done"}, {"check", true}, {"ok", false}};
  auto finish = [&] {
    verifying_ = false;
    calibrating_ = false;
    respond(encode(done), true);
  };
  const std::string where = (dirs_->root.path() / "result.json").string();
  std::optional<std::string> text;
  try {
    text = dirs_->root.read_file("result.json", kMaxResultBytes);
  } catch (const std::exception& e) {
    wire::set_error(done, wire::ErrorKind::kStorageFailed, "verify: " + where + " is unreadable: " + e.what());
    return finish();
  }
  if (!text) {
    wire::set_error(done, wire::ErrorKind::kNotFound, "verify: no calibration result stored yet (" + where + "): calibrate first");
    return finish();
  }
  const std::string stamp = stamp_of_stored(*text);
  procedure::CheckOutcome out;
  core::StoredModel model;
  std::vector<core::Pose> recorded;
  try {
    model = io::stored_model(io::parse_result(*text, where));
    const auto session_text = stamp.empty() ? std::nullopt : dirs_->sessions.subdir(stamp).read_file("session.json", kMaxSessionBytes);
    if (!session_text) throw std::runtime_error("its recorded session (sessions/" + stamp + "/session.json) is missing");
    for (const auto& v : io::parse_session(*session_text, dirs_->sessions.path() / stamp / "session.json").views) recorded.push_back(v.base_T_flange);
  } catch (const std::exception& e) {
    out.error = std::string("the stored result cannot be checked: ") + e.what();
    out.failed = procedure::OutcomeStatus::kStoreFailed;  // the state directory's files: storage_failed
  }
  if (out.error.empty()) {
    procedure::CheckSettings cs;
    cs.procedure = procedure_settings();
    cs.plan.views = views;
    cs.plan.min_separation_m = config_.verify.min_separation_m;
    cs.plan.min_separation_deg = config_.verify.min_separation_deg;
    cs.false_alarm_rate = config_.verify.false_alarm_rate;
    spdlog::info("check of the stored result {} started ({} views)", stamp, views);
    const std::unique_ptr<robot::Robot> gated = gate_.gated(ticket);  // after an abort nothing is sent
    out = procedure::run_check(*gated, *camera_, detector_, cs, model, recorded, abort_, [this, &respond](const procedure::Progress& p) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        last_event_ = "check " + p.stage + (p.view ? " " + std::to_string(p.view) + "/" + std::to_string(p.views_planned) : std::string());
      }
      respond(encode(json{{"event", "progress"}, {"stage", p.stage}, {"view", p.view}, {"views_planned", p.views_planned},
                          {"views_used", p.views_used}, {"message", p.message}}),
              false);
    });
  }
  const io::CheckRecord record = record_of(out, stamp);
  if (const std::string failed = record_check(record); !failed.empty()) done["history_error"] = failed;
  done["result"] = stamp;
  done["moves"] = out.moves_commanded;
  done["returned"] = out.returned;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!since_previous_.empty()) done["since_previous"] = since_previous_;
  }
  if (out.check) {
    const json figures = figures_json(*out.check);
    for (const auto& [k, v] : figures.items()) done[k] = v;
    done["ok"] = out.check->verdict == core::CheckVerdict::kHolds;  // drifted: handeyectl exits 1
    if (out.check->verdict != core::CheckVerdict::kHolds) wire::set_error(done, wire::ErrorKind::kDrifted, out.check->sentence);
    spdlog::log(out.check->verdict == core::CheckVerdict::kHolds ? spdlog::level::info : spdlog::level::warn, "check: {}", out.check->sentence);
  } else {
    wire::set_error(done, out.kind == procedure::CheckOutcome::Kind::kAborted ? wire::ErrorKind::kAborted : wire::kind_of(out.failed),
                    "verify: " + std::string(out.kind == procedure::CheckOutcome::Kind::kAborted ? "aborted: " : "") + out.error);
    spdlog::warn("{}", done["error"].get<std::string>());
  }
  finish();
}

std::string Service::record_check(const io::CheckRecord& record) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    last_check_ = record;
  }
  // The history is never read back into the result: a write that fails leaves result.json as it was.
  try {
    const std::string before = dirs_->root.read_file(kHistoryFile, 4 * kMaxHistoryBytes).value_or(std::string());
    dirs_->root.write_file(kHistoryFile, io::append_check_line(before, io::check_record_line(record), kMaxHistoryBytes));
    std::lock_guard<std::mutex> lock(mutex_);
    check_history_error_.clear();
    return {};
  } catch (const std::exception& e) {
    const std::string why = "cannot record the check in " + (dirs_->root.path() / kHistoryFile).string() + ": " + e.what();
    spdlog::error("{}", why);
    return why;
  }
}

void Service::load_check_state() {
  const std::string file = (dirs_->root.path() / kHistoryFile).string();
  try {
    if (const auto text = dirs_->root.read_file(kHistoryFile, 4 * kMaxHistoryBytes)) {
      const auto records = io::parse_check_history(*text, file);
      if (!records.empty()) last_check_ = records.back();
    }
  } catch (const std::exception& e) {
    check_history_error_ = e.what();  // reported by status; the next check appends after it
    spdlog::warn("check history: {}", e.what());
  }
  try {
    if (const auto text = dirs_->root.read_file("result.json", kMaxResultBytes)) {
      const nlohmann::json doc = nlohmann::json::parse(*text);
      if (doc.is_object() && doc.contains("since_previous") && doc["since_previous"].is_object()) {
        since_previous_ = doc["since_previous"].value("sentence", std::string());
      }
    }
  } catch (const std::exception&) {  // an unreadable result is reported by result and export
  }
}

std::string Service::stamp_of_stored(const std::string& result_text) const {
  try {
    std::vector<std::string> names = dirs_->history.list();
    for (auto it = names.rbegin(); it != names.rend(); ++it) {
      if (it->empty() || (*it)[0] == '.' || std::filesystem::path(*it).extension() != ".json") continue;
      if (dirs_->history.read_file(*it, kMaxResultBytes) == result_text) return std::filesystem::path(*it).stem().string();
    }
  } catch (const std::exception& e) {
    spdlog::warn("history: {}", e.what());
  }
  return {};
}

std::optional<Service::Comparison> Service::compare_with_stored(const core::CalibrationResult& result) const {
  try {
    const auto previous = dirs_->root.read_file("result.json", kMaxResultBytes);
    if (!previous) return std::nullopt;
    const io::StoredResult prev = io::parse_result(*previous, (dirs_->root.path() / "result.json").string());
    return Comparison{core::compare_results(prev.flange_T_camera, prev.stddev.rotation_deg, prev.stddev.translation_m,
                                            result.flange_T_camera, result.stddev.rotation_deg, result.stddev.translation_m),
                      stamp_of_stored(*previous)};
  } catch (const std::exception& e) {  // no comparison is no reason to lose the new result
    spdlog::warn("the new result is not compared with the previous one: {}", e.what());
    return std::nullopt;
  }
}

}  // namespace handeye::service
