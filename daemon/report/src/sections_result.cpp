#include <cmath>

#include "handeye/core/rotation.hpp"
#include "page.hpp"
#include "page_parts.hpp"

namespace handeye::report::detail {

namespace {
constexpr double kDeg = M_PI / 180.0;

// The frame each mount is expressed in (setup.hpp): the camera in the flange frame and the mask in
// the base frame (eye_in_hand), the camera in the base frame and the mask in the flange frame
// (eye_to_hand); their rotation stddevs are about those axes.
const char* camera_reference(core::Setup setup) { return setup == core::Setup::kEyeInHand ? "flange" : "base"; }
const char* mask_reference(core::Setup setup) { return setup == core::Setup::kEyeInHand ? "base" : "flange"; }
}  // namespace

std::string header_html(const Page& p) {
  std::string s = "<header><h1>Hand-eye calibration report</h1>";
  s += "<p class=\"meta\">Result: <code>" + esc(p.in->result_name) + "</code></p>";
  if (p.in->session) {
    const io::Session& se = *p.in->session;
    s += "<p class=\"meta\">Session: <code>" + esc(se.file.string()) + "</code>: " + std::to_string(se.views.size()) +
         " views, mask " + esc(std::string(core::to_string(se.mask.type))) + " " + std::to_string(se.mask.rows) + " x " +
         std::to_string(se.mask.cols) + " at " + fixed(se.mask.pitch_m * 1e3, 2) + " mm, mask pose " +
         (se.base_T_mask ? "taught" : "estimated") + "; set-up " + core::to_string(se.setup) + "</p>";
  } else {
    s += "<p class=\"meta absent\">Session: not at hand (the convergence and the per-point residuals need it)</p>";
  }
  if (p.image_width_px > 0) {
    s += "<p class=\"meta\">Image: " + std::to_string(p.image_width_px) + " x " + std::to_string(p.image_height_px) + " px</p>";
  }
  s += "<nav><a href=\"#result\">result</a><a href=\"#budget\">error budget and verdict</a><a href=\"#model\">camera model</a>"
       "<a href=\"#noise\">noise and jackknife</a><a href=\"#convergence\">convergence</a><a href=\"#residuals\">residuals</a>"
       "<a href=\"#poses\">poses</a><a href=\"#exports\">exports</a></nav></header>";
  return s;
}

namespace {

std::string pose_table(const Page& p) {
  const io::StoredResult& r = p.r;
  const Eigen::Vector3d t = r.flange_T_camera.translation() * 1e3, st = r.stddev.translation_m * 1e3;
  const Eigen::Vector3d rpy = core::matrix_to_euler(r.flange_T_camera.linear(), core::kFixedXYZ) / kDeg;
  const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(r.flange_T_camera.linear());
  const std::string ref = camera_reference(r.setup);
  std::string s = "<h3>" + core::camera_mount_name(r.setup) + " (the camera frame in the " + ref +
                  " frame; &plusmn; one standard deviation)</h3><table>";
  s += "<tr><th></th><th>x</th><th>y</th><th>z</th></tr>";
  s += row({"translation (mm)", pm(t.x(), st.x(), 4), pm(t.y(), st.y(), 4), pm(t.z(), st.z(), 4)});
  s += row({"rotation stddev about the " + ref + " axes (deg)", fixed(r.stddev.rotation_deg.x(), 5), fixed(r.stddev.rotation_deg.y(), 5),
            fixed(r.stddev.rotation_deg.z(), 5)});
  s += row({"roll, pitch, yaw about fixed X, Y, Z (deg)", fixed(rpy.x(), 5), fixed(rpy.y(), 5), fixed(rpy.z(), 5)});
  s += "</table><p>Quaternion x y z w: <code>" + fixed(q[0], 9) + " " + fixed(q[1], 9) + " " + fixed(q[2], 9) + " " +
       fixed(q[3], 9) + "</code></p><pre>";
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) s += (j ? "  " : "") + fixed(r.flange_T_camera.matrix()(i, j), 9);
    s += "\n";
  }
  return s + "</pre>";
}

std::string camera_table(const Page& p) {
  const io::StoredResult& r = p.r;
  const core::StandardDeviations& sd = r.stddev;
  auto est = [](double v, std::optional<double> s, int d) { return s ? pm(v, *s, d) : fixed(v, d) + " (held)"; };
  std::string s = "<h3>Camera (as solved)</h3><table>";
  s += row({"focal length (px)", sd.focal_length_px > 0 ? pm(r.camera.focal_length_px, sd.focal_length_px, 3)
                                                        : fixed(r.camera.focal_length_px, 3) + " (held)"});
  const auto pp = sd.principal_point_px;
  s += row({"principal point c<sub>x</sub>, c<sub>y</sub> (px)", est(r.camera.principal_point_px.x(), pp ? std::optional(pp->x()) : std::nullopt, 3),
            est(r.camera.principal_point_px.y(), pp ? std::optional(pp->y()) : std::nullopt, 3)});
  s += row({"radial distortion k1, k2", est(r.camera.k1, sd.k1, 6), est(r.camera.k2, sd.k2, 6)});
  s += row({"horizontal scale factor S<sub>x</sub>", est(r.camera.scale_factor_x, sd.scale_factor_x, 6)});
  return s + "</table>";
}

std::string mask_table(const Page& p) {
  const io::StoredResult& r = p.r;
  const Eigen::Vector3d t = r.base_T_mask.translation() * 1e3;
  std::string s = "<h3>" + core::mask_mount_name(r.setup) + " (the mask frame in the " + mask_reference(r.setup) + " frame; " +
                  std::string(r.mask_pose_estimated ? "estimated" : "taught, passed through") + ")</h3><table>";
  s += "<tr><th></th><th>x</th><th>y</th><th>z</th></tr>";
  if (r.stddev.mask_translation_m) {
    const Eigen::Vector3d st = *r.stddev.mask_translation_m * 1e3;
    s += row({"translation (mm)", pm(t.x(), st.x(), 3), pm(t.y(), st.y(), 3), pm(t.z(), st.z(), 3)});
  } else {
    s += row({"translation (mm)", fixed(t.x(), 3), fixed(t.y(), 3), fixed(t.z(), 3)});
  }
  if (r.stddev.mask_rotation_deg) {
    const Eigen::Vector3d w = *r.stddev.mask_rotation_deg;
    s += row({"rotation stddev about the " + std::string(mask_reference(r.setup)) + " axes (deg)", fixed(w.x(), 5), fixed(w.y(), 5), fixed(w.z(), 5)});
  }
  return s + "</table>";
}

std::string quality_table(const Page& p) {
  const io::StoredResult& r = p.r;
  auto text_row = [](const std::string& head, const std::string& text) { return "<tr><th>" + head + "</th><td class=\"text\">" + text + "</td></tr>"; };
  std::string s = "<h3>Fit</h3><table>";
  s += text_row("reprojection RMS", fixed(r.reprojection_rms_px, 3) + " px");
  s += text_row("views used, points used", std::to_string(r.views_used) + ", " + std::to_string(r.points_used));
  if (r.solver) {
    s += text_row("refinement", std::string(r.solver->converged ? "converged" : "NOT converged") + " in " +
                                std::to_string(r.solver->iterations) + " iterations; Huber threshold " +
                                fixed(r.solver->huber_threshold_px, 2) + " px; residual sigma " + fixed(r.solver->sigma_px, 3) + " px");
  }
  if (r.linear) {
    s += text_row("linear stage alone (" + esc(r.linear->method) + ")",
              fixed(core::translation_error_m(r.linear->flange_T_camera, r.flange_T_camera) * 1e3, 3) + " mm, " +
                  fixed(core::rotation_error_deg(r.linear->flange_T_camera, r.flange_T_camera), 4) + " deg from the result");
  }
  s += "</table>";
  if (!r.views_rejected.empty()) {
    s += "<h3>Views not used</h3><table><tr><th>view</th><th>reason</th></tr>";
    for (const auto& v : r.views_rejected) s += "<tr><td class=\"num\">" + std::to_string(v.view) + "</td><td>" + esc(v.reason) + "</td></tr>";
    s += "</table>";
  }
  return s;
}

std::string validation_table(const Page& p) {
  if (!p.r.leave_one_out) return "<h3>Leave-one-out validation</h3>" + absent("not in this result");
  const core::LeaveOneOut& l = *p.r.leave_one_out;
  std::string s = "<h3>Leave-one-out validation</h3><p>Solved again without each view: at most " + fixed(l.max_translation_m * 1e3, 3) +
                  " mm and " + fixed(l.max_rotation_deg, 4) + " deg of change, " + fixed(l.max_normalised, 2) +
                  " standard deviations at most (view " + std::to_string(l.worst_view) + ").</p>";
  s += "<table><tr><th>view left out</th><th>translation change (mm)</th><th>rotation change (deg)</th><th>in stddevs</th></tr>";
  for (const auto& v : l.views) {
    s += "<tr><td class=\"num\">" + std::to_string(v.view) + "</td><td class=\"num\">" + fixed(v.translation_m * 1e3, 3) +
         "</td><td class=\"num\">" + fixed(v.rotation_deg, 4) + "</td><td class=\"num\">" +
         (v.refused.empty() ? fixed(v.normalised, 2) : "refused: " + esc(v.refused)) + "</td></tr>";
  }
  return s + "</table>";
}

std::string rows_table(const std::optional<io::ResultSection>& sec, const std::string& title) {
  std::string s = "<h3>" + esc(title) + "</h3>";
  if (!sec) return s + absent("not in this result");
  s += "<table><tr><th>" + esc(sec->key) + "</th><th>value</th></tr>";
  for (const auto& [k, v] : sec->rows) s += "<tr><td>" + esc(k.empty() ? sec->key : k) + "</td><td>" + esc(v) + "</td></tr>";
  return s + "</table>";
}

}  // namespace

std::string model_section(const Page& p) {
  std::string s = "<section id=\"model\"><h2>Camera model chosen</h2>";
  s += rows_table(p.r.camera_model, "camera.model");
  if (!p.r.camera_model) {
    const core::StandardDeviations& sd = p.r.stddev;
    std::string est, held;
    auto add = [](std::string& to, const char* what) { to += (to.empty() ? "" : ", ") + std::string(what); };
    add(sd.focal_length_px > 0 ? est : held, "focal length");
    add(sd.principal_point_px ? est : held, "principal point");
    add(sd.k1 ? est : held, "radial distortion k1");
    add(sd.k2 ? est : held, "radial distortion k2");
    add(sd.scale_factor_x ? est : held, "aspect (S_x)");
    s += "<p>From the result's standard deviations: estimated: " + esc(est.empty() ? "none" : est) + "; held: " +
         esc(held.empty() ? "none" : held) + ".</p>";
  }
  return s + "</section>";
}

std::string result_section(const Page& p) {
  return "<section id=\"result\"><h2>Result</h2>" + pose_table(p) + camera_table(p) + mask_table(p) + quality_table(p) +
         validation_table(p) + "</section>";
}

std::string budget_section(const Page& p) {
  std::string s = "<section id=\"budget\"><h2>Error budget and verdict</h2>";
  s += rows_table(p.r.verdict, "Verdict");
  s += rows_table(p.r.error_budget, "Error budget");
  if (p.r.weakest_direction) s += rows_table(p.r.weakest_direction, "Weakest direction");
  if (p.r.notes) s += rows_table(p.r.notes, "Notes");
  return s + "</section>";
}

std::string noise_section(const Page& p) {
  std::string s = "<section id=\"noise\"><h2>Noise components and jackknife</h2>";
  s += rows_table(p.r.noise, "Estimated noise components");
  s += rows_table(p.r.jackknife, "Jackknife (leave-one-view-out) standard errors");
  return s + "</section>";
}

std::string other_section(const Page& p) {
  if (p.r.other_sections.empty()) return {};
  std::string s = "<section id=\"other\"><h2>Other figures in the result</h2>";
  for (const auto& sec : p.r.other_sections) s += rows_table(sec, sec.key);
  return s + "</section>";
}

}  // namespace handeye::report::detail
