// calibrate: one calibration run on the worker (procedure/procedure.hpp), its progress events to
// the client and the watchers, and its outcome stored: the session always, the result only when
// the run succeeded (history first, then result.json, the previous result kept until the rename),
// and the report beside it.
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <ctime>

#include "../report_hook.hpp"
#include "../service_parts.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/io/result_json.hpp"
#include "handeye/io/session.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

namespace {

// The run's timing for the done event, logged as well.
json timing_json(const procedure::Timing& t, std::uint64_t incomplete_frames, const std::string& device) {
  spdlog::info("calibration took {:.2f} s: moves {:.2f} s, settling {:.2f} s, {} frames {:.2f} s, detection {:.2f} s, "
               "live estimates {:.2f} s, solve {:.2f} s ({} views)",
               t.total_s, t.move_s, t.settle_s, t.frames, t.grab_s, t.detect_s, t.estimate_s, t.solve_s, t.views);
  if (incomplete_frames > 0) spdlog::warn("{} incomplete frames from {} were discarded (lost packets)", incomplete_frames, device);
  return {{"total_s", t.total_s}, {"move_s", t.move_s}, {"settle_s", t.settle_s}, {"grab_s", t.grab_s},
          {"detect_s", t.detect_s}, {"estimate_s", t.estimate_s}, {"solve_s", t.solve_s},
          {"frames", t.frames}, {"incomplete_frames", incomplete_frames}, {"views", t.views}};
}

}  // namespace

void Service::cmd_calibrate(Call& call) {
  const json& req = call.req;
  const Responder& respond = call.respond;
  const auto detach_it = req.find("detach");
  if (detach_it != req.end() && !detach_it->is_boolean()) return respond(error_line(wire::ErrorKind::kBadRequest, "calibrate: \"detach\" must be true or false"), true);
  const bool detach = detach_it != req.end() && detach_it->get<bool>();
  const Claim claim = claim_run(call.cmd, false, call.peer.connection, detach);
  if (!claim.refused.empty()) return respond(error_line(wire::ErrorKind::kBusy, claim.refused), true);
  const MotionGate::Ticket ticket = claim.ticket;
  respond(encode(json{{"event", "accepted"}, {"detached", detach}}), false);
  const bool queued = enqueue({call.peer.connection, Job::Kind::kCalibration, detach, ticket,
                               [this, respond, ticket] {
                                 try {
                                   run_calibration(respond, ticket);
                                 } catch (const std::exception& e) {  // never leave the daemon "calibrating" for ever
                                   spdlog::error("calibration: {}", e.what());
                                   calibrating_ = false;
                                   json done{{"event", "done"}};
                                   wire::set_error(done, wire::ErrorKind::kInternal, std::string("internal error: ") + e.what());
                                   broadcast(respond, Event{done}, true);
                                 }
                               },
                               [this, respond](wire::ErrorKind kind, const std::string& why) {
                                 calibrating_ = false;
                                 json done{{"event", "done"}};
                                 wire::set_error(done, kind, "calibration " + why);
                                 broadcast(respond, Event{done}, true);
                               }},
                              respond);
  if (!queued) calibrating_ = false;  // refused (busy, stopping): its final line is sent
}


void Service::run_calibration(const Responder& respond, MotionGate::Ticket ticket) {
  const procedure::ProcedureSettings s = procedure_settings();
  // Its moves pass the gate with the ticket of its request: after an abort none is sent.
  const std::unique_ptr<robot::Robot> gated = gate_.gated(ticket);
  procedure::CalibrationProcedure proc(*gated, *camera_, detector_, s, [this, &respond, &s](const procedure::Progress& p) {
    json e{{"event", "progress"}, {"stage", p.stage}, {"view", p.view}, {"views_planned", p.views_planned},
           {"views_used", p.views_used}, {"message", p.message}, {"setup", core::to_string(s.setup)}};
    if (p.flange_T_camera) {  // the camera's mount, under its name: flange_T_camera, base_T_camera in eye_to_hand
      e[core::camera_mount_name(s.setup)] = io::pose_to_json(*p.flange_T_camera);
      e["stddev"] = {{"rotation_deg", {p.stddev_rotation_deg.x(), p.stddev_rotation_deg.y(), p.stddev_rotation_deg.z()}},
                     {"translation_m", {p.stddev_translation_m.x(), p.stddev_translation_m.y(), p.stddev_translation_m.z()}}};
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_event_ = p.stage + (p.view ? " " + std::to_string(p.view) + "/" + std::to_string(p.views_planned) : std::string());
    }
    broadcast(respond, Event{e}, false);
  });
  spdlog::info("calibration started");
  const std::uint64_t incomplete_before = camera_->incomplete_frames();
  const procedure::Outcome out = proc.run(abort_);
  store_result(out, camera_->incomplete_frames() - incomplete_before, respond);
  calibrating_ = false;
}

procedure::ProcedureSettings Service::procedure_settings() const {
  procedure::ProcedureSettings s;
  s.camera.focal_length_px = config_.camera.focal_length_px;
  s.camera.principal_point_px = config_.camera.principal_point_px;
  s.image_width_px = config_.camera.width_px;
  s.image_height_px = config_.camera.height_px;
  s.mask = config_.mask;
  s.setup = config_.setup;
  s.base_T_mask = config_.base_T_mask;
  s.flange_T_camera_guess = config_.procedure.flange_T_camera_guess;
  s.given_flange_translation_m = config_.procedure.given_flange_translation_m;
  s.plan = config_.procedure.plan;
  s.force_plan_kind = config_.procedure.force_plan_kind;
  s.limits = config_.limits.plan;
  s.speed_m_s = config_.procedure.speed_m_s;
  s.wait = wait_rule();
  s.settle = config_.procedure.settle;
  s.grab_timeout = config_.camera.grab_timeout;
  // A software-triggered frame is exposed after its trigger: no frame from the move can slip in.
  s.discard_first_frame = config_.camera.trigger != "software";
  s.min_views = config_.procedure.min_views;
  s.max_frameless_views = config_.procedure.max_frameless_views;
  s.target_rotation_deg = config_.procedure.target_rotation_deg;
  s.target_translation_m = config_.procedure.target_translation_m;
  s.max_reprojection_rms_px = config_.procedure.max_reprojection_rms_px;
  s.max_leave_one_out_sigma = config_.procedure.max_leave_one_out_sigma;
  s.flange_translation_sigma_m = config_.robot.pose_sigma_m;
  s.flange_rotation_sigma_deg = config_.robot.pose_sigma_deg;
  return s;
}

std::string Service::fresh_stamp() const {
  // Two runs ending in the same second would otherwise replace the first one's history entry and
  // session.
  const std::string base = io::utc_now("%Y%m%dT%H%M%SZ");
  auto taken = [&](const std::string& st) {
    try {
      return dirs_->sessions.kind(st) != io::ConfinedDir::Kind::kNone || dirs_->history.kind(st + ".json") != io::ConfinedDir::Kind::kNone;
    } catch (const std::exception&) {
      return true;
    }
  };
  std::string stamp = base;
  for (int n = 2; n < 1000 && taken(stamp); ++n) stamp = base + "-" + std::to_string(n);
  return stamp;
}

void Service::store_result(const procedure::Outcome& out, std::uint64_t incomplete_frames, const Responder& respond) {
  const std::string stamp = fresh_stamp();
  // The recorded session is kept whatever happened (a failed run's partial session too).
  const bool solved = out.status == procedure::OutcomeStatus::kSolved;
  json done{{"event", "done"}, {"ok", solved}, {"status", std::string(procedure::to_string(out.status))}};
  // Idle before the outcome is sent: a client that reads it and closes (or asks the status) must
  // not find the calibration still running.
  auto finish = [&] {
    calibrating_ = false;
    broadcast(respond, Event{done}, true);
  };
  done["timing"] = timing_json(out.timing, incomplete_frames, camera_->device());
  if (!out.recording.views.empty()) {
    const auto dir = dirs_->sessions.path() / stamp;
    try {
      done["session"] = procedure::write_recorded_session(dirs_->sessions, stamp, out.recording, out.images).string();
    } catch (const std::exception& e) {
      // An incomplete session (a full disk, say) is removed: it could not be replayed, and it
      // would keep the disk full. The folder is this run's own (the stamp is new).
      try {
        dirs_->sessions.remove_tree(stamp);
      } catch (const std::exception& re) {
        spdlog::error("{}", re.what());
      }
      spdlog::error("cannot record the session in {} (removed): {}", dir.string(), e.what());
      done["session_error"] = std::string("cannot record the session in ") + dir.string() + ": " + e.what();
    }
  }
  if (!solved) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_error_ = out.message;
    }
    spdlog::warn("calibration failed ({}): {}", procedure::to_string(out.status), out.message);
    wire::set_error(done, wire::kind_of(out.status), out.message);
    finish();
    return;
  }
  // The result document is built once: stored as text, sent as the value.
  json document = io::result_json(*out.result, out.context);
  std::string since_previous;
  if (const auto c = compare_with_stored(*out.result)) {
    io::add_since_previous(document, c->change, c->previous_stamp);
    since_previous = io::since_previous_sentence(c->change, c->previous_stamp);
  }
  const std::string text = io::result_file_text(document);
  try {
    dirs_->history.write_file(stamp + ".json", text);
    dirs_->root.write_file("result.json", text);  // the previous result stays until this rename
  } catch (const std::exception& e) {
    done["status"] = std::string(procedure::to_string(procedure::OutcomeStatus::kStoreFailed));
    wire::set_error(done, wire::ErrorKind::kStorageFailed, std::string("cannot store the result: ") + e.what());
    {
      std::lock_guard<std::mutex> lock(mutex_);
      last_error_ = done["error"].get<std::string>();
    }
    spdlog::error("{} (the previous result is kept)", done["error"].get<std::string>());
    finish();
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    last_error_.clear();
    since_previous_ = since_previous;
  }
  if (!since_previous.empty()) spdlog::info("calibration stored: {}", since_previous);
  spdlog::info("calibration stored: rms {:.3f} px, {} views", out.result->reprojection_rms_px, out.result->views_used);
  // The calibration report beside the result (report_hook.hpp); its failure is reported, not fatal.
  if (const ReportWritten rep = write_calibration_report(config_, dirs_->root, dirs_->history, stamp, out, text); rep.error.empty()) {
    done["report"] = rep.path.string();
  } else {
    done["report_error"] = rep.error;
  }
  done["result"] = std::move(document);
  finish();
}

void Service::broadcast(const Responder& respond, const Event& event, bool last) {
  respond(encode(event.body), last);
  // For watchers the stream never ends: a calibration's end reaches them as a progress line with
  // stage "done" (and the outcome).
  json j = event.body;
  const std::string kind = j.value("event", std::string());
  if (kind == "done") {
    j["event"] = "progress";
    j["stage"] = "done";
    j["message"] = j.value("ok", false) ? "calibration stored" : "calibration failed: " + j.value("error", std::string());
    j.erase("result");
  } else if (kind != "progress") {
    return;
  }
  std::vector<Responder> w;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& watcher : watchers_) w.push_back(watcher.respond);
  }
  const std::string line = encode(j);
  for (const auto& r : w) r(line, false);
}

}  // namespace handeye::service
