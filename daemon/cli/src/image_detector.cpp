#include "handeye/cli/commands.hpp"

#include <nlohmann/json.hpp>

#include <ostream>

#ifdef HANDEYE_HAVE_VISION
#include "handeye/vision/camera_model.hpp"
#include "handeye/vision/detection.hpp"
#include "handeye/vision/image.hpp"
#include "handeye/vision/overlay.hpp"
#endif

namespace handeye::cli {

ImageDetector default_image_detector() {
#ifdef HANDEYE_HAVE_VISION
  return [](const std::filesystem::path& image, const io::Session& session, std::string& reason)
             -> std::optional<std::vector<core::PointObservation>> {
    vision::Image img;
    try {
      img = vision::load_image(image);
    } catch (const std::exception& e) {
      reason = e.what();
      return std::nullopt;
    }
    // The session's mask with the dot diameters the daemon recorded: the same correction as online.
    const vision::MaskSpec& spec = session.mask;
    vision::DetectorOptions opt;
    opt.image_name = image.filename().string();
    const vision::CorrectedDetection c = vision::detect_corrected(img, spec, vision::intrinsics_of(session.camera), opt);
    const vision::Detection& d = c.detection;
    if (!d.ok()) {
      reason = "mask not detected in " + image.string() + ": " + std::string(vision::to_string(d.status)) + ": " + d.reason;
      return std::nullopt;
    }
    return vision::to_observations(d);
  };
#else
  return {};
#endif
}

int run_detect(const DetectArgs& args, std::ostream& out, std::ostream& err) {
#ifdef HANDEYE_HAVE_VISION
  vision::MaskSpec spec;
  try {
    spec.type = vision::parse_mask_type(args.mask_type);
    spec.rows = args.rows;
    spec.cols = args.cols;
    spec.pitch_m = args.pitch_m;
    spec.validate();
  } catch (const std::invalid_argument& e) {
    err << "handeyectl detect: --mask/--rows/--cols/--pitch: " << e.what() << "\n";
    return kExitUsage;
  }
  vision::Image img;
  try {
    img = vision::load_image(args.image);
  } catch (const std::exception& e) {
    err << "handeyectl detect: " << e.what() << "\n";
    return kExitNoInput;
  }
  vision::DetectorOptions opt;
  opt.image_name = args.image.filename().string();
  const vision::Detection d = vision::detect(img, spec, opt);
  if (args.overlay) {
    try {
      vision::write_overlay(img, d, *args.overlay);
    } catch (const std::exception& e) {
      err << "handeyectl detect: " << e.what() << "\n";
      return kExitCantCreate;
    }
  }
  nlohmann::ordered_json j;
  j["image"] = args.image.string();
  j["status"] = std::string(vision::to_string(d.status));
  if (!d.ok()) {
    j["reason"] = d.reason;
    out << j.dump(2) << "\n";
    err << "handeyectl detect: " << d.reason << "\n";
    return kExitDataError;
  }
  j["ambiguous_orientation"] = d.ambiguous_orientation;
  j["homography_rms_px"] = vision::homography_rms_px(d);
  j["points"] = nlohmann::ordered_json::array();
  for (const auto& p : d.points) j["points"].push_back({{"row", p.row}, {"col", p.col}, {"px", {p.u_px, p.v_px}}});
  out << j.dump(1) << "\n";
  return kExitOk;
#else
  (void)args;
  (void)out;
  err << "handeyectl detect: this build has no mask detection (vision library)\n";
  return kExitSoftware;
#endif
}

}  // namespace handeye::cli
