// Issue 13 item 3: the check history file (io/check_history.hpp) and the covariance a check needs
// from the result file (covariance.unknowns, io::stored_model).
#include <gtest/gtest.h>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/check_history.hpp"
#include "handeye/io/session.hpp"

using namespace handeye;

TEST(CheckHistory, RoundTripsAndKeepsFailedChecks) {
  io::CheckRecord a;
  a.time_utc = "2026-12-15T05:00:00Z";
  a.result = "20261215T045501Z";
  a.outcome = "drifted";
  a.message = "drifted: recalibrate — prediction error 4.20 px RMS";
  a.views = 4;
  a.points = 252;
  a.rms_px = 4.2;
  a.expected_rms_px = 0.9;
  a.statistic = 812.5;
  a.degrees_of_freedom = 24;
  a.threshold = 51.18;
  a.false_alarm_rate = 1e-3;
  io::CheckRecord b;
  b.time_utc = "2026-12-15T05:10:00Z";
  b.outcome = "aborted";
  b.message = "aborted during a move (robot stopped)";
  const std::string text = io::check_record_line(a) + io::check_record_line(b);
  const auto rs = io::parse_check_history(text, "checks.jsonl");
  ASSERT_EQ(rs.size(), 2u);
  EXPECT_EQ(rs[0].outcome, "drifted");
  EXPECT_EQ(rs[0].message, a.message);
  EXPECT_DOUBLE_EQ(rs[0].rms_px, 4.2);
  EXPECT_EQ(rs[0].degrees_of_freedom, 24);
  EXPECT_EQ(rs[1].outcome, "aborted");
  EXPECT_EQ(rs[1].views, 0);
  EXPECT_TRUE(io::parse_check_history("", "checks.jsonl").empty());
}

TEST(CheckHistory, CorruptFileIsRefusedByLine) {
  io::CheckRecord a;
  a.time_utc = "2026-12-15T05:00:00Z";
  a.outcome = "holds";
  const std::string good = io::check_record_line(a);
  struct Case {
    std::string text, expect;
  };
  for (const Case& c : {Case{good + "{not json\n", "checks.jsonl: line 2"}, Case{good + "[1]\n", "line 2"},
                        Case{good + R"({"format": "handeye-check/1", "time_utc": "x", "outcome": "maybe"})" "\n", "line 2: outcome"},
                        Case{R"({"format": "other/1"})" "\n", "line 1: format"},
                        Case{good.substr(0, good.size() - 5), "checks.jsonl: line 1"}, Case{good.substr(0, good.size() - 1), "truncated"},
                        Case{std::string("\xff\xfe\n"), "line 1"}}) {
    try {
      io::parse_check_history(c.text, "checks.jsonl");
      FAIL() << "accepted: " << c.text;
    } catch (const io::InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.expect), std::string::npos) << e.what();
    }
  }
}

TEST(CheckHistory, AppendKeepsTheNewestWithinTheBound) {
  std::string text;
  for (int i = 0; i < 100; ++i) text = io::append_check_line(text, "line " + std::to_string(i) + "\n", 60);
  EXPECT_LE(text.size(), 60u);
  EXPECT_EQ(text.substr(text.size() - 8), "line 99\n");
  EXPECT_EQ(text.find("line 0\n"), std::string::npos);
  // A truncated last line (a write cut short) stays apart from the new one.
  EXPECT_EQ(io::append_check_line("abc", "new\n", 100), "abc\nnew\n");
}

TEST(CheckHistory, ResultCarriesTheCovarianceACheckNeeds) {
  core::SyntheticSceneOptions o;
  o.seed = 4;
  const core::SyntheticScene s = core::make_synthetic_scene(o);
  const core::CalibrationResult r = core::calibrate(s.problem);
  const io::StoredResult back = io::parse_result(io::result_to_json(r, {}), "result.json");
  ASSERT_TRUE(back.unknowns_covariance);
  EXPECT_EQ(back.unknowns_covariance->names, r.refinement.names);
  EXPECT_LT((back.unknowns_covariance->matrix - r.refinement.covariance).norm(), 1e-12 * r.refinement.covariance.norm());
  const core::StoredModel m = io::stored_model(back);
  const core::StoredModel direct = core::stored_model_of(r);
  EXPECT_NEAR(m.pixel_sigma_px, direct.pixel_sigma_px, 1e-12);
  EXPECT_NEAR(m.flange.translation_m, direct.flange.translation_m, 1e-15);
  EXPECT_NEAR(m.flange.rotation_deg, direct.flange.rotation_deg, 1e-12);
  EXPECT_NEAR(m.pixel_dof, direct.pixel_dof, 1e-9 * direct.pixel_dof);
  EXPECT_NEAR(m.flange_rotation_dof, direct.flange_rotation_dof, 1e-9 * (1 + direct.flange_rotation_dof));
  EXPECT_NEAR(m.flange_translation_dof, direct.flange_translation_dof, 1e-9 * (1 + direct.flange_translation_dof));
  EXPECT_GT(m.pixel_dof, 0.0);
  // An older result without it: the error names the key.
  io::StoredResult old = back;
  old.unknowns_covariance.reset();
  try {
    io::stored_model(old);
    FAIL();
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("covariance.unknowns"), std::string::npos) << e.what();
  }
}
