#include <algorithm>

#include "handeye/core/rotation.hpp"
#include "page.hpp"
#include "page_parts.hpp"

namespace handeye::report::detail {

namespace {

std::string estimated_parameters(const core::CalibrationOptions& o, core::Setup setup) {
  std::string s = core::camera_mount_name(setup);
  if (o.intrinsics.focal_length == core::IntrinsicSetting::kEstimate) s += ", focal length";
  if (o.intrinsics.principal_point == core::IntrinsicSetting::kEstimate) s += ", principal point";
  if (o.intrinsics.k1 == core::IntrinsicSetting::kEstimate) s += ", k1";
  if (o.intrinsics.k2 == core::IntrinsicSetting::kEstimate) s += ", k2";
  if (o.intrinsics.aspect == core::IntrinsicSetting::kEstimate) s += ", S_x";
  return s;
}

std::string convergence_table(const Page& p) {
  std::string s = "<table><tr><th>views</th><th>translation stddev x y z (mm)</th><th>rotation stddev x y z (deg)</th></tr>";
  for (const auto& st : p.steps) {
    s += "<tr><td class=\"num\">" + std::to_string(st.views) + "</td>";
    if (!st.solved) {
      s += "<td colspan=\"2\" class=\"warn\">refused: " + esc(st.refused) + "</td></tr>";
      continue;
    }
    const Eigen::Vector3d t = st.stddev.translation_m * 1e3, w = st.stddev.rotation_deg;
    s += "<td class=\"num\">" + fixed(t.x(), 4) + " " + fixed(t.y(), 4) + " " + fixed(t.z(), 4) + "</td><td class=\"num\">" +
         fixed(w.x(), 5) + " " + fixed(w.y(), 5) + " " + fixed(w.z(), 5) + "</td></tr>";
  }
  return s + "</table>";
}

std::string caption(const ViewPicture& pic, const Page& p) {
  std::string s = "view " + std::to_string(pic.session_index);
  const auto it = std::find_if(p.r.views.begin(), p.r.views.end(), [&](const io::ResultViewRms& v) { return v.view == pic.session_index; });
  if (pic.residuals) {
    s += ": " + std::to_string(pic.residuals->points.size()) + " points, RMS of the vectors " + fixed(pic.residuals->rms_px, 3) + " px";
    if (pic.residuals->behind_camera > 0) s += ", " + std::to_string(pic.residuals->behind_camera) + " behind the camera";
  }
  if (it != p.r.views.end()) s += " (solver: " + fixed(it->rms_px, 3) + " px)";
  std::string out = esc(s);
  if (!pic.rejected.empty()) out += "<br><span class=\"warn\">not used: " + esc(pic.rejected) + "</span>";
  if (pic.image_uri.empty()) out += "<br><span class=\"absent\">image: " + esc(pic.image_problem) + "</span>";
  return out;
}

std::string thumbnails(const Page& p) {
  std::vector<const ViewResiduals*> all;
  for (const auto& pic : p.pictures) {
    if (pic.residuals && pic.rejected.empty()) all.push_back(&*pic.residuals);
  }
  const double m = choose_magnification(all, 0.08 * std::max(p.image_width_px, p.image_height_px));
  std::string s = "<p>On each view: <span style=\"color:#ff2020\">red</span>, the residual of each point (detected minus predicted by "
                  "the result, with the view's reported flange pose), drawn <b>" + fixed(m, 0) +
                  " times</b> its length from the predicted point; <span style=\"color:#00b4ff\">blue</span>, the detected "
                  "points.</p><div class=\"thumbs\">";
  const ViewResiduals none;
  for (const auto& pic : p.pictures) {
    s += "<div class=\"thumb\">" +
         residual_svg(p.image_width_px, p.image_height_px, pic.image_uri, pic.residuals ? *pic.residuals : none, m) +
         "<div class=\"caption\">" + caption(pic, p) + "</div></div>";
  }
  return s + "</div>";
}

std::string visited_table(const io::Session& s) {
  std::string t = "<table><tr><th>view</th><th>flange x y z (mm, base)</th><th>rotation from view 0 (deg)</th></tr>";
  for (std::size_t k = 0; k < s.views.size(); ++k) {
    const core::Pose& q = s.views[k].base_T_flange;
    t += "<tr><td class=\"num\">" + std::to_string(k) + "</td><td class=\"num\">" + fixed(q.translation().x() * 1e3, 2) + " " +
         fixed(q.translation().y() * 1e3, 2) + " " + fixed(q.translation().z() * 1e3, 2) + "</td><td class=\"num\">" +
         fixed(core::rotation_error_deg(q, s.views[0].base_T_flange), 3) + "</td></tr>";
  }
  return t + "</table>";
}

}  // namespace

std::string convergence_section(const Page& p) {
  std::string s = "<section id=\"convergence\"><h2>Convergence</h2>";
  if (!p.in->session) {
    return s + absent("Unavailable: this result's session is not at hand (handeyectl report RESULT --session DIR gives it).") +
           "</section>";
  }
  if (p.steps.empty()) return s + absent("Unavailable: fewer than 3 views have points.") + "</section>";
  s += "<p>Each point is a calibration from the first k views in the order they were taken (k = " +
       std::to_string(p.steps.front().views) + " to " + std::to_string(p.steps.back().views) + "), estimating " +
       esc(estimated_parameters(p.options, p.r.setup)) + " as the result did. The estimate is drawn as its difference from the result.</p>";
  s += "<div class=\"plots\"><div class=\"plot\" id=\"conv-t\"></div><div class=\"plot\" id=\"conv-r\"></div>"
       "<div class=\"plot\" id=\"sd-t\"></div><div class=\"plot\" id=\"sd-r\"></div></div>";
  return s + convergence_table(p) + "</section>";
}

std::string residuals_section(const Page& p) {
  std::string s = "<section id=\"residuals\"><h2>Residuals</h2>";
  if (!p.r.views.empty()) {
    s += "<div class=\"plots\"><div class=\"plot wide\" id=\"rms\"></div></div>";
  } else {
    s += absent("No per-view RMS in this result.");
  }
  if (!p.in->session) return s + absent("Per-point residuals unavailable: this result's session is not at hand.") + "</section>";
  if (p.image_width_px <= 0) return s + absent("Per-point residuals unavailable: the image size is not known.") + "</section>";
  return s + thumbnails(p) + "</section>";
}

std::string poses_section(const Page& p) {
  std::string s = "<section id=\"poses\"><h2>Planned and visited poses</h2>";
  if (!p.in->session) return s + absent("Unavailable: this result's session is not at hand.") + "</section>";
  const io::Session& se = *p.in->session;
  if (se.plan) {
    s += "<p>Planned: " + std::to_string(se.plan->base_T_flange.size()) + " poses (plan \"" + esc(se.plan->kind) + "\"); visited: " +
         std::to_string(se.views.size()) + ".</p>";
  } else {
    s += absent("Planned poses: not recorded in this session (sessions record their plan from this version on); visited poses only.");
  }
  s += "<div class=\"plots\"><div class=\"plot\" id=\"pose-xy\"></div><div class=\"plot\" id=\"pose-xz\"></div></div>";
  return s + visited_table(se) + "</section>";
}

std::string exports_section(const Page& p) {
  const std::string& parent = p.r.setup == core::Setup::kEyeInHand ? p.in->frames.flange : p.in->frames.base;
  std::string s = "<section id=\"exports\"><h2>Exports</h2><p>As <code>handeyectl export --format F</code> writes them, with the frame "
                  "names " + esc(parent) + " (parent) and " + esc(p.in->frames.camera) + " (child).</p>";
  for (const io::ExportFormat f : {io::ExportFormat::kRos, io::ExportFormat::kUrdf, io::ExportFormat::kOpenCv}) {
    s += "<h3>" + esc(io::default_export_name(f, p.r.setup)) + "</h3>";
    try {
      s += "<pre>" + esc(io::export_result(p.in->result_json, p.in->result_name, f, p.in->frames)) + "</pre>";
    } catch (const std::exception& e) {
      s += absent(std::string("cannot be written: ") + e.what());
    }
  }
  s += "<details><summary>The result itself (handeye-result/1)</summary><pre>" + esc(p.in->result_json) + "</pre></details>";
  return s + "</section>";
}

}  // namespace handeye::report::detail
