// The calibration report's figures against independent ground truth (residuals of observations
// whose offsets the test injected, convergence against the full solve) and the page's content:
// every section, its figures, self-contained, the sections of a newer solver shown when present.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <random>
#include <regex>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/files.hpp"
#include "handeye/report/report.hpp"
#include "handeye/report/report_data.hpp"

using namespace handeye;
using json = nlohmann::ordered_json;
namespace fs = std::filesystem;

namespace {

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_report_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

core::SyntheticSceneOptions scene_options(int views, std::uint64_t seed) {
  core::SyntheticSceneOptions o;
  o.plan = core::SyntheticSceneOptions::Plan::kTiltedViews;
  o.mask_pose_taught = false;
  o.num_views = views;
  o.seed = seed;
  o.pixel_noise_px = 0.3;
  o.camera.k1 = -0.12;  // a real lens: barrel distortion and square pixels off 1:1
  o.camera.k2 = 0.03;
  o.camera.pixel_size_m = Eigen::Vector2d(3.45e-6, 3.50e-6);
  return o;
}

// A session as the procedure records it: points, the plan (one planned pose more than visited:
// a view that was skipped), the scene's camera as the initial guess.
io::Session session_of(const core::SyntheticScene& scene, const core::SyntheticSceneOptions& o, const fs::path& dir) {
  io::Session s;
  s.file = dir / "session.json";
  s.image_width_px = o.image_width_px;
  s.image_height_px = o.image_height_px;
  s.camera = scene.problem.camera;
  s.mask = o.mask;
  for (const core::View& v : scene.problem.views) s.views.push_back({v.base_T_flange, v.points, std::nullopt});
  io::SessionPlan plan{"tilted", scene.true_base_T_flange};
  plan.base_T_flange.push_back(core::make_pose(Eigen::Matrix3d::Identity(), {0.62, -0.05, 0.41}));
  s.plan = plan;
  return s;
}

std::string solve_to_json(const io::Session& s, const core::CalibrationOptions& opt) {
  const io::SessionProblem sp = io::session_problem(s, {});
  return io::result_to_json(core::calibrate(sp.problem, opt), sp.context);
}

// The figures the page embeds for its script.
json embedded_data(const std::string& html) {
  const std::string open = "<script id=\"report-data\" type=\"application/json\">";
  const std::size_t a = html.find(open);
  const std::size_t b = html.find("</script>", a);
  if (a == std::string::npos || b == std::string::npos) return json();
  return json::parse(html.substr(a + open.size(), b - a - open.size()));
}

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t i = text.find(what); i != std::string::npos; i = text.find(what, i + what.size())) ++n;
  return n;
}

// RFC 4648 base64, written here independently of the report's encoder.
std::vector<unsigned char> base64_decode(const std::string& text) {
  std::vector<unsigned char> out;
  unsigned buffer = 0;
  int bits = 0;
  for (const char c : text) {
    int v;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+') v = 62;
    else if (c == '/') v = 63;
    else break;  // '=' padding ends it
    buffer = buffer << 6 | static_cast<unsigned>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<unsigned char>(buffer >> bits & 0xff));
    }
  }
  return out;
}

vision::Image gradient_image(int w, int h) {
  vision::Image img = vision::make_mono_image(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) img.pixels[static_cast<std::size_t>(v * w + u)] = static_cast<std::uint8_t>((u * 255) / w);
  return img;
}

}  // namespace

TEST(ReportData, ResidualsAreTheOffsetsAddedToExactProjections) {
  const core::SyntheticSceneOptions o = scene_options(6, 21);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> g(0.0, 0.8);
  for (std::size_t k = 0; k < scene.exact.views.size(); ++k) {
    core::View view = scene.exact.views[k];
    view.base_T_flange = scene.true_base_T_flange[k];
    std::vector<Eigen::Vector2d> offsets;
    double sum = 0;
    for (auto& p : view.points) {
      offsets.emplace_back(g(rng), g(rng));
      p.px += offsets.back();
      sum += offsets.back().squaredNorm();
    }
    const report::ViewResiduals r =
        report::view_residuals(view, o.mask, scene.true_flange_T_camera, scene.true_base_T_mask, scene.true_camera);
    ASSERT_EQ(r.points.size(), view.points.size());
    EXPECT_EQ(r.behind_camera, 0);
    for (std::size_t i = 0; i < r.points.size(); ++i) {
      const Eigen::Vector2d d = r.points[i].observed_px - r.points[i].predicted_px;
      EXPECT_NEAR(d.x(), offsets[i].x(), 1e-7) << "view " << k << " point " << i;
      EXPECT_NEAR(d.y(), offsets[i].y(), 1e-7) << "view " << k << " point " << i;
      EXPECT_EQ(r.points[i].row, view.points[i].row);
    }
    EXPECT_NEAR(r.rms_px, std::sqrt(sum / static_cast<double>(offsets.size())), 1e-7);
  }
  // A result that puts the mask behind the camera counts those points instead of projecting them.
  core::View view = scene.exact.views[0];
  const core::Pose flipped = scene.true_flange_T_camera * core::make_pose(core::axis_rotation(core::Axis::kX, M_PI), {0, 0, 0});
  const report::ViewResiduals behind = report::view_residuals(view, o.mask, flipped, scene.true_base_T_mask, scene.true_camera);
  EXPECT_EQ(behind.behind_camera, static_cast<int>(view.points.size()));
  EXPECT_TRUE(behind.points.empty());
}

TEST(ReportData, OptionsOfReproduceTheModelTheResultWasSolvedWith) {
  const core::SyntheticSceneOptions o = scene_options(8, 3);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  io::Session s = session_of(scene, o, "DIR");
  s.flange_translation_sigma_m = 2e-5;
  using core::IntrinsicSetting;
  const auto setting = [](bool on) { return on ? IntrinsicSetting::kEstimate : IntrinsicSetting::kHold; };
  for (int variant = 0; variant < 3; ++variant) {
    core::CalibrationOptions opt;
    opt.intrinsics.principal_point = setting(variant >= 1);
    opt.intrinsics.k1 = opt.intrinsics.k2 = setting(variant >= 2);
    opt.intrinsics.focal_length = setting(variant != 1);
    opt.intrinsics.aspect = IntrinsicSetting::kHold;
    const io::StoredResult r = io::parse_result(solve_to_json(s, opt), "r.json");
    const core::CalibrationOptions back = report::options_of(r, s);
    EXPECT_EQ(back.intrinsics.principal_point, opt.intrinsics.principal_point) << variant;
    EXPECT_EQ(back.intrinsics.k1, opt.intrinsics.k1) << variant;
    EXPECT_EQ(back.intrinsics.k2, opt.intrinsics.k2) << variant;
    EXPECT_EQ(back.intrinsics.focal_length, opt.intrinsics.focal_length) << variant;
    EXPECT_EQ(back.intrinsics.aspect, IntrinsicSetting::kHold);
    EXPECT_TRUE(back.refine);
    ASSERT_TRUE(io::session_problem(s, {}).problem.flange_pose_sigma.has_value());  // the declared sigma reaches the solve
    EXPECT_DOUBLE_EQ(io::session_problem(s, {}).problem.flange_pose_sigma->translation_m, 2e-5);
    EXPECT_TRUE(report::camera_of(r, s).pixel_size_m.has_value());
  }
}

TEST(ReportData, ConvergenceSolvesEachPrefixAndEndsAtTheFullSolve) {
  const core::SyntheticSceneOptions o = scene_options(12, 8);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const io::Session s = session_of(scene, o, "DIR");
  core::CalibrationOptions opt;
  const io::StoredResult r = io::parse_result(solve_to_json(s, opt), "r.json");
  const io::SessionProblem sp = io::session_problem(s, {});
  const std::vector<report::ConvergenceStep> steps = report::convergence(sp.problem, report::options_of(r, s));
  ASSERT_EQ(steps.size(), 12u - report::kConvergenceMinViews + 1);
  for (std::size_t i = 0; i < steps.size(); ++i) EXPECT_EQ(steps[i].views, report::kConvergenceMinViews + static_cast<int>(i));
  // The last step is the result (same views, same model).
  ASSERT_TRUE(steps.back().solved) << steps.back().refused;
  EXPECT_LT(core::translation_error_m(steps.back().flange_T_camera, r.flange_T_camera), 1e-10);
  EXPECT_LT(core::rotation_error_deg(steps.back().flange_T_camera, r.flange_T_camera), 1e-8);
  EXPECT_LT((steps.back().stddev.translation_m - r.stddev.translation_m).norm(), 1e-12);
  // Each prefix is its own solve: compared with a solve of the first k views done here.
  const int k = 6;
  core::CalibrationProblem first = sp.problem;
  first.views.resize(k);
  const core::CalibrationResult direct = core::calibrate(first, report::options_of(r, s));
  const report::ConvergenceStep& step = steps[static_cast<std::size_t>(k - report::kConvergenceMinViews)];
  ASSERT_TRUE(step.solved) << step.refused;
  EXPECT_LT(core::translation_error_m(step.flange_T_camera, direct.flange_T_camera), 1e-12);
  // With twice the views, the translation uncertainty shrinks by about sqrt(2) (views alike), more
  // where the few views' own scatter scaled their stddevs up (core::NoiseModelOptions): between 1.1
  // and 4 times on the largest axis.
  const double ratio = step.stddev.translation_m.maxCoeff() / steps.back().stddev.translation_m.maxCoeff();
  EXPECT_GT(ratio, 1.1);
  EXPECT_LT(ratio, 4.0);
  // Fewer views than the minimum: no steps; a refused prefix keeps its reason.
  core::CalibrationProblem two = sp.problem;
  two.views.resize(2);
  EXPECT_TRUE(report::convergence(two, {}).empty());
  core::CalibrationProblem same_pose = sp.problem;
  for (auto& v : same_pose.views) v.base_T_flange = same_pose.views[0].base_T_flange;
  same_pose.views.resize(4);
  const auto refused = report::convergence(same_pose, {});
  ASSERT_EQ(refused.size(), 2u);
  EXPECT_FALSE(refused[0].solved);
  EXPECT_FALSE(refused[0].refused.empty());
}

TEST(ReportPage, IsSelfContainedAndCarriesEverySectionAndItsFigures) {
  const core::SyntheticSceneOptions o = scene_options(9, 4);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const io::Session s = session_of(scene, o, "DIR");
  report::ReportInput in;
  in.result_json = solve_to_json(s, {});
  in.result_name = "state/history/20250101T000000Z.json";
  in.session = s;
  std::vector<vision::Image> frames;
  for (std::size_t k = 0; k < s.views.size(); ++k) frames.push_back(gradient_image(o.image_width_px, o.image_height_px));
  in.images = frames;
  in.frames.flange = "tool0";
  in.generator = "report_test";
  const std::string html = report::render_report(in);

  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("Content-Security-Policy\" content=\"default-src 'none'"), std::string::npos);
  // Nothing is fetched: every src and href is a data: URI or a link within the page.
  const std::regex external(R"re((src|href)\s*=\s*"(?!data:|#)[^"]*")re");
  EXPECT_FALSE(std::regex_search(html, external));
  EXPECT_EQ(html.find("@import"), std::string::npos);
  for (const char* id : {"result", "budget", "model", "noise", "convergence", "residuals", "poses", "exports"}) {
    EXPECT_NE(html.find(std::string("<section id=\"") + id + "\""), std::string::npos) << id;
  }
  for (const char* plot : {"conv-t", "conv-r", "sd-t", "sd-r", "rms", "pose-xy", "pose-xz"}) {
    EXPECT_NE(html.find(std::string("id=\"") + plot + "\""), std::string::npos) << plot;
  }
  // Verdict, error budget, camera.model, noise: this solver writes them; the jackknife and the
  // leave-one-out validation come from core::leave_one_out, which solve_to_json does not run.
  EXPECT_EQ(count(html, "not in this result"), 2u);
  EXPECT_NE(html.find("detection_noise_px"), std::string::npos);
  EXPECT_NE(html.find("pixel_sigma_px"), std::string::npos);
  // The exports, with the frame names given.
  EXPECT_NE(html.find("robot_effector_frame: tool0"), std::string::npos);
  EXPECT_NE(html.find("&lt;joint name=&quot;tool0_to_camera&quot; type=&quot;fixed&quot;&gt;"), std::string::npos);
  EXPECT_NE(html.find("camera_matrix: !!opencv-matrix"), std::string::npos);

  const json d = embedded_data(html);
  ASSERT_TRUE(d.is_object());
  ASSERT_EQ(d["convergence"]["views"].size(), 9u - report::kConvergenceMinViews + 1);
  EXPECT_EQ(d["convergence"]["views"].back(), 9);
  for (const char* series : {"translation_change_mm", "rotation_change_deg", "translation_stddev_mm", "rotation_stddev_deg"}) {
    ASSERT_EQ(d["convergence"][series].size(), 3u) << series;
    EXPECT_EQ(d["convergence"][series][0].size(), d["convergence"]["views"].size()) << series;
  }
  // The last estimate is the result: its change is 0; its stddev the result's, in mm.
  const io::StoredResult r = io::parse_result(in.result_json, in.result_name);
  EXPECT_NEAR(d["convergence"]["translation_change_mm"][2].back().get<double>(), 0.0, 1e-9);
  EXPECT_NEAR(d["convergence"]["translation_stddev_mm"][1].back().get<double>(), r.stddev.translation_m.y() * 1e3, 1e-9);
  ASSERT_EQ(d["view_rms"]["rms_px"].size(), r.views.size());
  EXPECT_DOUBLE_EQ(d["view_rms"]["rms_px"][3].get<double>(), r.views[3].rms_px);
  EXPECT_EQ(d["poses"]["visited"]["x"].size(), s.views.size());
  EXPECT_EQ(d["poses"]["planned"]["x"].size(), s.plan->base_T_flange.size());
  EXPECT_NEAR(d["poses"]["visited"]["z"][4].get<double>(), s.views[4].base_T_flange.translation().z() * 1e3, 1e-9);

  // One thumbnail per view: a JPEG at most 480 px wide, of the image's proportions.
  EXPECT_EQ(count(html, "href=\"data:image/jpeg;base64,"), s.views.size());
  const std::size_t a = html.find("data:image/jpeg;base64,") + 23;
  const cv::Mat jpeg = cv::imdecode(base64_decode(html.substr(a, html.find('"', a) - a)), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(jpeg.empty());
  EXPECT_EQ(jpeg.cols, 480);
  EXPECT_EQ(jpeg.rows, 480 * o.image_height_px / o.image_width_px);
  // One residual vector per used point.
  EXPECT_EQ(count(html, "<line x1="), static_cast<std::size_t>(r.points_used));
}

TEST(ReportPage, SectionsOfANewerSolverAreShownInsteadOfAbsent) {
  const core::SyntheticSceneOptions o = scene_options(7, 9);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const io::Session s = session_of(scene, o, "DIR");
  json j = json::parse(solve_to_json(s, {}));
  j["verdict"] = {{"usable", true}, {"summary", "robot pose error dominates (0.4 mm per view)"}};
  j["error_budget"] = {{"detection_noise_px", 0.12}, {"robot_pose_mm", 0.4}, {"model_misfit_px", 0.02}};
  j["camera"]["model"] = {{"principal_point", "estimated: 26 px from the nominal"}};
  j["noise"] = {{"pixel_sigma_px", 0.31}};
  j["jackknife"] = {{"translation_m", {0.001, 0.002, 0.003}}};
  j["something_new"] = {{"figure", 42}};
  report::ReportInput in;
  in.result_json = j.dump(2);
  in.result_name = "r.json";
  in.session = s;
  const std::string html = report::render_report(in);
  EXPECT_EQ(count(html, "not in this result"), 1u);  // only the leave-one-out validation is missing
  for (const char* shown : {"robot pose error dominates (0.4 mm per view)", "detection_noise_px", "estimated: 26 px from the nominal",
                            "pixel_sigma_px", "[0.001,0.002,0.003]", "something_new", "42"}) {
    EXPECT_NE(html.find(shown), std::string::npos) << shown;
  }
}

TEST(ReportPage, WithoutItsSessionSaysWhatIsUnavailable) {
  const core::SyntheticSceneOptions o = scene_options(7, 12);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  report::ReportInput in;
  in.result_json = solve_to_json(session_of(scene, o, "DIR"), {});
  in.result_name = "somewhere/result.json";
  const std::string html = report::render_report(in);
  EXPECT_NE(html.find("Unavailable: this result&#39;s session is not at hand"), std::string::npos);
  EXPECT_NE(html.find("Per-point residuals unavailable"), std::string::npos);
  EXPECT_EQ(html.find("id=\"conv-t\""), std::string::npos);
  EXPECT_NE(html.find("id=\"rms\""), std::string::npos);  // the per-view RMS is in the result itself
  const json d = embedded_data(html);
  EXPECT_FALSE(d.contains("convergence"));
  EXPECT_FALSE(d.contains("poses"));
  // A malformed result is refused with the file named, never half a page.
  in.result_json = "{\"format\": \"handeye-result/1\"}";
  try {
    (void)report::render_report(in);
    FAIL() << "a result without flange_T_camera made a page";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("somewhere/result.json: flange_T_camera: missing"), std::string::npos) << e.what();
  }
}

TEST(ReportCommand, FindsTheSessionOfAStoredResultAndKeepsThePreviousPageOnFailure) {
  // The daemon's state layout: history/STAMP.json, sessions/STAMP/session.json, result.json.
  const fs::path state = fresh_dir("command");
  const core::SyntheticSceneOptions o = scene_options(7, 2);
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  const io::Session s = session_of(scene, o, state / "sessions" / "20250101T000000Z");
  fs::create_directories(state / "sessions" / "20250101T000000Z");
  fs::create_directories(state / "history");
  io::write_file_atomic(s.file, io::session_to_json(s));
  const std::string result = solve_to_json(s, {});
  io::write_file_atomic(state / "history" / "20250101T000000Z.json", result);
  io::write_file_atomic(state / "result.json", result);

  for (const fs::path& input : {state / "result.json", state / "history" / "20250101T000000Z.json"}) {
    cli::ReportArgs args;
    args.input = input;
    args.output = state / "page.html";
    std::ostringstream out, err;
    ASSERT_EQ(cli::run_report(args, out, err), cli::kExitOk) << err.str();
    const std::string html = io::read_file(args.output);
    EXPECT_NE(html.find("id=\"conv-t\""), std::string::npos) << input << ": the session was not found";
    EXPECT_NE(html.find(s.file.string()), std::string::npos);
  }
  // A session directory without a result is solved first.
  cli::ReportArgs from_session;
  from_session.input = state / "sessions" / "20250101T000000Z";
  from_session.output = state / "solved.html";
  std::ostringstream out, err;
  ASSERT_EQ(cli::run_report(from_session, out, err), cli::kExitOk) << err.str();
  EXPECT_NE(io::read_file(from_session.output).find("solved from"), std::string::npos);

  // A result alone: the page says what is missing, and the command says so on stderr.
  const fs::path alone = fresh_dir("alone");
  io::write_file_atomic(alone / "r.json", result);
  cli::ReportArgs lone;
  lone.input = alone / "r.json";
  lone.output = alone / "r.html";
  std::ostringstream out2, err2;
  ASSERT_EQ(cli::run_report(lone, out2, err2), cli::kExitOk);
  EXPECT_NE(err2.str().find("no session found"), std::string::npos) << err2.str();

  // Failures: the exit status says which, and the previous page is untouched.
  const std::string before = io::read_file(state / "page.html");
  io::write_file_atomic(alone / "bad.json", "{\"format\": \"handeye-result/1\", \"flange_T_camera\": 3}");
  cli::ReportArgs bad;
  bad.input = alone / "bad.json";
  bad.output = state / "page.html";
  std::ostringstream o3, e3;
  EXPECT_EQ(cli::run_report(bad, o3, e3), cli::kExitDataError);
  EXPECT_NE(e3.str().find("bad.json: flange_T_camera: expected an object"), std::string::npos) << e3.str();
  bad.input = alone / "missing.json";
  EXPECT_EQ(cli::run_report(bad, o3, e3), cli::kExitNoInput);
  bad.input = state / "result.json";
  bad.output = state / "no" / "such" / "dir" / "page.html";
  EXPECT_EQ(cli::run_report(bad, o3, e3), cli::kExitCantCreate);
  EXPECT_EQ(io::read_file(state / "page.html"), before);
  // A session that cannot be read is 66 by the error's kind, not by its text: here its session.json
  // is a directory (before: 65, the message did not say "cannot be opened").
  cli::ReportArgs unreadable;
  unreadable.input = state / "result.json";
  fs::create_directories(alone / "dir_session" / "session.json");
  unreadable.session = alone / "dir_session";
  unreadable.output = alone / "unreadable.html";
  std::ostringstream o4, e4;
  EXPECT_EQ(cli::run_report(unreadable, o4, e4), cli::kExitNoInput) << e4.str();
  EXPECT_NE(e4.str().find("not a regular file"), std::string::npos) << e4.str();
  fs::remove_all(state);
  fs::remove_all(alone);
}

// An eye-to-hand result's page names its mounts as setup.hpp does (issue 13): base_T_camera (in the
// base frame, rotation stddevs about the base axes) and flange_T_mask (in the flange frame), the
// convergence estimates base_T_camera, the plot data say so, and the fixed thing the poses plot
// marks is the camera, at the result's base_T_camera. The eye-in-hand page keeps its names.
TEST(ReportPage, AnEyeToHandResultNamesBaseTCameraAndFlangeTMask) {
  core::SyntheticSceneOptions o = scene_options(8, 12);
  const core::SyntheticSceneOptions cell = core::SyntheticSceneOptions::eye_to_hand();
  o.setup = cell.setup;
  o.flange_T_camera = cell.flange_T_camera;
  o.base_T_mask = cell.base_T_mask;
  const core::SyntheticScene scene = core::make_synthetic_scene(o);
  io::Session s = session_of(scene, o, "DIR");
  s.setup = core::Setup::kEyeToHand;
  report::ReportInput in;
  in.result_json = solve_to_json(s, {});
  in.result_name = "state/result.json";
  in.session = s;
  in.generator = "report_test";
  const std::string html = report::render_report(in);
  EXPECT_NE(html.find("<h3>base_T_camera (the camera frame in the base frame; &plusmn; one standard deviation)</h3>"), std::string::npos);
  EXPECT_NE(html.find("rotation stddev about the base axes (deg)"), std::string::npos);
  EXPECT_NE(html.find("<h3>flange_T_mask (the mask frame in the flange frame; estimated)</h3>"), std::string::npos);
  EXPECT_NE(html.find("estimating base_T_camera"), std::string::npos);
  EXPECT_NE(html.find("set-up eye_to_hand"), std::string::npos);
  EXPECT_EQ(html.find("<h3>flange_T_camera"), std::string::npos);
  EXPECT_EQ(html.find("<h3>base_T_mask"), std::string::npos);
  const json d = embedded_data(html);
  ASSERT_TRUE(d.is_object());
  EXPECT_EQ(d["camera_axes"], "base");
  EXPECT_FALSE(d["poses"].contains("mask"));
  const io::StoredResult r = io::parse_result(in.result_json, in.result_name);
  ASSERT_EQ(d["poses"]["camera"]["z"].size(), 1u);
  EXPECT_NEAR(d["poses"]["camera"]["z"][0].get<double>(), r.flange_T_camera.translation().z() * 1e3, 1e-9);
  EXPECT_NEAR(r.flange_T_camera.translation().z(), scene.true_flange_T_camera.translation().z(), 0.01);  // the camera, 1.3 m up

  const core::SyntheticSceneOptions ih = scene_options(8, 12);
  const io::Session in_hand = session_of(core::make_synthetic_scene(ih), ih, "DIR");
  report::ReportInput ii;
  ii.result_json = solve_to_json(in_hand, {});
  ii.result_name = "state/result.json";
  ii.session = in_hand;
  const std::string ih_html = report::render_report(ii);
  EXPECT_NE(ih_html.find("<h3>flange_T_camera (the camera frame in the flange frame; &plusmn; one standard deviation)</h3>"), std::string::npos);
  EXPECT_NE(ih_html.find("<h3>base_T_mask (the mask frame in the base frame; estimated)</h3>"), std::string::npos);
  EXPECT_EQ(embedded_data(ih_html)["camera_axes"], "flange");
}
