#include "page.hpp"

#include <cmath>
#include <functional>
#include <map>

#include "handeye/core/rotation.hpp"
#include "page_parts.hpp"

namespace handeye::report::detail {

namespace {

using json = nlohmann::ordered_json;
constexpr double kDeg = M_PI / 180.0;
constexpr int kThumbnailWidthPx = 480;

std::optional<vision::Image> view_image(const Page& p, std::size_t k, std::string& problem) {
  if (k < p.in->images.size() && !p.in->images[k].empty()) return p.in->images[k];
  const io::SessionView& v = p.in->session->views[k];
  if (!v.image) {
    problem = "no image recorded for this view";
    return std::nullopt;
  }
  try {
    return vision::load_image(*v.image);
  } catch (const std::exception& e) {
    problem = e.what();
    return std::nullopt;
  }
}

void compute_pictures(Page& p) {
  const io::Session& s = *p.in->session;
  std::map<int, std::string> rejected;
  for (const auto& v : p.r.views_rejected) rejected[v.view] = v.reason;
  for (const auto& v : p.sp->context.views_rejected_before_solve) rejected[v.view] = v.reason;
  std::map<int, std::size_t> problem_index;
  for (std::size_t i = 0; i < p.sp->context.session_index.size(); ++i) problem_index[p.sp->context.session_index[i]] = i;
  const core::CameraModel camera = camera_of(p.r, s);
  for (std::size_t k = 0; k < s.views.size(); ++k) {
    ViewPicture pic;
    pic.session_index = static_cast<int>(k);
    if (const auto it = rejected.find(pic.session_index); it != rejected.end()) pic.rejected = it->second;
    if (const auto it = problem_index.find(pic.session_index); it != problem_index.end()) {
      pic.residuals = view_residuals(p.sp->problem.views[it->second], s.mask, p.r.flange_T_camera, p.r.base_T_mask, camera, p.r.setup);
    }
    if (const auto image = view_image(p, k, pic.image_problem)) {
      try {
        pic.image_uri = thumbnail_data_uri(*image, kThumbnailWidthPx);
      } catch (const std::exception& e) {
        pic.image_problem = e.what();
      }
    }
    p.pictures.push_back(std::move(pic));
  }
}

json per_axis(const std::vector<ConvergenceStep>& steps, const std::function<Eigen::Vector3d(const ConvergenceStep&)>& f) {
  json axes = json::array({json::array(), json::array(), json::array()});
  for (const auto& s : steps) {
    const Eigen::Vector3d v = s.solved ? f(s) : Eigen::Vector3d::Constant(std::nan(""));
    for (std::size_t a = 0; a < 3; ++a) {
      axes[a].push_back(std::isfinite(v[static_cast<int>(a)]) ? json(v[static_cast<int>(a)]) : json(nullptr));
    }
  }
  return axes;
}

json positions_mm(const std::vector<core::Pose>& poses) {
  json x = json::array(), y = json::array(), z = json::array();
  for (const auto& q : poses) {
    x.push_back(q.translation().x() * 1e3);
    y.push_back(q.translation().y() * 1e3);
    z.push_back(q.translation().z() * 1e3);
  }
  return {{"x", x}, {"y", y}, {"z", z}};
}

json convergence_data(const Page& p) {
  const core::Pose& final_pose = p.r.flange_T_camera;
  json views = json::array();
  for (const auto& s : p.steps) views.push_back(s.views);
  return {{"views", views},
          {"translation_change_mm", per_axis(p.steps, [&](const ConvergenceStep& s) -> Eigen::Vector3d {
             return (s.flange_T_camera.translation() - final_pose.translation()) * 1e3;
           })},
          {"rotation_change_deg", per_axis(p.steps, [&](const ConvergenceStep& s) -> Eigen::Vector3d {
             // the left update of the standard deviations: about the flange axes
             return core::matrix_to_rotation_vector(s.flange_T_camera.linear() * final_pose.linear().transpose()) / kDeg;
           })},
          {"translation_stddev_mm",
           per_axis(p.steps, [](const ConvergenceStep& s) -> Eigen::Vector3d { return s.stddev.translation_m * 1e3; })},
          {"rotation_stddev_deg", per_axis(p.steps, [](const ConvergenceStep& s) -> Eigen::Vector3d { return s.stddev.rotation_deg; })}};
}

}  // namespace

Page compute_page(const ReportInput& in) {
  Page p;
  p.in = &in;
  p.r = io::parse_result(in.result_json, in.result_name);
  p.image_width_px = p.r.image_width_px;
  p.image_height_px = p.r.image_height_px;
  if (!in.session) return p;
  if (p.image_width_px <= 0) {
    p.image_width_px = in.session->image_width_px;
    p.image_height_px = in.session->image_height_px;
  }
  p.sp = io::session_problem(*in.session, in.detector);
  p.options = options_of(p.r, *in.session);
  p.steps = convergence(p.sp->problem, p.options);
  compute_pictures(p);
  return p;
}

nlohmann::ordered_json plot_data(const Page& p) {
  json d = json::object();
  if (!p.steps.empty()) d["convergence"] = convergence_data(p);
  json views = json::array(), rms = json::array();
  for (const auto& v : p.r.views) {
    views.push_back(v.view);
    rms.push_back(v.rms_px);
  }
  d["view_rms"] = {{"view", views}, {"rms_px", rms}};
  // The axes the camera mount's rotation is about (flange in eye_in_hand, base in eye_to_hand).
  d["camera_axes"] = p.r.setup == core::Setup::kEyeInHand ? "flange" : "base";
  if (p.in->session) {
    std::vector<core::Pose> visited;
    for (const auto& v : p.in->session->views) visited.push_back(v.base_T_flange);
    d["poses"]["visited"] = positions_mm(visited);
    d["poses"]["planned"] = p.in->session->plan ? positions_mm(p.in->session->plan->base_T_flange) : json(nullptr);
    // What is fixed in the cell, in the base frame: the mask (eye_in_hand) or the camera (eye_to_hand).
    if (p.r.setup == core::Setup::kEyeInHand) {
      d["poses"]["mask"] = positions_mm({p.r.base_T_mask});
    } else {
      d["poses"]["camera"] = positions_mm({p.r.flange_T_camera});
    }
  }
  return d;
}

std::string pm(double v, double sd, int decimals) { return fixed(v, decimals) + " &plusmn; " + fixed(sd, decimals); }
std::string absent(const std::string& what) { return "<p class=\"absent\">" + esc(what) + "</p>"; }
std::string row(std::initializer_list<std::string> cells) {
  std::string s = "<tr>";
  bool first = true;
  for (const auto& c : cells) {
    s += first ? "<th>" + c + "</th>" : "<td class=\"num\">" + c + "</td>";
    first = false;
  }
  return s + "</tr>";
}

}  // namespace handeye::report::detail
