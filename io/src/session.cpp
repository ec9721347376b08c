#include "handeye/io/session.hpp"

#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "handeye/core/rotation.hpp"

namespace handeye::io {

using json = nlohmann::ordered_json;

InputError::InputError(std::string file, std::string json_path, const std::string& problem)
    : std::runtime_error(file + ": " + (json_path.empty() ? std::string("(top level)") : json_path) + ": " + problem),
      file_(std::move(file)),
      json_path_(std::move(json_path)) {}

std::string to_string(MaskType type) {
  switch (type) {
    case MaskType::kDotGrid: return "dot_grid";
    case MaskType::kModifiedCircleGrid: return "modified_circle_grid";
    case MaskType::kChessboard: return "chessboard";
  }
  return "?";
}

namespace {

// A JSON value with the path that led to it, for messages.
class Node {
 public:
  Node(const json& j, std::string path, const std::string& file) : j_(j), path_(std::move(path)), file_(file) {}

  [[noreturn]] void fail(const std::string& problem) const { throw InputError(file_, path_, problem); }

  bool has(const char* key) const { return j_.is_object() && j_.contains(key); }

  Node operator[](const char* key) const {
    if (!j_.is_object()) fail("expected an object");
    if (!j_.contains(key)) throw InputError(file_, child_path(key), "missing (required)");
    return Node(j_.at(key), child_path(key), file_);
  }
  Node at(std::size_t i) const { return Node(j_.at(i), path_ + "[" + std::to_string(i) + "]", file_); }
  std::size_t size() const { return j_.size(); }

  void only_keys(std::initializer_list<const char*> allowed) const {
    if (!j_.is_object()) fail("expected an object");
    std::set<std::string> ok(allowed.begin(), allowed.end());
    for (const auto& [k, v] : j_.items()) {
      (void)v;
      if (!ok.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        throw InputError(file_, child_path(k.c_str()), "unknown key (allowed here: " + list + ")");
      }
    }
  }

  double number() const {
    if (!j_.is_number()) fail("expected a number, got " + describe());
    const double v = j_.get<double>();
    if (!std::isfinite(v)) fail("expected a finite number");
    return v;
  }
  double positive() const {
    const double v = number();
    if (!(v > 0)) fail("must be positive, got " + std::to_string(v));
    return v;
  }
  int integer(int min_value) const {
    if (!j_.is_number_integer()) fail("expected an integer, got " + describe());
    const auto v = j_.get<long long>();
    if (v < min_value || v > 1000000) fail("must be an integer >= " + std::to_string(min_value) + ", got " + std::to_string(v));
    return static_cast<int>(v);
  }
  std::string string() const {
    if (!j_.is_string()) fail("expected a string, got " + describe());
    return j_.get<std::string>();
  }
  Node array() const {
    if (!j_.is_array()) fail("expected an array, got " + describe());
    return *this;
  }
  template <int N>
  Eigen::Matrix<double, N, 1> vec() const {
    if (!j_.is_array() || j_.size() != N) {
      fail("expected an array of " + std::to_string(N) + " numbers, got " + describe());
    }
    Eigen::Matrix<double, N, 1> v;
    for (int i = 0; i < N; ++i) v[i] = at(static_cast<std::size_t>(i)).number();
    return v;
  }

  core::Pose pose() const {
    only_keys({"translation_m", "quaternion_xyzw", "matrix"});
    const Eigen::Vector3d t = (*this)["translation_m"].vec<3>();
    const Node qn = (*this)["quaternion_xyzw"];
    const Eigen::Vector4d q = qn.vec<4>();
    if (std::abs(q.norm() - 1.0) > 1e-3) {
      qn.fail("quaternion must have unit norm (got norm " + std::to_string(q.norm()) + ")");
    }
    return core::pose_from_translation_quaternion(t, q);
  }

  const std::string& path() const { return path_; }

 private:
  std::string child_path(const char* key) const { return path_.empty() ? key : path_ + "." + key; }
  std::string describe() const {
    if (j_.is_array()) return "an array of " + std::to_string(j_.size());
    if (j_.is_object()) return "an object";
    if (j_.is_string()) return "the string \"" + j_.get<std::string>() + "\"";
    if (j_.is_null()) return "null";
    if (j_.is_boolean()) return j_.get<bool>() ? "true" : "false";
    return j_.dump();
  }

  const json& j_;
  std::string path_;
  const std::string& file_;
};

json pose_json(const core::Pose& p, bool with_matrix) {
  const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(p.linear());
  json j;
  j["translation_m"] = {p.translation().x(), p.translation().y(), p.translation().z()};
  j["quaternion_xyzw"] = {q[0], q[1], q[2], q[3]};
  if (with_matrix) {
    json m = json::array();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) m.push_back(p.matrix()(r, c));
    j["matrix"] = m;
  }
  return j;
}

json vec_json(const Eigen::VectorXd& v) {
  json a = json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

}  // namespace

Session parse_session(const std::string& text, const std::filesystem::path& file) {
  const std::string file_name = file.string();
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for number overflow
    throw InputError(file_name, "", std::string("not valid JSON: ") + e.what());
  }
  Node root(doc, "", file_name);
  root.only_keys({"format", "camera", "mask", "views", "flange_pose_sigma", "comment"});
  const std::string format = root["format"].string();
  if (format != kSessionFormat) {
    root["format"].fail("unsupported format \"" + format + "\" (this version reads \"" + kSessionFormat + "\")");
  }
  Session s;
  s.file = file;

  const Node cam = root["camera"];
  cam.only_keys({"image_size_px", "principal_point_px", "focal_length_px", "pixel_size_m", "scale_factor_x"});
  const Node size = cam["image_size_px"];
  const Eigen::Vector2d wh = size.vec<2>();
  if (!(wh.x() >= 1 && wh.y() >= 1) || wh.x() != std::floor(wh.x()) || wh.y() != std::floor(wh.y())) {
    size.fail("expected two positive integers [width, height]");
  }
  s.image_width_px = static_cast<int>(wh.x());
  s.image_height_px = static_cast<int>(wh.y());
  s.camera.principal_point_px = cam["principal_point_px"].vec<2>();
  s.camera.focal_length_px = cam["focal_length_px"].positive();
  if (cam.has("pixel_size_m")) {
    const Node ps = cam["pixel_size_m"];
    const Eigen::Vector2d v = ps.vec<2>();
    if (!(v.x() > 0 && v.y() > 0)) ps.fail("pixel sizes must be positive");
    s.camera.pixel_size_m = v;
  }
  if (cam.has("scale_factor_x")) s.camera.scale_factor_x = cam["scale_factor_x"].positive();

  const Node mask = root["mask"];
  mask.only_keys({"type", "rows", "cols", "pitch_m", "base_T_mask"});
  const std::string type = mask["type"].string();
  if (type == "dot_grid") {
    s.mask_type = MaskType::kDotGrid;
  } else if (type == "modified_circle_grid") {
    s.mask_type = MaskType::kModifiedCircleGrid;
  } else if (type == "chessboard") {
    s.mask_type = MaskType::kChessboard;
  } else {
    mask["type"].fail("unknown mask type \"" + type + "\" (dot_grid, modified_circle_grid or chessboard)");
  }
  s.mask.rows = mask["rows"].integer(2);
  s.mask.cols = mask["cols"].integer(2);
  s.mask.pitch_m = mask["pitch_m"].positive();
  if (mask.has("base_T_mask")) s.base_T_mask = mask["base_T_mask"].pose();

  if (root.has("flange_pose_sigma")) {
    const Node fs = root["flange_pose_sigma"];
    fs.only_keys({"translation_m", "rotation_deg"});
    if (fs.has("translation_m")) s.flange_translation_sigma_m = fs["translation_m"].number();
    if (fs.has("rotation_deg")) s.flange_rotation_sigma_deg = fs["rotation_deg"].number();
    if (s.flange_translation_sigma_m < 0 || s.flange_rotation_sigma_deg < 0) fs.fail("sigmas must not be negative");
  }
  const Node views = root["views"].array();
  if (views.size() == 0) views.fail("no views");
  for (std::size_t k = 0; k < views.size(); ++k) {
    const Node v = views.at(k);
    v.only_keys({"base_T_flange", "points", "image", "comment"});
    SessionView sv;
    sv.base_T_flange = v["base_T_flange"].pose();
    if (v.has("points")) {
      const Node pts = v["points"].array();
      std::vector<core::PointObservation> obs;
      for (std::size_t i = 0; i < pts.size(); ++i) {
        const Node p = pts.at(i);
        p.only_keys({"row", "col", "px"});
        core::PointObservation o;
        o.row = p["row"].integer(0);
        o.col = p["col"].integer(0);
        if (o.row >= s.mask.rows) p["row"].fail("row " + std::to_string(o.row) + " is outside the mask (rows = " + std::to_string(s.mask.rows) + ")");
        if (o.col >= s.mask.cols) p["col"].fail("col " + std::to_string(o.col) + " is outside the mask (cols = " + std::to_string(s.mask.cols) + ")");
        o.px = p["px"].vec<2>();
        obs.push_back(o);
      }
      sv.points = std::move(obs);
    }
    if (v.has("image")) {
      const Node img = v["image"];
      const std::filesystem::path rel = img.string();
      if (rel.empty()) img.fail("empty path");
      if (rel.is_absolute()) img.fail("must be relative to the session's directory");
      sv.image = file.parent_path() / rel;
    }
    if (!sv.points && !sv.image) v.fail("a view needs \"points\" or \"image\"");
    s.views.push_back(std::move(sv));
  }
  return s;
}

Session load_session(const std::filesystem::path& dir_or_file) {
  std::filesystem::path file = dir_or_file;
  std::error_code ec;
  if (std::filesystem::is_directory(dir_or_file, ec)) file = dir_or_file / "session.json";
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file.string(), "", "cannot be opened (" + std::string(std::strerror(errno)) + ")");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_session(ss.str(), file);
}

std::string session_to_json(const Session& s) {
  json j;
  j["format"] = kSessionFormat;
  j["camera"]["image_size_px"] = {s.image_width_px, s.image_height_px};
  j["camera"]["principal_point_px"] = vec_json(s.camera.principal_point_px);
  j["camera"]["focal_length_px"] = s.camera.focal_length_px;
  if (s.camera.pixel_size_m) j["camera"]["pixel_size_m"] = vec_json(*s.camera.pixel_size_m);
  if (s.camera.scale_factor_x != 1.0) j["camera"]["scale_factor_x"] = s.camera.scale_factor_x;
  j["mask"]["type"] = to_string(s.mask_type);
  j["mask"]["rows"] = s.mask.rows;
  j["mask"]["cols"] = s.mask.cols;
  j["mask"]["pitch_m"] = s.mask.pitch_m;
  if (s.base_T_mask) j["mask"]["base_T_mask"] = pose_json(*s.base_T_mask, false);
  if (s.flange_translation_sigma_m > 0 || s.flange_rotation_sigma_deg > 0) {
    j["flange_pose_sigma"] = {{"translation_m", s.flange_translation_sigma_m}, {"rotation_deg", s.flange_rotation_sigma_deg}};
  }
  j["views"] = json::array();
  const std::filesystem::path dir = s.file.parent_path();
  for (const auto& v : s.views) {
    json jv;
    jv["base_T_flange"] = pose_json(v.base_T_flange, false);
    if (v.points) {
      jv["points"] = json::array();
      for (const auto& p : *v.points) jv["points"].push_back({{"row", p.row}, {"col", p.col}, {"px", {p.px.x(), p.px.y()}}});
    }
    if (v.image) jv["image"] = std::filesystem::relative(*v.image, dir).generic_string();
    j["views"].push_back(jv);
  }
  return j.dump(1) + "\n";
}

namespace {

// camera.model, noise, error_budget, weakest_direction, verdict, notes (issue 11).
void trust_json(const core::CalibrationResult& r, json& j) {
  json params = json::array();
  for (const core::IntrinsicChoice& c : r.model.parameters) {
    json e{{"parameter", core::to_string(c.parameter)}, {"estimated", c.estimated}, {"reason", core::to_string(c.reason)}};
    if (c.stddev > 0) e["stddev"] = c.stddev;
    if (c.plausible_range > 0) e["plausible_range"] = c.plausible_range;
    if (!c.confounded_with.empty()) e["confounded_with"] = c.confounded_with;
    if (c.loo_rms_other_px > 0) e["leave_one_view_out_rms_px"] = {{"chosen", c.loo_rms_px}, {"other", c.loo_rms_other_px}};
    params.push_back(e);
  }
  json candidates = json::array();
  for (const core::CandidateScore& c : r.model.candidates) {
    json e{{"estimates", c.spec.describe()}, {"leave_one_view_out_rms_px", c.loo_rms_px}, {"rms_px", c.rms_px},
           {"admissible", c.admissible}};
    if (!c.admissible) e["rejected_because"] = core::to_string(c.rejected_because);
    candidates.push_back(e);
  }
  j["camera"]["model"] = {{"estimates", r.model.chosen.describe()}, {"parameters", params}, {"candidates", candidates}};
  const core::VarianceComponents& v = r.noise;
  j["noise"] = {{"pixel_sigma_px", v.pixel_sigma_px},
                {"flange_translation_sigma_m", v.flange.translation_m},
                {"flange_rotation_sigma_deg", v.flange.rotation_deg},
                {"flange_origin", core::to_string(v.flange_origin)},
                {"flange_translation_unresolved", v.flange_translation_unresolved},
                {"flange_rotation_unresolved", v.flange_rotation_unresolved},
                {"flange_translation_at_bound", v.flange_translation_at_bound},
                {"flange_rotation_at_bound", v.flange_rotation_at_bound},
                {"redundancy", {{"pixel", v.redundancy_pixel}, {"flange_rotation", v.redundancy_flange_rotation},
                                {"flange_translation", v.redundancy_flange_translation}}}};
  const core::ErrorBudget& b = r.budget;
  j["error_budget"] = {{"detection_noise_px", b.detection_noise_px},
                       {"model_misfit_px", b.model_misfit_px},
                       {"robot_pose_translation_m", b.robot_pose_error.translation_m},
                       {"robot_pose_rotation_deg", b.robot_pose_error.rotation_deg},
                       {"robot_share_translation", b.robot_share_translation},
                       {"robot_share_rotation", b.robot_share_rotation},
                       {"systematic_variance_factor", b.systematic_variance_factor},
                       {"dominant", core::to_string(b.dominant)}};
  j["weighting"] = {{"chosen", core::to_string(r.weighting.chosen)}, {"compared", r.weighting.compared}};
  if (r.weighting.compared) {
    j["weighting"]["leave_one_view_out_rms_px"] = {{"noise_model", r.weighting.loo_rms_noise_model_px},
                                                   {"pixel_only", r.weighting.loo_rms_pixel_only_px}};
  }
  j["stddev_scatter"] = {{"view_scatter_ratio", r.refinement.view_scatter_ratio}, {"covariance_scale", r.refinement.covariance_scale}};
  const core::WeakestDirection& w = r.weakest;
  j["weakest_direction"] = {{"kind", w.kind == core::WeakestDirection::Kind::kRotation ? "rotation" : "translation"},
                            {"axis_camera", vec_json(w.axis_camera)},
                            {"nearest_camera_axis", std::string(1, "xyz"[static_cast<int>(w.nearest_camera_axis)])},
                            {"stddev", w.stddev},
                            {"effect_m", w.effect_m},
                            {"working_distance_m", w.working_distance_m},
                            {"ratio_to_median", w.ratio_to_median}};
  j["verdict"] = core::to_string(r.verdict);
  j["notes"] = r.notes;
}

}  // namespace

std::string result_to_json(const core::CalibrationResult& r, const ResultContext& ctx) {
  auto session_index = [&](int core_index) {
    return ctx.session_index.empty() ? core_index : ctx.session_index.at(static_cast<std::size_t>(core_index));
  };
  json j;
  j["format"] = kResultFormat;
  j["flange_T_camera"] = pose_json(r.flange_T_camera, true);
  j["base_T_mask"] = pose_json(r.base_T_mask, false);
  j["base_T_mask"]["estimated"] = r.mask_pose_estimated;
  j["camera"]["focal_length_px"] = r.camera.focal_length_px;
  j["camera"]["principal_point_px"] = vec_json(r.camera.principal_point_px);
  j["camera"]["radial_distortion_k1_k2"] = {r.camera.k1, r.camera.k2};
  j["camera"]["scale_factor_x"] = r.camera.scale_factor_x;
  json sd;
  sd["rotation_deg"] = vec_json(r.stddev.rotation_deg);
  sd["translation_m"] = vec_json(r.stddev.translation_m);
  sd["focal_length_px"] = r.stddev.focal_length_px;
  if (r.stddev.mask_rotation_deg) sd["base_T_mask"]["rotation_deg"] = vec_json(*r.stddev.mask_rotation_deg);
  if (r.stddev.mask_translation_m) sd["base_T_mask"]["translation_m"] = vec_json(*r.stddev.mask_translation_m);
  if (r.stddev.principal_point_px) sd["principal_point_px"] = vec_json(*r.stddev.principal_point_px);
  if (r.stddev.k1 || r.stddev.k2) {
    auto or_null = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
    sd["radial_distortion_k1_k2"] = {or_null(r.stddev.k1), or_null(r.stddev.k2)};
  }
  if (r.stddev.scale_factor_x) sd["scale_factor_x"] = *r.stddev.scale_factor_x;
  j["stddev"] = sd;
  j["reprojection_rms_px"] = r.reprojection_rms_px;
  j["reprojection_rms_reported_poses_px"] = r.refinement.rms_reported_px;
  j["leave_one_view_out_rms_px"] = r.loo_prediction_rms_px;
  trust_json(r, j);
  j["views_used"] = r.views_used;
  j["points_used"] = r.points_used;
  json used = json::array();
  for (std::size_t i = 0; i < r.views_used_index.size(); ++i) {
    used.push_back({{"view", session_index(r.views_used_index[i])},
                    {"rms_px", i < r.view_rms_px.size() ? r.view_rms_px[i] : 0.0}});
  }
  j["views"] = used;
  json rejected = json::array();
  std::vector<core::ViewRejection> all = ctx.views_rejected_before_solve;
  for (const auto& v : r.views_rejected) all.push_back({session_index(v.view), v.reason});
  std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.view < b.view; });
  for (const auto& v : all) rejected.push_back({{"view", v.view}, {"reason", v.reason}});
  j["views_rejected"] = rejected;
  j["stages"]["linear"]["flange_T_camera"] = pose_json(r.linear.flange_T_camera, true);
  j["stages"]["linear"]["base_T_mask"] = pose_json(r.linear.base_T_mask, false);
  j["stages"]["linear"]["focal_length_px"] = r.linear.focal_length_px;
  j["stages"]["linear"]["method"] = r.linear.method;
  j["stages"]["refined"] = r.refined;
  j["solver"]["iterations"] = r.refinement.iterations;
  j["solver"]["converged"] = r.refinement.converged;
  j["solver"]["huber_threshold_px"] = r.refinement.huber_threshold_px;
  j["solver"]["residual_sigma_px"] = r.refinement.sigma_px;
  if (ctx.leave_one_out) {
    const core::LeaveOneOut& l = *ctx.leave_one_out;
    auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
    nlohmann::json views = nlohmann::json::array();
    for (const auto& v : l.views) {
      nlohmann::json e{{"view", session_index(v.view)}, {"rotation_deg", v.rotation_deg}, {"translation_m", v.translation_m},
                       {"normalised", finite(v.normalised)}};
      if (!v.refused.empty()) e["refused"] = v.refused;
      views.push_back(e);
    }
    j["validation"]["leave_one_out"] = {{"max_rotation_deg", l.max_rotation_deg},
                                        {"max_translation_m", l.max_translation_m},
                                        {"max_normalised", finite(l.max_normalised)},
                                        {"worst_view", l.worst_view < 0 ? -1 : session_index(l.worst_view)},
                                        {"views", views}};
    if (l.folds_solved >= 3) {
      j["validation"]["leave_one_out"]["jackknife"] = {{"folds", l.folds_solved},
                                                       {"rotation_deg", vec_json(l.jackknife_rotation_deg)},
                                                       {"translation_m", vec_json(l.jackknife_translation_m)},
                                                       {"ratio_rotation", vec_json(l.jackknife_ratio_rotation)},
                                                       {"ratio_translation", vec_json(l.jackknife_ratio_translation)}};
    }
  }
  return j.dump(2) + "\n";
}

core::Pose result_flange_T_camera(const std::string& text, const std::string& file) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for number overflow
    throw InputError(file, "", std::string("not valid JSON: ") + e.what());
  }
  Node root(doc, "", file);
  if (root["format"].string() != kResultFormat) root["format"].fail(std::string("expected \"") + kResultFormat + "\"");
  return root["flange_T_camera"].pose();
}

}  // namespace handeye::io
