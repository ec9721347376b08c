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
  // A restricted arm in eye_to_hand needs the mask taught (the views cannot determine both mounts).
  const std::string restricted = config_error("setup = \"eye_to_hand\"\n" + kSections + "[limits]\nrotation = \"none\"\n");
  EXPECT_NE(restricted.find("mask.flange_T_mask not taught"), std::string::npos) << restricted;
  EXPECT_EQ(config_error("setup = \"eye_to_hand\"\n" + kSections + kFlangeMask + "[limits]\nrotation = \"none\"\n"), "");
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
