#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <sys/stat.h>

#include <array>
#include <cstdio>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;
using nlohmann::json;

namespace {

std::filesystem::path fresh_dir(const std::string& name) {
  const auto d = std::filesystem::temp_directory_path() / ("handeye_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

struct ProgramRun {
  int status;
  std::string out;
};

// Runs the real program; stderr folded into out.
ProgramRun run_program(const std::string& args) {
  const std::string cmd = std::string(HANDEYECTL_PATH) + " " + args + " 2>&1";
  ProgramRun r{0, {}};
  FILE* p = ::popen(cmd.c_str(), "r");
  std::array<char, 4096> buf{};
  while (p && std::fgets(buf.data(), buf.size(), p)) r.out += buf.data();
  const int st = p ? ::pclose(p) : -1;
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

}  // namespace

TEST(SolveCommand, SimulatedSessionSolvesWithinItsUncertainty) {
  for (const std::string plan : {"translations", "tilted"}) {
    const auto dir = fresh_dir("solve_" + plan);
    cli::SimulateArgs sim;
    sim.directory = dir;
    sim.plan = plan;
    sim.pixel_noise_px = 0.3;
    sim.seed = 21;
    std::ostringstream out, err;
    ASSERT_EQ(cli::run_simulate(sim, out, err), 0) << err.str();
    cli::SolveArgs args;
    args.session = dir;
    args.output = dir / "result.json";
    std::ostringstream rout, rerr;
    ASSERT_EQ(cli::run_solve(args, rout, rerr), 0) << rerr.str();
    const json r = json::parse(rout.str());
    EXPECT_EQ(r["format"], "handeye-result/1");
    EXPECT_EQ(json::parse(io::read_file(dir / "result.json")), r);
    const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
    for (int i = 0; i < 3; ++i) {
      const double est = r["flange_T_camera"]["translation_m"][i];
      const double sd = r["stddev"]["translation_m"][i];
      EXPECT_GT(sd, 0.0);
      EXPECT_LT(std::abs(est - truth.flange_T_camera.translation()[i]), 4 * sd) << plan << " axis " << i;
    }
    EXPECT_EQ(r["flange_T_camera"]["matrix"].size(), 16u);
    EXPECT_EQ(r["base_T_mask"]["estimated"], plan == "tilted");
    EXPECT_EQ(r["views_used"], 15);
    EXPECT_EQ(r["points_used"], 1500);
    EXPECT_TRUE(r["stages"]["linear"]["flange_T_camera"].contains("quaternion_xyzw"));
    EXPECT_NEAR(r["reprojection_rms_px"].get<double>(), 0.3 * std::sqrt(2.0), 0.05);
    std::filesystem::remove_all(dir);
  }
}

TEST(SolveCommand, ResultCarriesTheModelChoiceTheNoiseAndTheBudget) {
  // Issue 11's fields, typed values as docs/formats.md lists them.
  const auto dir = fresh_dir("solve_trust");
  cli::SimulateArgs sim;
  sim.directory = dir;
  sim.plan = "tilted";
  sim.pixel_noise_px = 0.3;
  sim.seed = 5;
  std::ostringstream out, err;
  ASSERT_EQ(cli::run_simulate(sim, out, err), 0) << err.str();
  cli::SolveArgs args;
  args.session = dir;
  args.estimate_distortion = true;  // a flag forces k1, k2 in
  std::ostringstream rout, rerr;
  ASSERT_EQ(cli::run_solve(args, rout, rerr), 0) << rerr.str();
  const json r = json::parse(rout.str());
  const json& model = r["camera"]["model"];
  ASSERT_EQ(model["parameters"].size(), 5u);
  for (const json& p : model["parameters"]) {
    const std::string name = p["parameter"];
    if (name == "k1" || name == "k2") {
      EXPECT_TRUE(p["estimated"].get<bool>()) << name;
      EXPECT_EQ(p["reason"], "forced_estimate") << name;
    }
    if (name == "focal_length") {
      EXPECT_EQ(p["reason"], "forced_estimate");
    }
  }
  EXPECT_GE(model["candidates"].size(), 2u);
  EXPECT_NE(model["estimates"].get<std::string>().find("k1, k2"), std::string::npos);
  EXPECT_EQ(r["stddev"]["radial_distortion_k1_k2"].size(), 2u);
  EXPECT_GT(r["stddev"]["radial_distortion_k1_k2"][0].get<double>(), 0.0);
  EXPECT_NEAR(r["noise"]["pixel_sigma_px"].get<double>(), 0.3, 0.03);
  EXPECT_EQ(r["noise"]["flange_origin"], "estimated");
  EXPECT_EQ(r["weighting"]["chosen"], "noise_model");
  EXPECT_EQ(r["error_budget"]["dominant"], "detection_noise");
  EXPECT_EQ(r["verdict"], "consistent");
  EXPECT_EQ(r["weakest_direction"]["axis_camera"].size(), 3u);
  EXPECT_FALSE(r["notes"].empty());
  // The jackknife beside the stddevs, and the words on stderr.
  EXPECT_EQ(r["validation"]["leave_one_out"]["jackknife"]["folds"], r["views_used"]);
  EXPECT_NE(rerr.str().find("camera model: f, k1, k2"), std::string::npos) << rerr.str();
  EXPECT_NE(rerr.str().find("jackknife"), std::string::npos) << rerr.str();
  std::filesystem::remove_all(dir);
}

TEST(SolveCommand, FailedSolveLeavesThePreviousResultIntact) {
  const auto dir = fresh_dir("keep");
  cli::SimulateArgs sim;
  sim.directory = dir;
  std::ostringstream o, e;
  ASSERT_EQ(cli::run_simulate(sim, o, e), 0);
  cli::SolveArgs args;
  args.session = dir;
  args.output = dir / "result.json";
  ASSERT_EQ(cli::run_solve(args, o, e), 0);
  const std::string before = io::read_file(dir / "result.json");
  // Make the session degenerate (every view keeps 3 points) and solve again to the same output.
  json s = json::parse(io::read_file(dir / "session.json"));
  for (auto& v : s["views"]) v["points"] = json(std::vector<json>(v["points"].begin(), v["points"].begin() + 3));
  io::write_file_atomic(dir / "session.json", s.dump());
  std::ostringstream out, err;
  EXPECT_EQ(cli::run_solve(args, out, err), cli::kExitDataError);
  EXPECT_NE(err.str().find("too few points"), std::string::npos) << err.str();
  EXPECT_EQ(io::read_file(dir / "result.json"), before);
  std::filesystem::remove_all(dir);
}

TEST(SolveCommand, ImageViewsWithoutADetectorAreRefusedClearly) {
  cli::SolveArgs args;
  args.session = std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10";
  std::ostringstream out, err;
  EXPECT_EQ(cli::run_solve(args, out, err), cli::kExitDataError);
  EXPECT_NE(err.str().find("views[0]: skipped"), std::string::npos) << err.str();
  EXPECT_NE(err.str().find("no view has usable points"), std::string::npos) << err.str();
}

TEST(HandeyectlProgram, ExitStatusesAndMessages) {
  const auto dir = fresh_dir("prog");
  ProgramRun r = run_program("solve " + (dir / "missing").string());
  EXPECT_EQ(r.status, cli::kExitNoInput) << r.out;
  EXPECT_NE(r.out.find("cannot be opened"), std::string::npos) << r.out;

  io::write_file_atomic(dir / "session.json", R"({"format": "handeye-session/1", "camera": {}})");
  r = run_program("solve " + dir.string());
  EXPECT_EQ(r.status, cli::kExitDataError);
  EXPECT_NE(r.out.find("session.json: camera.image_size_px: missing"), std::string::npos) << r.out;

  r = run_program("simulate " + dir.string() + " --views 6 --noise 0.2");
  EXPECT_EQ(r.status, 0) << r.out;
  r = run_program("solve " + dir.string() + " --truth " + (dir / "truth.json").string());
  EXPECT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find("\"format\": \"handeye-result/1\""), std::string::npos);
  EXPECT_NE(r.out.find("translation error"), std::string::npos);

  r = run_program("frobnicate");
  EXPECT_EQ(r.status, cli::kExitUsage);
  std::filesystem::remove_all(dir);
}

TEST(SolveCommand, RealDataSetDetectedAndSolvedJointly) {
  cli::SolveArgs args;
  args.session = std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10";
  args.detector = cli::default_image_detector();
  if (!args.detector) GTEST_SKIP() << "this build has no mask detection (vision library)";
  args.estimate_principal_point = true;
  args.estimate_aspect = true;
  args.huber_threshold_px = 1e9;
  std::ostringstream out, err;
  ASSERT_EQ(cli::run_solve(args, out, err), 0) << err.str();
  const json r = json::parse(out.str());
  EXPECT_EQ(r["views_used"], 15);
  EXPECT_EQ(r["points_used"], 1500);
  EXPECT_TRUE(r["base_T_mask"]["estimated"].get<bool>());
  // The data set's README: a joint least-squares fit with fx, fy, cx, cy free reaches 1.83 px; the
  // residual is mostly the robot's own pose error, so it cannot go much lower.
  const double rms = r["reprojection_rms_px"];
  EXPECT_LE(rms, 1.85);
  EXPECT_GT(rms, 1.5);
  // Focal length near the source's own intrinsic calibration (fx 542.3, fy 543.5).
  EXPECT_NEAR(r["camera"]["focal_length_px"].get<double>(), 543.5, 5.0);
}

TEST(HandeyectlProgram, DetectPrintsPointsAndWritesAnOverlay) {
  const auto dir = fresh_dir("detect");
  const std::string img = std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10/images/0.png";
  ProgramRun r = run_program("detect " + img + " --mask modified_circle_grid --rows 10 --cols 10 --pitch 0.0254 --overlay " +
                             (dir / "overlay.png").string());
  if (r.status == cli::kExitSoftware) GTEST_SKIP() << "this build has no mask detection";
  ASSERT_EQ(r.status, 0) << r.out;
  const json j = json::parse(r.out.substr(0, r.out.rfind('}') + 1));
  EXPECT_EQ(j["status"], "ok");
  EXPECT_EQ(j["points"].size(), 100u);
  EXPECT_LT(j["homography_rms_px"].get<double>(), 1.0);
  EXPECT_GT(std::filesystem::file_size(dir / "overlay.png"), 1000u);
  // A mask that is not in the image: rejected with the reason, exit 65.
  r = run_program("detect " + img + " --mask modified_circle_grid --rows 4 --cols 3 --pitch 0.0254");
  EXPECT_EQ(r.status, cli::kExitDataError) << r.out;
  EXPECT_NE(r.out.find("\"reason\""), std::string::npos) << r.out;
  std::filesystem::remove_all(dir);
}

// Issue 12, class 8: a session whose every point lies far outside the image is refused at the reader,
// exit 65, naming the view and the point (it solved to t_z = -6.9 m with exit 0).
TEST(HandeyectlProgram, PointsOutsideTheImageExit65NamingTheViewAndThePoint) {
  const auto dir = fresh_dir("outside");
  ASSERT_EQ(run_program("simulate " + dir.string() + " --views 8").status, 0);
  json s = json::parse(io::read_file(dir / "session.json"));
  const double w = s["camera"]["image_size_px"][0];
  for (auto& v : s["views"]) {
    for (auto& p : v["points"]) p["px"][0] = p["px"][0].get<double>() + 20 * w;
  }
  io::write_file_atomic(dir / "session.json", s.dump());
  io::write_file_atomic(dir / "previous.json", "previous");
  const ProgramRun r = run_program("solve " + dir.string() + " --output " + (dir / "previous.json").string());
  EXPECT_EQ(r.status, cli::kExitDataError) << r.out;
  EXPECT_NE(r.out.find("session.json: views[0].points[0].px: ["), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("is outside the image"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("\"format\": \"handeye-result/1\""), std::string::npos) << "a result was printed: " << r.out;
  EXPECT_EQ(io::read_file(dir / "previous.json"), "previous");
  std::filesystem::remove_all(dir);
}

// An image path naming a FIFO: refused by name, exit 66, and solve does not hang (it hung for ever).
TEST(HandeyectlProgram, AnImageNamingAFifoIsRefusedWithoutHanging) {
  const auto dir = fresh_dir("fifo_image");
  json s = json::parse(io::read_file(std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10/session.json"));
  s["views"] = json::array({s["views"][0]});
  s["views"][0]["image"] = "frame.png";
  io::write_file_atomic(dir / "session.json", s.dump());
  ASSERT_EQ(::mkfifo((dir / "frame.png").c_str(), 0600), 0);
  // Bounded by timeout(1): on a hang it exits 124 instead of blocking the suite.
  const std::string cmd = "timeout 20 " + std::string(HANDEYECTL_PATH) + " solve " + dir.string() + " 2>&1";
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  std::array<char, 4096> buf{};
  while (p && std::fgets(buf.data(), buf.size(), p)) out += buf.data();
  const int st = p ? ::pclose(p) : -1;
  const int status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  EXPECT_NE(status, 124) << "handeyectl solve hung on a FIFO";
  EXPECT_EQ(status, cli::kExitNoInput) << out;
  EXPECT_NE(out.find("views[0].image: " + (dir / "frame.png").string() + " is a FIFO, not a regular file"), std::string::npos) << out;
  std::filesystem::remove_all(dir);
}

// handeyectl simulate --setup eye_to_hand writes an eye_to_hand session and truth; solve reads it
// and the result names base_T_camera and flange_T_mask, within its stddevs of the truth.
TEST(SolveCommand, EyeToHandSimulatedSessionSolvesWithinItsUncertainty) {
  for (const std::string plan : {"translations", "tilted"}) {
    const auto dir = fresh_dir("solve_e2h_" + plan);
    cli::SimulateArgs sim;
    sim.directory = dir;
    sim.plan = plan;
    sim.setup = "eye_to_hand";
    sim.pixel_noise_px = 0.3;
    sim.seed = 23;
    std::ostringstream out, err;
    ASSERT_EQ(cli::run_simulate(sim, out, err), 0) << err.str();
    const json session = json::parse(io::read_file(dir / "session.json"));
    EXPECT_EQ(session["setup"], "eye_to_hand");
    EXPECT_EQ(session["mask"].contains("flange_T_mask"), plan == "translations");
    cli::SolveArgs args;
    args.session = dir;
    args.output = dir / "result.json";
    std::ostringstream rout, rerr;
    ASSERT_EQ(cli::run_solve(args, rout, rerr), 0) << rerr.str();
    const json r = json::parse(rout.str());
    EXPECT_EQ(r["setup"], "eye_to_hand");
    ASSERT_TRUE(r.contains("base_T_camera"));
    EXPECT_FALSE(r.contains("flange_T_camera"));
    const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
    EXPECT_EQ(truth.setup, core::Setup::kEyeToHand);
    for (int i = 0; i < 3; ++i) {
      const double est = r["base_T_camera"]["translation_m"][i];
      const double sd = r["stddev"]["translation_m"][i];
      EXPECT_GT(sd, 0.0);
      EXPECT_LT(std::abs(est - truth.flange_T_camera.translation()[i]), 4 * sd) << plan << " axis " << i;
    }
    EXPECT_EQ(r["flange_T_mask"]["estimated"].get<bool>(), plan == "tilted");
    // --truth compares the same mount: its table is titled base_T_camera.
    args.truth = dir / "truth.json";
    std::ostringstream tout, terr;
    ASSERT_EQ(cli::run_solve(args, tout, terr), 0) << terr.str();
    EXPECT_NE(terr.str().find("base_T_camera"), std::string::npos) << terr.str();
    std::filesystem::remove_all(dir);
  }
}

// A held set-up replayed (issue 13, restricted rotation): views that only translate with the mask
// not taught cannot determine the flange-carried mount's translation. Without the given values the
// session is refused naming the components; with them recorded in the session (given_translation_m)
// `handeyectl solve` holds them and solves, within its stddevs of the truth. Both set-ups, with
// pixel noise, a declared flange pose error, the principal point off nominal and lens distortion.
TEST(SolveCommand, AHeldSetUpSolvesFromTheGivenTranslationItsSessionRecords) {
  for (const core::Setup setup : {core::Setup::kEyeInHand, core::Setup::kEyeToHand}) {
    const std::string name = core::to_string(setup);
    core::SyntheticSceneOptions o = setup == core::Setup::kEyeToHand ? core::SyntheticSceneOptions::eye_to_hand() : core::SyntheticSceneOptions{};
    o.plan = core::SyntheticSceneOptions::Plan::kTranslations;
    o.mask_pose_taught = false;
    o.pixel_noise_px = 0.3;
    o.flange_translation_noise_m = 5e-5;
    o.flange_rotation_noise_deg = 0.005;
    o.declare_flange_noise = true;
    o.principal_point_offset_px = {4.0, -3.0};
    o.lens_k1 = -0.02;
    o.seed = 31;
    const core::SyntheticScene scene = core::make_synthetic_scene(o);
    const auto dir = fresh_dir("solve_held_" + name);
    io::Session s;
    s.setup = setup;
    s.file = dir / "session.json";
    s.image_width_px = o.image_width_px;
    s.image_height_px = o.image_height_px;
    s.camera = scene.problem.camera;
    s.mask = o.mask;
    s.flange_translation_sigma_m = o.flange_translation_noise_m;
    s.flange_rotation_sigma_deg = o.flange_rotation_noise_deg;
    s.views = io::recorded_views(scene.problem.views);
    io::write_file_atomic(s.file, io::session_to_json(s));
    cli::SolveArgs args;
    args.session = dir;
    std::ostringstream out, err;
    EXPECT_EQ(cli::run_solve(args, out, err), cli::kExitDataError) << name;
    const std::string mount = io::flange_mount_name(setup);
    EXPECT_NE(err.str().find(mount + ".tx"), std::string::npos) << err.str();
    EXPECT_NE(err.str().find("not observable"), std::string::npos) << err.str();

    const Eigen::Vector3d t = setup == core::Setup::kEyeToHand ? scene.true_base_T_mask.translation() : scene.true_flange_T_camera.translation();
    for (std::size_t i = 0; i < 3; ++i) s.given_flange_translation_m[i] = t[static_cast<int>(i)];
    io::write_file_atomic(s.file, io::session_to_json(s));
    std::ostringstream hout, herr;
    ASSERT_EQ(cli::run_solve(args, hout, herr), cli::kExitOk) << name << ": " << herr.str();
    EXPECT_NE(herr.str().find("held fixed: " + mount + ".tz"), std::string::npos) << herr.str();
    const json r = json::parse(hout.str());
    ASSERT_EQ(r.at("held").size(), 3u) << name;
    EXPECT_EQ(r["held"][0]["name"], mount + ".tx");
    EXPECT_EQ(r["held"][2]["origin"], "given");
    // The estimated mount (the one not held: the mask's in eye_in_hand, the camera's in eye_to_hand)
    // within 4 of its stddevs of the truth; the held one exactly at the given values.
    const std::string held_key = mount, free_key = setup == core::Setup::kEyeToHand ? "base_T_camera" : "base_T_mask";
    const Eigen::Vector3d free_truth = setup == core::Setup::kEyeToHand ? scene.true_flange_T_camera.translation() : scene.true_base_T_mask.translation();
    const json free_sd = setup == core::Setup::kEyeToHand ? r["stddev"]["translation_m"] : r["stddev"]["base_T_mask"]["translation_m"];
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(r[held_key]["translation_m"][i].get<double>(), t[i]) << name << " axis " << i;
      const double sd = free_sd[i];
      EXPECT_GT(sd, 0.0) << name;
      EXPECT_LT(std::abs(r[free_key]["translation_m"][i].get<double>() - free_truth[i]), 4 * sd) << name << " axis " << i;
    }
    std::filesystem::remove_all(dir);
  }
}
