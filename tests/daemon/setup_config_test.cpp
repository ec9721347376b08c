// The configuration's `setup` (issue 13 item 1): eye_in_hand by default, eye_to_hand with the
// taught mask pose under mask.flange_T_mask; wrong values and the other set-up's key refused by
// name at load.
#include <gtest/gtest.h>

#include "handeye/service/config.hpp"

using namespace handeye;

namespace {

const std::string kSections =
    "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
const std::string kFlangeMask = "flange_T_mask = { translation_m = [0.0, 0.01, 0.06], quaternion_xyzw = [0.0, 0.0, 0.0, 1.0] }\n";
const std::string kBaseMask = "base_T_mask = { translation_m = [0.5, 0.0, 0.0], quaternion_xyzw = [1.0, 0.0, 0.0, 0.0] }\n";

std::string config_error(const std::string& text) {
  try {
    (void)service::parse_config(text, "/etc/handeye/handeyed.toml");
  } catch (const service::ConfigError& e) {
    return e.what();
  }
  return {};
}

}  // namespace

TEST(SetupConfig, DefaultsToEyeInHandAndReadsEyeToHandWithTheFlangeMountedMask) {
  EXPECT_EQ(service::parse_config(kSections, "handeyed.toml").setup, core::Setup::kEyeInHand);
  const service::Config c = service::parse_config("setup = \"eye_to_hand\"\n" + kSections + kFlangeMask, "handeyed.toml");
  EXPECT_EQ(c.setup, core::Setup::kEyeToHand);
  ASSERT_TRUE(c.base_T_mask.has_value());  // the mask's mount, flange_T_mask
  EXPECT_DOUBLE_EQ(c.base_T_mask->translation().z(), 0.06);
  const service::Config in_hand = service::parse_config("setup = \"eye_in_hand\"\n" + kSections + kBaseMask, "handeyed.toml");
  EXPECT_EQ(in_hand.setup, core::Setup::kEyeInHand);
  ASSERT_TRUE(in_hand.base_T_mask.has_value());
  EXPECT_DOUBLE_EQ(in_hand.base_T_mask->translation().x(), 0.5);
}

TEST(SetupConfig, BadValuesAndTheOtherSetupsMaskKeyAreRefusedNamingTheKey) {
  const std::string wrong = config_error("setup = \"eye_on_base\"\n" + kSections);
  EXPECT_NE(wrong.find("/etc/handeye/handeyed.toml: setup = \"eye_on_base\": must be one of eye_in_hand, eye_to_hand"), std::string::npos)
      << wrong;
  EXPECT_NE(config_error("setup = 1\n" + kSections).find("setup = 1: must be a string"), std::string::npos);
  const std::string base_key = config_error("setup = \"eye_to_hand\"\n" + kSections + kBaseMask);
  EXPECT_NE(base_key.find("mask.base_T_mask"), std::string::npos) << base_key;
  EXPECT_NE(base_key.find("mask.flange_T_mask"), std::string::npos) << base_key;
  const std::string flange_key = config_error(kSections + kFlangeMask);
  EXPECT_NE(flange_key.find("mask.flange_T_mask"), std::string::npos) << flange_key;
  EXPECT_NE(flange_key.find("mask.base_T_mask"), std::string::npos) << flange_key;
}

// A restricted arm in eye_to_hand with the mask not taught: the views cannot determine flange_T_mask's
// translation (none: all of it; about_z: its height along the turn axis), refused naming the mask's
// keys unless procedure.flange_t_mask_*_m give it; the eye-in-hand keys are refused there by name,
// and the mask's keys in eye_in_hand.
TEST(SetupConfig, RestrictedEyeToHandNeedsTheMaskTaughtOrItsTranslationGivenUnderTheMasksKeys) {
  const std::string to_hand = "setup = \"eye_to_hand\"\n" + kSections;
  const std::string none = config_error(to_hand + "[limits]\nrotation = \"none\"\n");
  EXPECT_NE(none.find("mask.flange_T_mask not taught"), std::string::npos) << none;
  EXPECT_NE(none.find("flange_T_mask.tx, ty, tz"), std::string::npos) << none;
  EXPECT_NE(none.find("procedure.flange_t_mask_x_m, _y_m and _z_m"), std::string::npos) << none;
  EXPECT_EQ(none.find("flange_t_camera"), std::string::npos) << none;
  const std::string about_z = config_error(to_hand + "[limits]\nrotation = \"about_z\"\n");
  EXPECT_NE(about_z.find("flange_T_mask.tz"), std::string::npos) << about_z;
  EXPECT_NE(about_z.find("procedure.flange_t_mask_z_m"), std::string::npos) << about_z;
  EXPECT_EQ(config_error(to_hand + kFlangeMask + "[limits]\nrotation = \"none\"\n"), "");
  // Given: accepted, the values kept as flange_T_mask's translation.
  const service::Config z =
      service::parse_config(to_hand + "[limits]\nrotation = \"about_z\"\n[procedure]\nflange_t_mask_z_m = 0.045\n", "handeyed.toml");
  EXPECT_FALSE(z.base_T_mask.has_value());
  EXPECT_FALSE(z.procedure.given_flange_translation_m[0].has_value());
  EXPECT_EQ(z.procedure.given_flange_translation_m[2], 0.045);
  const service::Config all = service::parse_config(
      to_hand + "[limits]\nrotation = \"none\"\n[procedure]\nflange_t_mask_x_m = 0.012\nflange_t_mask_y_m = -0.018\nflange_t_mask_z_m = 0.045\n",
      "handeyed.toml");
  EXPECT_EQ(all.procedure.given_flange_translation_m[0], 0.012);
  EXPECT_EQ(all.procedure.given_flange_translation_m[1], -0.018);
  // Only z given is not enough for none: refused naming the missing keys.
  const std::string partial = config_error(to_hand + "[limits]\nrotation = \"none\"\n[procedure]\nflange_t_mask_z_m = 0.045\n");
  EXPECT_NE(partial.find("procedure.flange_t_mask_x_m"), std::string::npos) << partial;
  // The other set-up's keys, refused by name with the right one.
  const std::string camera_key = config_error(to_hand + "[limits]\nrotation = \"about_z\"\n[procedure]\nflange_t_camera_z_m = 0.045\n");
  EXPECT_NE(camera_key.find("procedure.flange_t_camera_z_m"), std::string::npos) << camera_key;
  EXPECT_NE(camera_key.find("not a key with setup = \"eye_to_hand\""), std::string::npos) << camera_key;
  EXPECT_NE(camera_key.find("procedure.flange_t_mask_z_m"), std::string::npos) << camera_key;
  const std::string mask_key = config_error(kSections + "[procedure]\nflange_t_mask_x_m = 0.01\n");
  EXPECT_NE(mask_key.find("procedure.flange_t_mask_x_m"), std::string::npos) << mask_key;
  EXPECT_NE(mask_key.find("procedure.flange_t_camera_x_m"), std::string::npos) << mask_key;
  EXPECT_NE(config_error(to_hand + "[procedure]\nflange_t_mask_y_m = 3\n").find("procedure.flange_t_mask_y_m"), std::string::npos);
}

// The default plan, auto, is the adaptive plan in both set-ups (it reaches the fixed plan's
// stddevs in fewer views in eye_to_hand too: docs/benchmarks.md); "adaptive" and "fixed" are
// accepted in both, and fixed keeps the fixed plan.
TEST(SetupConfig, AutoIsAdaptiveInBothSetUps) {
  EXPECT_TRUE(service::parse_config(kSections, "handeyed.toml").procedure.plan.adaptive);
  const std::string to_hand = "setup = \"eye_to_hand\"\n" + kSections + kFlangeMask;
  EXPECT_TRUE(service::parse_config(to_hand, "handeyed.toml").procedure.plan.adaptive);
  EXPECT_TRUE(service::parse_config(to_hand + "[procedure]\nplan = \"auto\"\n", "handeyed.toml").procedure.plan.adaptive);
  EXPECT_TRUE(service::parse_config(to_hand + "[procedure]\nplan = \"adaptive\"\n", "handeyed.toml").procedure.plan.adaptive);
  EXPECT_EQ(config_error(to_hand + "[procedure]\nplan = \"adaptive\"\n"), "");
  EXPECT_FALSE(service::parse_config(to_hand + "[procedure]\nplan = \"fixed\"\n", "handeyed.toml").procedure.plan.adaptive);
  // The unknown mask in eye_to_hand (no flange_T_mask): adaptive too.
  const std::string unknown = "setup = \"eye_to_hand\"\n" + kSections;
  EXPECT_TRUE(service::parse_config(unknown + "[procedure]\nplan = \"adaptive\"\n", "handeyed.toml").procedure.plan.adaptive);
}

// limits.rotation = "about_z" with the mask unknown: the component the views cannot determine is
// the flange axis nearest base z at the start pose, which the file does not hold (the robot is read
// at run time). The refusal says so: which key on a SCARA, which otherwise, and that the load checks
// only that one is given while the solve names the one it needs; one given component is accepted
// whichever it is (the file cannot tell), and kept alone.
TEST(SetupConfig, AboutZWithTheMaskUnknownSaysWhichComponentIsNeededAndWhereThatIsChecked) {
  const std::string in_hand = config_error(kSections + "[limits]\nrotation = \"about_z\"\n");
  EXPECT_NE(in_hand.find("/etc/handeye/handeyed.toml: limits.rotation = \"about_z\" with mask.base_T_mask not taught: the camera's "
                         "position along the turn axis (base z) is not observable"),
            std::string::npos)
      << in_hand;
  EXPECT_NE(in_hand.find("give procedure.flange_t_camera_z_m if the flange z axis is vertical at the start pose (flange_T_camera.tz, a SCARA), "
                         "else _x_m or _y_m, the flange axis nearest base z there"),
            std::string::npos)
      << in_hand;
  EXPECT_NE(in_hand.find("read from the robot at run time: this file must give at least one"), std::string::npos) << in_hand;
  EXPECT_NE(in_hand.find("refused by its solve"), std::string::npos) << in_hand;
  const std::string to_hand = config_error("setup = \"eye_to_hand\"\n" + kSections + "[limits]\nrotation = \"about_z\"\n");
  EXPECT_NE(to_hand.find("with setup = \"eye_to_hand\" with mask.flange_T_mask not taught: the mask's position along the turn axis"),
            std::string::npos)
      << to_hand;
  EXPECT_NE(to_hand.find("give procedure.flange_t_mask_z_m if the flange z axis is vertical at the start pose (flange_T_mask.tz"),
            std::string::npos)
      << to_hand;
  EXPECT_EQ(to_hand.find("flange_t_camera"), std::string::npos) << to_hand;
  for (const char* key : {"flange_t_camera_x_m", "flange_t_camera_y_m", "flange_t_camera_z_m"}) {
    const service::Config c =
        service::parse_config(kSections + "[limits]\nrotation = \"about_z\"\n[procedure]\n" + key + " = 0.03\n", "handeyed.toml");
    int given = 0;
    for (const auto& g : c.procedure.given_flange_translation_m) given += g.has_value() && *g == 0.03;
    EXPECT_EQ(given, 1) << key;
  }
}
