// The export keys of the configuration ([export] *_frame) and the service's result/export
// commands that use them.
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <condition_variable>

#include "fake_cell.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"
#include "handeye/service/service.hpp"

using namespace handeye;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const std::string kBase = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";

std::string config_error(const std::string& text) {
  try {
    (void)service::parse_config(text, "/etc/handeye/handeyed.toml");
  } catch (const service::ConfigError& e) {
    return e.what();
  }
  return {};
}

std::string solved_result() {
  core::SyntheticSceneOptions o;
  o.num_views = 8;
  const core::SyntheticScene s = core::make_synthetic_scene(o);
  return io::result_to_json(core::calibrate(s.problem), {});
}

}  // namespace

TEST(ExportConfig, FrameNamesDefaultToThePresentOnesAndAreValidated) {
  const service::Config d = service::parse_config(kBase, "handeyed.toml");
  EXPECT_EQ(d.export_frames.base, "base");
  EXPECT_EQ(d.export_frames.flange, "flange");
  EXPECT_EQ(d.export_frames.camera, "camera");
  EXPECT_EQ(d.export_frames.mask, "mask");
  const service::Config c = service::parse_config(
      kBase + "[export]\nbase_frame = \"base_link\"\nflange_frame = \"tool0\"\ncamera_frame = \"cam/optical\"\nmask_frame = \"board\"\n",
      "handeyed.toml");
  EXPECT_EQ(c.export_frames.base, "base_link");
  EXPECT_EQ(c.export_frames.flange, "tool0");
  EXPECT_EQ(c.export_frames.camera, "cam/optical");
  EXPECT_EQ(c.export_frames.mask, "board");
  EXPECT_NE(config_error(kBase + "[export]\nflange_frame = \"tool 0\"\n")
                .find("/etc/handeye/handeyed.toml: export.flange_frame = \"tool 0\": may hold only letters"),
            std::string::npos)
      << config_error(kBase + "[export]\nflange_frame = \"tool 0\"\n");
  EXPECT_NE(config_error(kBase + "[export]\ncamera_frame = \"\"\n").find("export.camera_frame = \"\": must not be empty"), std::string::npos);
  EXPECT_NE(config_error(kBase + "[export]\ncamera_frame = \"flange\"\n").find("must differ from export.flange_frame"), std::string::npos);
  EXPECT_NE(config_error(kBase + "[export]\nmask_frame = 3\n").find("export.mask_frame = 3: must be a string"), std::string::npos)
      << config_error(kBase + "[export]\nmask_frame = 3\n");
  EXPECT_NE(config_error(kBase + "[export]\nparent = \"x\"\n").find("export.parent: unknown key"), std::string::npos);
}

TEST(ExportCommand, WritesTheStoredResultWithTheConfiguredFrameNames) {
  const fs::path dir = fs::temp_directory_path() / ("handeye_export_cmd_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  service::Config cfg = service::parse_config(kBase + "[export]\nflange_frame = \"tool0\"\ncamera_frame = \"wrist_cam\"\n"
                                                      "[storage]\nstate_dir = \"" + (dir / "state").string() + "\"\n",
                                              dir / "handeyed.toml");
  service::Service svc(cfg, std::make_unique<fake::Robot>(), std::make_unique<fake::Camera>(64, 48), fake::no_mask_detector());
  io::write_file_atomic(dir / "state" / "result.json", solved_result());
  std::mutex m;
  std::condition_variable cv;
  std::vector<json> answers;
  auto ask = [&](const std::string& line) {
    service::Peer root;
    root.may_move = true;
    svc.handle(line, root, [&](const std::string& reply, bool last) {
      std::lock_guard<std::mutex> lock(m);
      if (last) answers.push_back(json::parse(reply));
      cv.notify_all();
    });
    std::unique_lock<std::mutex> lock(m);
    cv.wait_for(lock, std::chrono::seconds(10), [&] { return !answers.empty(); });
    const json a = answers.empty() ? json() : answers.back();
    answers.clear();
    return a;
  };
  const json ros = ask(R"({"cmd": "export", "format": "ros"})");
  ASSERT_TRUE(ros.value("ok", false)) << ros.dump();
  EXPECT_EQ(ros["path"], (dir / "state" / "exports" / "flange_T_camera.yaml").string());
  const std::string text = io::read_file(dir / "state" / "exports" / "flange_T_camera.yaml");
  EXPECT_NE(text.find("robot_effector_frame: tool0"), std::string::npos) << text;
  EXPECT_NE(text.find("tracking_base_frame: wrist_cam"), std::string::npos) << text;
  EXPECT_NE(text.find("covariance: ["), std::string::npos) << text;
  const json cv_file = ask(R"({"cmd": "export", "format": "opencv"})");
  ASSERT_TRUE(cv_file.value("ok", false)) << cv_file.dump();
  EXPECT_EQ(cv_file["path"], (dir / "state" / "exports" / "flange_T_camera_opencv.yaml").string());  // not over the ROS file
  const json urdf = ask(R"({"cmd": "result", "format": "urdf"})");
  EXPECT_NE(urdf["text"].get<std::string>().find("<joint name=\"tool0_to_wrist_cam\" type=\"fixed\">"), std::string::npos) << urdf.dump();
  // A stored result that cannot be read is an answer naming the file, never a crash.
  io::write_file_atomic(dir / "state" / "result.json", "{\"format\": \"handeye-result/1\"}");
  const json bad = ask(R"({"cmd": "result", "format": "ros"})");
  EXPECT_FALSE(bad.value("ok", true));
  EXPECT_NE(bad.value("error", "").find("result.json: flange_T_camera: missing"), std::string::npos) << bad.dump();
  svc.shutdown();
  fs::remove_all(dir);
}
