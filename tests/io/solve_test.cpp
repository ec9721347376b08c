// io::solve_and_validate: the one step from a recording to a validated result. Its outcome is
// typed; the result is core::calibrate's on the recording's problem (the one conversion); the
// validation's failures name the figure, and the leave-one-out failure names a recording index.
#include <gtest/gtest.h>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/io/solve.hpp"

using namespace handeye;

namespace {

core::SyntheticScene scene() {
  core::SyntheticSceneOptions o;
  o.seed = 7;
  o.num_views = 10;
  return core::make_synthetic_scene(o);
}

io::Recording recording_of(const core::SyntheticScene& s) {
  io::Recording r;
  r.image_width_px = 1280;
  r.image_height_px = 1024;
  r.camera = s.problem.camera;
  r.mask = s.problem.mask;
  r.base_T_mask = s.problem.base_T_mask;
  r.views = io::recorded_views(s.problem.views);
  return r;
}

}  // namespace

TEST(SolveAndValidate, SolvesTheRecordingsProblemAndReportsLeaveOneOut) {
  const core::SyntheticScene s = scene();
  const io::Recording rec = recording_of(s);
  const io::SolveOutcome out = io::solve_and_validate(rec, {}, {});
  ASSERT_EQ(out.status, io::SolveStatus::kSolved) << out.message;
  EXPECT_TRUE(out.message.empty());
  ASSERT_TRUE(out.result.has_value());
  const core::CalibrationResult direct = core::calibrate(io::session_problem(rec, {}).problem);
  EXPECT_LT(core::translation_error_m(out.result->flange_T_camera, direct.flange_T_camera), 1e-12);
  EXPECT_LT(core::translation_error_m(out.result->flange_T_camera, s.true_flange_T_camera), 5e-3);
  ASSERT_TRUE(out.context.leave_one_out.has_value());
  EXPECT_EQ(static_cast<int>(out.context.leave_one_out->views.size()), out.result->views_used);
  EXPECT_EQ(out.context.session_index.size(), rec.views.size());
}

TEST(SolveAndValidate, EachFailureHasItsStatus) {
  io::Recording rec = recording_of(scene());
  io::Recording none = rec;
  none.views.clear();
  const io::SolveOutcome empty = io::solve_and_validate(none, {}, {});
  EXPECT_EQ(empty.status, io::SolveStatus::kNoViews);
  EXPECT_FALSE(empty.result.has_value());

  io::Recording two = rec;
  two.views.resize(2);
  const io::SolveOutcome degenerate = io::solve_and_validate(two, {}, {});
  EXPECT_EQ(degenerate.status, io::SolveStatus::kDegenerate) << degenerate.message;
  EXPECT_EQ(degenerate.message.rfind("calibration refused: ", 0), 0u) << degenerate.message;

  io::SolveOptions strict;
  strict.max_reprojection_rms_px = 1e-3;  // far under the 0.3 px noise
  const io::SolveOutcome rms = io::solve_and_validate(rec, {}, strict);
  EXPECT_EQ(rms.status, io::SolveStatus::kValidationFailed);
  EXPECT_TRUE(rms.result.has_value());
  EXPECT_NE(rms.message.find("reprojection RMS"), std::string::npos) << rms.message;

  io::SolveOptions loose;
  loose.max_reprojection_rms_px = 3.0;
  loose.max_leave_one_out_sigma = 1e3;  // no honest view moves the result this far
  EXPECT_EQ(io::solve_and_validate(rec, {}, loose).status, io::SolveStatus::kSolved);
}

// The view the leave-one-out failure names is the recording's index, not the solver's: with the
// first view undetectable (an image, no detector), the solver's view 0 is the recording's view 1.
TEST(SolveAndValidate, LeaveOneOutFailureNamesTheRecordingsView) {
  io::Recording rec = recording_of(scene());
  rec.views.front().points.reset();
  rec.views.front().image = "missing.png";
  io::SolveOptions tight;
  tight.max_leave_one_out_sigma = 1e-9;  // every view moves the result by more
  const io::SolveOutcome out = io::solve_and_validate(rec, {}, tight);
  ASSERT_EQ(out.status, io::SolveStatus::kValidationFailed) << out.message;
  ASSERT_EQ(out.context.views_rejected_before_solve.size(), 1u);
  EXPECT_EQ(out.context.views_rejected_before_solve.front().view, 0);
  ASSERT_TRUE(out.context.leave_one_out.has_value());
  const int worst = out.context.leave_one_out->worst_view;
  ASSERT_GE(worst, 0);
  const std::string named = "recorded view " + std::to_string(out.context.session_index.at(static_cast<std::size_t>(worst))) + ":";
  EXPECT_NE(out.message.find(named), std::string::npos) << out.message;
  EXPECT_EQ(out.context.session_index.at(static_cast<std::size_t>(worst)), worst + 1);
}
