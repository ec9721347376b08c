// Register maps from TOML: the shipped presets load with the documented registers; broken files
// fail with a message naming the file, the key and the rule.
#include <gtest/gtest.h>

#include <string>

#include "handeye/modbus/register_map.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye::modbus;

namespace {

std::string preset(const std::string& name) {
  return std::string(HANDEYE_SOURCE_DIR) + "/config/presets/" + name + ".toml";
}

const char* kMinimal = R"(
name = "minimal"
[defaults]
table = "holding"
type = "int32"
[pose]
rotation = "rotation_vector"
x  = { table = "input", address = 0 }
y  = { table = "input", address = 2 }
z  = { table = "input", address = 4 }
r1 = { table = "input", address = 6 }
r2 = { table = "input", address = 8 }
r3 = { table = "input", address = 10 }
[target]
rotation = "rotation_vector"
x  = { address = 0 }
y  = { address = 2 }
z  = { address = 4 }
r1 = { address = 6 }
r2 = { address = 8 }
r3 = { address = 10 }
[command]
register = { address = 20, type = "uint16" }
move = 1
stop = 2
[status]
register = { table = "input", address = 20, type = "uint16" }
moving = 1
done = 2
aborted = 3
)";

// Expects parsing to fail with a message containing every fragment.
void expect_error(const std::string& text, std::initializer_list<std::string> fragments) {
  try {
    parse_register_map(text, "broken.toml");
    ADD_FAILURE() << "expected MapError for:\n" << text;
  } catch (const MapError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("broken.toml"), std::string::npos) << m;
    for (const auto& f : fragments) EXPECT_NE(m.find(f), std::string::npos) << "missing '" << f << "' in: " << m;
  }
}

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) s.replace(pos, from.size(), to);
  return s;
}

}  // namespace

TEST(RegisterMap, GenericPreset) {
  const RegisterMap m = load_register_map(preset("generic"));
  EXPECT_EQ(m.name, "generic");
  EXPECT_FALSE(m.reports_tcp);
  ASSERT_EQ(m.pose.size(), 6u);
  EXPECT_EQ(m.pose[0].table, Table::kInput);
  EXPECT_EQ(m.pose[0].address, 10);
  EXPECT_EQ(m.pose[0].type, ValueType::kInt32);
  EXPECT_NEAR(m.pose[0].quantum_si(), 1e-6, 1e-18);
  EXPECT_EQ(m.pose[5].address, 20);
  EXPECT_NEAR(m.pose[5].quantum_si(), 1e-6, 1e-18);
  EXPECT_EQ(m.target[0].table, Table::kHolding);
  ASSERT_TRUE(m.request && m.ack && m.heartbeat && m.reason && m.speed);
  EXPECT_EQ(m.request->address, 0);
  EXPECT_EQ(m.command.address, 1);
  EXPECT_EQ(m.ack->address, 3);
  EXPECT_EQ(m.heartbeat->address, 0);
  EXPECT_EQ(m.classify_status(2), StatusKind::kDone);
  EXPECT_EQ(m.classify_status(5), StatusKind::kEmergencyStop);
  EXPECT_FALSE(m.classify_status(99).has_value());
  EXPECT_EQ(m.reason_text(2), "reason 2: joint limit");
  EXPECT_EQ(m.reason_text(42), "reason 42");
}

TEST(RegisterMap, UrPreset) {
  const RegisterMap m = load_register_map(preset("ur"));
  EXPECT_TRUE(m.reports_tcp);
  ASSERT_EQ(m.pose.size(), 6u);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(m.pose[static_cast<std::size_t>(i)].address, 400 + i);
    EXPECT_EQ(m.pose[static_cast<std::size_t>(i)].type, ValueType::kInt16);  // two's complement
    EXPECT_EQ(m.pose[static_cast<std::size_t>(i)].table, Table::kHolding);
  }
  EXPECT_NEAR(m.pose[0].quantum_si(), 1e-4, 1e-16);  // 0.1 mm
  EXPECT_NEAR(m.pose[3].quantum_si(), 1e-3, 1e-16);  // 1 mrad
  EXPECT_EQ(m.request->address, 128);
  EXPECT_EQ(m.command.address, 129);
  EXPECT_EQ(m.target[0].address, 130);
  EXPECT_EQ(m.heartbeat->address, 140);
  EXPECT_EQ(m.status.address, 141);
  EXPECT_EQ(m.ack->address, 143);
  EXPECT_FALSE(m.code_of(StatusKind::kEmergencyStop).has_value());
}

TEST(RegisterMap, KinovaGen3Preset) {
  const RegisterMap m = load_register_map(preset("kinova_gen3"));
  EXPECT_TRUE(m.reports_tcp);
  EXPECT_EQ(m.pose[0].type, ValueType::kFloat32);
  EXPECT_EQ(m.pose[0].order, WordOrder::kCDAB);
  EXPECT_EQ(m.pose[0].address, 104);
  EXPECT_EQ(m.pose[3].unit, Unit::kDegree);
  EXPECT_EQ(m.pose_rotation.kind, RotationKind::kEuler);
  EXPECT_EQ(m.command.address, 200);
  ASSERT_EQ(m.move_constants.size(), 2u);
  EXPECT_EQ(m.move_constants[0].reg.address, 202);
  EXPECT_EQ(m.move_constants[0].value, 2.0);
  EXPECT_FALSE(m.request.has_value());
  EXPECT_FALSE(m.heartbeat.has_value());
  ASSERT_TRUE(m.fault_flags.has_value());
  EXPECT_EQ(m.fault_flags->type, ValueType::kUint32);
  EXPECT_EQ(m.fault_flags_text((1u << 23) | (1u << 10)), "unable to reach pose; emergency stop activated");
  EXPECT_EQ(m.classify_status(3), StatusKind::kAborted);
  EXPECT_EQ(m.classify_status(0), StatusKind::kMoving);
}

TEST(RegisterMap, MinimalMapParses) {
  const RegisterMap m = parse_register_map(kMinimal, "minimal.toml");
  EXPECT_EQ(m.name, "minimal");
  EXPECT_EQ(m.target[1].table, Table::kHolding);  // from [defaults]
  EXPECT_EQ(m.pose[0].order, WordOrder::kABCD);   // default order
}

TEST(RegisterMap, ErrorsNameFileKeyAndRule) {
  const std::string base = kMinimal;
  expect_error(replace(base, "x  = { table = \"input\", address = 0 }\n", ""), {"'pose.x'", "missing"});
  expect_error(replace(base, "r2 = { address = 8 }", "r2 = { address = 8, type = \"int64\" }"),
               {"'target.r2.type'", "int64", "expected int16"});
  expect_error(replace(base, "r3 = { address = 10 }", "r3 = { address = 70000 }"),
               {"'target.r3.address'", "[0, 65535]", "70000"});
  expect_error(replace(base, "r3 = { address = 10 }", "r3 = { adress = 10 }"),
               {"'target.r3.adress'", "unknown key"});
  expect_error(replace(base, "r3 = { address = 10 }", "r3 = { address = 9 }"),
               {"'target.r3'", "overlaps", "target.r2"});
  expect_error(replace(base, "rotation = \"rotation_vector\"\nx  = { table", "rotation = \"euler:XX\"\nx  = { table"),
               {"'pose.rotation'", "three axes"});
  expect_error(replace(base, "aborted = 3", "aborted = 2"), {"'status.aborted'", "used twice"});
  expect_error(replace(base, "done = 2\n", ""), {"'status.done'", "missing"});
  expect_error(replace(base, "move = 1", "move = \"one\""), {"'command.move'", "integer"});
  expect_error(replace(base, "name = \"minimal\"", "name = minimal"), {"TOML syntax error", "line 2"});
  expect_error(replace(base, "[pose]\n", "[pose]\nframe = \"wrist\"\n"), {"'pose.frame'", "wrist"});
  expect_error(base + "[heartbeat]\nregister = { address = 30, type = \"uint16\" }\nstale_after_ms = -1\n",
               {"'heartbeat.stale_after_ms'", "positive"});
  expect_error(replace(base, "[command]\n", "[command]\nrequest = { address = 21, type = \"uint16\" }\n"),
               {"'command.ack'", "both or neither"});
  expect_error(replace(base, "x  = { address = 0 }", "x  = { address = 0, unit = \"furlong\" }"),
               {"'target.x.unit'", "furlong"});
}

TEST(RegisterMap, LineNumbersInErrors) {
  try {
    parse_register_map(replace(kMinimal, "r3 = { address = 10 }", "r3 = { address = -1 }"), "broken.toml");
    FAIL();
  } catch (const MapError& e) {
    EXPECT_NE(std::string(e.what()).find("(line 21)"), std::string::npos) << e.what();
  }
}

TEST(RegisterMap, MissingFileIsNamed) {
  try {
    load_register_map("/nonexistent/handeye/map.toml");
    FAIL();
  } catch (const MapError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/handeye/map.toml"), std::string::npos);
  }
}

// Issue 12, class 9: the angular speed written with every move must not be below its register's
// resolution (it would go out as 0).
TEST(RegisterMap, AnAngularSpeedBelowItsRegistersResolutionIsRefused) {
  const std::string base = kMinimal;
  const std::string coarse = replace(base, "r3 = { address = 10 }\n[command]",
                                     "r3 = { address = 10 }\nangular_speed = { address = 12, type = \"uint16\", unit = \"rad/s\" }\n"
                                     "angular_speed_rad_s = 0.5\n[command]");
  expect_error(coarse, {"'target.angular_speed_rad_s'", "0.500000 rad/s", "below the resolution", "written as 0"});
  // At a finer scale the same value is fine.
  const std::string fine = replace(coarse, "unit = \"rad/s\" }", "scale = 0.001, unit = \"rad/s\" }");
  EXPECT_NO_THROW(parse_register_map(fine, "fine.toml"));
}
