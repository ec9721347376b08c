// The set-up in the files (issue 13 item 1): handeye-session/1's `setup` and the taught mask mount
// it names (mask.base_T_mask, or mask.flange_T_mask in eye_to_hand), and handeye-result/1's
// mounts named from core/setup.hpp (base_T_camera, flange_T_mask in eye_to_hand), written and read
// back; files without `setup` read as eye_in_hand.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/session.hpp"

using namespace handeye;
using nlohmann::json;

namespace {

json eye_to_hand_session() {
  return json::parse(R"({
    "format": "handeye-session/1",
    "setup": "eye_to_hand",
    "camera": {"image_size_px": [640, 480], "principal_point_px": [320, 240], "focal_length_px": 550},
    "mask": {"type": "dot_grid", "rows": 4, "cols": 5, "pitch_m": 0.02,
             "flange_T_mask": {"translation_m": [0.01, -0.02, 0.05], "quaternion_xyzw": [0, 0, 0, 1]}},
    "views": [
      {"base_T_flange": {"translation_m": [0.4, 0.1, 0.3], "quaternion_xyzw": [1, 0, 0, 0]},
       "points": [{"row": 0, "col": 0, "px": [100.5, 200.25]}, {"row": 3, "col": 4, "px": [300, 400]}]}
    ]
  })");
}

std::string session_error(const json& j) {
  try {
    io::parse_session(j.dump(), "DIR/session.json");
  } catch (const io::InputError& e) {
    return e.what();
  }
  return {};
}

// A solved result relabelled as an eye_to_hand one: what the writer and the reader do with the
// names does not depend on how the numbers were found.
core::CalibrationResult solved(core::Setup setup) {
  core::SyntheticSceneOptions o;
  o.plan = core::SyntheticSceneOptions::Plan::kTiltedViews;
  o.mask_pose_taught = false;
  o.num_views = 8;
  o.seed = 5;
  core::CalibrationResult r = core::calibrate(core::make_synthetic_scene(o).problem);
  r.setup = setup;
  return r;
}

double max_diff(const core::Pose& a, const core::Pose& b) { return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff(); }

}  // namespace

TEST(SessionSetup, AbsentIsEyeInHandAndEyeToHandReadsTheFlangeMountedMask) {
  json old = eye_to_hand_session();
  old.erase("setup");
  old["mask"].erase("flange_T_mask");
  EXPECT_EQ(io::parse_session(old.dump(), "DIR/session.json").setup, core::Setup::kEyeInHand);

  const io::Session s = io::parse_session(eye_to_hand_session().dump(), "DIR/session.json");
  EXPECT_EQ(s.setup, core::Setup::kEyeToHand);
  ASSERT_TRUE(s.base_T_mask.has_value());  // the mask's mount: flange_T_mask here
  EXPECT_DOUBLE_EQ(s.base_T_mask->translation().z(), 0.05);
  EXPECT_DOUBLE_EQ(s.base_T_mask->translation().y(), -0.02);
}

TEST(SessionSetup, AWrongValueOrTheOtherSetupsMaskKeyIsRefusedByName) {
  json bad = eye_to_hand_session();
  bad["setup"] = "eye_on_base";
  const std::string e1 = session_error(bad);
  EXPECT_NE(e1.find("DIR/session.json: setup: unknown setup \"eye_on_base\""), std::string::npos) << e1;
  EXPECT_NE(e1.find("eye_to_hand"), std::string::npos) << e1;

  json wrong_key = eye_to_hand_session();
  wrong_key["mask"]["base_T_mask"] = wrong_key["mask"]["flange_T_mask"];
  wrong_key["mask"].erase("flange_T_mask");
  const std::string e2 = session_error(wrong_key);
  EXPECT_NE(e2.find("mask.base_T_mask"), std::string::npos) << e2;
  EXPECT_NE(e2.find("mask.flange_T_mask"), std::string::npos) << e2;

  json in_hand = eye_to_hand_session();
  in_hand.erase("setup");  // eye_in_hand: flange_T_mask is not its key
  const std::string e3 = session_error(in_hand);
  EXPECT_NE(e3.find("mask.flange_T_mask"), std::string::npos) << e3;
  EXPECT_NE(e3.find("mask.base_T_mask"), std::string::npos) << e3;

  json not_string = eye_to_hand_session();
  not_string["setup"] = 2;
  EXPECT_NE(session_error(not_string).find("setup"), std::string::npos);
}

TEST(SessionSetup, WrittenAndReadBackAndCarriedIntoTheProblem) {
  const io::Session s = io::parse_session(eye_to_hand_session().dump(), "DIR/session.json");
  const std::string text = io::session_to_json(s);
  const json j = json::parse(text);
  EXPECT_EQ(j.at("setup"), "eye_to_hand");
  EXPECT_TRUE(j.at("mask").contains("flange_T_mask"));
  EXPECT_FALSE(j.at("mask").contains("base_T_mask"));
  const io::Session back = io::parse_session(text, "DIR/session.json");
  EXPECT_EQ(back.setup, core::Setup::kEyeToHand);
  ASSERT_TRUE(back.base_T_mask.has_value());
  EXPECT_LT(max_diff(*back.base_T_mask, *s.base_T_mask), 1e-15);

  const io::SessionProblem sp = io::session_problem(back, {});
  EXPECT_EQ(sp.problem.setup, core::Setup::kEyeToHand);
  ASSERT_TRUE(sp.problem.base_T_mask.has_value());
  EXPECT_LT(max_diff(*sp.problem.base_T_mask, *s.base_T_mask), 1e-15);

  // An eye_in_hand recording is written as before: no `setup` key (older readers read it).
  json old = eye_to_hand_session();
  old.erase("setup");
  old["mask"]["base_T_mask"] = old["mask"]["flange_T_mask"];
  old["mask"].erase("flange_T_mask");
  const json again = json::parse(io::session_to_json(io::parse_session(old.dump(), "DIR/session.json")));
  EXPECT_FALSE(again.contains("setup"));
  EXPECT_TRUE(again.at("mask").contains("base_T_mask"));
}

TEST(ResultSetup, EyeToHandNamesTheMountsBaseTCameraAndFlangeTMaskAndReadsBack) {
  const core::CalibrationResult r = solved(core::Setup::kEyeToHand);
  const std::string text = io::result_to_json(r, {});
  const json j = json::parse(text);
  EXPECT_EQ(j.at("setup"), "eye_to_hand");
  EXPECT_TRUE(j.contains("base_T_camera"));
  EXPECT_TRUE(j.contains("flange_T_mask"));
  EXPECT_FALSE(j.contains("flange_T_camera"));
  EXPECT_FALSE(j.contains("base_T_mask"));
  EXPECT_TRUE(j.at("flange_T_mask").at("estimated").get<bool>());
  EXPECT_TRUE(j.at("stddev").contains("flange_T_mask"));
  EXPECT_TRUE(j.at("covariance").contains("base_T_camera"));
  EXPECT_TRUE(j.at("stages").at("linear").contains("base_T_camera"));

  const io::StoredResult back = io::parse_result(text, "state/result.json");
  EXPECT_EQ(back.setup, core::Setup::kEyeToHand);
  EXPECT_LT(max_diff(back.flange_T_camera, r.flange_T_camera), 1e-12);
  EXPECT_LT(max_diff(back.base_T_mask, r.base_T_mask), 1e-12);
  EXPECT_TRUE(back.mask_pose_estimated);
  ASSERT_TRUE(back.stddev.mask_translation_m.has_value());
  EXPECT_EQ(*back.stddev.mask_translation_m, *r.stddev.mask_translation_m);
  ASSERT_TRUE(back.flange_T_camera_covariance.has_value());
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(std::sqrt((*back.flange_T_camera_covariance)(a, a)), r.stddev.translation_m[a], 1e-9 * r.stddev.translation_m[a]);
  }
  ASSERT_TRUE(back.linear.has_value());
  EXPECT_LT(max_diff(back.linear->flange_T_camera, r.linear.flange_T_camera), 1e-12);
  for (const auto& sec : back.other_sections) EXPECT_NE(sec.key, "base_T_camera");  // read as the mount, not kept aside

  // An eye_to_hand file without its camera mount names the key it needs.
  json broken = j;
  broken.erase("base_T_camera");
  try {
    (void)io::parse_result(broken.dump(), "state/result.json");
    FAIL() << "read without base_T_camera";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("state/result.json: base_T_camera: missing"), std::string::npos) << e.what();
  }
}

TEST(ResultSetup, EyeInHandCarriesSetupAndAFileWithoutItReadsAsEyeInHand) {
  const core::CalibrationResult r = solved(core::Setup::kEyeInHand);
  json j = json::parse(io::result_to_json(r, {}));
  EXPECT_EQ(j.at("setup"), "eye_in_hand");
  EXPECT_TRUE(j.contains("flange_T_camera"));
  EXPECT_TRUE(j.contains("base_T_mask"));
  j.erase("setup");  // as written before eye_to_hand
  const io::StoredResult back = io::parse_result(j.dump(), "state/result.json");
  EXPECT_EQ(back.setup, core::Setup::kEyeInHand);
  EXPECT_LT(max_diff(back.flange_T_camera, r.flange_T_camera), 1e-12);
  json bad = j;
  bad["setup"] = "eye-to-hand";
  try {
    (void)io::parse_result(bad.dump(), "state/result.json");
    FAIL() << "an unknown setup was read";
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("state/result.json: setup: unknown setup"), std::string::npos) << e.what();
  }
}

// The given translation a held set-up was recorded with (issue 13, restricted rotation): key
// given_translation_m under the mount the flange carries (flange_T_mask in eye_to_hand,
// flange_T_camera in eye_in_hand), written only when given, read back, and refused by name when
// it names the other set-up's mount, an unknown axis, nothing, or a value out of range.
TEST(SessionGivenTranslation, WrittenAndReadBackUnderTheMountTheFlangeCarries) {
  EXPECT_EQ(io::flange_mount_name(core::Setup::kEyeToHand), "flange_T_mask");
  EXPECT_EQ(io::flange_mount_name(core::Setup::kEyeInHand), "flange_T_camera");
  io::Session s = io::parse_session(eye_to_hand_session().dump(), "DIR/session.json");
  EXPECT_FALSE(s.given_flange_translation_m[2].has_value());
  EXPECT_FALSE(json::parse(io::session_to_json(s)).contains("given_translation_m"));  // none given: no key
  s.given_flange_translation_m[2] = 0.0451;
  const json j = json::parse(io::session_to_json(s));
  EXPECT_EQ(j.at("given_translation_m"), json::parse(R"({"flange_T_mask": {"z": 0.0451}})"));
  const io::Session back = io::parse_session(j.dump(), "DIR/session.json");
  EXPECT_FALSE(back.given_flange_translation_m[0].has_value());
  EXPECT_FALSE(back.given_flange_translation_m[1].has_value());
  EXPECT_EQ(back.given_flange_translation_m[2], 0.0451);

  json in_hand = eye_to_hand_session();
  in_hand.erase("setup");
  in_hand["mask"].erase("flange_T_mask");
  in_hand["given_translation_m"] = {{"flange_T_camera", {{"x", 0.01}, {"y", -0.02}, {"z", 0.08}}}};
  const io::Session ih = io::parse_session(in_hand.dump(), "DIR/session.json");
  EXPECT_EQ(ih.given_flange_translation_m[0], 0.01);
  EXPECT_EQ(ih.given_flange_translation_m[1], -0.02);
  EXPECT_EQ(ih.given_flange_translation_m[2], 0.08);
  EXPECT_EQ(json::parse(io::session_to_json(ih)).at("given_translation_m"), in_hand["given_translation_m"]);
}

TEST(SessionGivenTranslation, TheOtherSetupsMountAnUnknownAxisNothingOrARangeIsRefusedByName) {
  json e2h = eye_to_hand_session();
  e2h["given_translation_m"] = {{"flange_T_camera", {{"z", 0.05}}}};
  const std::string other = session_error(e2h);
  EXPECT_NE(other.find("DIR/session.json: given_translation_m.flange_T_camera: not what the flange carries in a eye_to_hand session"),
            std::string::npos)
      << other;
  EXPECT_NE(other.find("given_translation_m.flange_T_mask"), std::string::npos) << other;
  e2h["given_translation_m"] = {{"flange_T_mask", {{"w", 0.05}}}};
  EXPECT_NE(session_error(e2h).find("given_translation_m.flange_T_mask.w: unknown key"), std::string::npos) << session_error(e2h);
  e2h["given_translation_m"] = {{"flange_T_mask", json::object()}};
  EXPECT_NE(session_error(e2h).find("given_translation_m.flange_T_mask: no component given"), std::string::npos) << session_error(e2h);
  e2h["given_translation_m"] = {{"flange_T_mask", {{"z", 5.0}}}};
  EXPECT_NE(session_error(e2h).find("given_translation_m.flange_T_mask.z: must be in [-2, 2] m, got 5"), std::string::npos)
      << session_error(e2h);
  e2h["given_translation_m"] = {{"flange_T_mask", {{"z", "0.05"}}}};
  EXPECT_NE(session_error(e2h).find("given_translation_m.flange_T_mask.z: expected a number"), std::string::npos) << session_error(e2h);
}
