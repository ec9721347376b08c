// grab: one frame from the camera, the mask detected in it, and optionally its overlay written
// under exports/ (within the quotas). Queued on the worker: it waits on the camera.
#include <nlohmann/json.hpp>

#include "../service_parts.hpp"
#include "handeye/service/service.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/overlay.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

void Service::cmd_grab(Call& call) {
  const Responder& respond = call.respond;
  const std::string overlay = call.req.value("overlay", std::string());
  if (!overlay.empty() && !wire::safe_name(overlay)) {
    return respond(error_line(wire::ErrorKind::kBadRequest, "grab: overlay \"" + overlay + "\" must be a plain file name (written under exports/)"), true);
  }
  enqueue({call.peer.connection, Job::Kind::kOther, false, 0,
           [this, source = source_of(call.peer), respond, overlay] { run_grab(source, respond, overlay); },
           [respond](wire::ErrorKind kind, const std::string& why) { respond(error_line(kind, "grab: " + why), true); }},
          respond);
}

void Service::run_grab(const std::string& source, const Responder& respond, const std::string& overlay) {
  vision::Image img;
  try {
    img = camera_->grab(camera::system_now_ns(), config_.camera.grab_timeout);
  } catch (const std::exception& e) {
    return respond(error_line(wire::ErrorKind::kCameraFailed, std::string("grab: ") + e.what()), true);
  }
  const vision::Detection d = vision::detect(img, config_.mask);
  json j{{"ok", true}, {"width_px", img.width}, {"height_px", img.height}, {"detected", d.ok()}};
  if (!d.ok()) j["reason"] = std::string(vision::to_string(d.status)) + ": " + d.reason;
  j["points"] = d.points.size();
  if (!overlay.empty()) {
    try {
      write_export(source, overlay, vision::encode_png(vision::draw_overlay(img, d)));
      j["overlay"] = (dirs_->exports.path() / overlay).string();
    } catch (const std::exception& e) {
      j["overlay_error"] = e.what();
    }
  }
  respond(encode(j), true);
}

}  // namespace handeye::service
