// Issue 11 on the real data set tests/data/rct_10x10 (15 views, mask pose unknown), with the
// defaults: no flags, the way `handeyectl solve DIR` runs it. No ground truth exists; what is
// measured is how well the result predicts views it did not see, its reprojection error at the
// robot's reported poses, and whether its stddevs agree with the spread over leave-one-view-out
// folds (the jackknife).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/core/calibrate.hpp"
#include "handeye/io/session.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build
#include "trials.hpp"

using namespace handeye;
using nlohmann::json;

namespace {

const std::string kDir = std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10";

core::CalibrationProblem detected_problem(const cli::ImageDetector& detect) {
  const io::Session s = io::load_session(kDir);
  core::CalibrationProblem p;
  p.camera = s.camera;
  p.mask = s.mask;
  p.image_size_px = Eigen::Vector2i(s.image_width_px, s.image_height_px);
  for (const io::SessionView& v : s.views) {
    std::string reason;
    const auto pts = detect(*v.image, s, reason);
    EXPECT_TRUE(pts.has_value()) << reason;
    if (pts) p.views.push_back({v.base_T_flange, *pts});
  }
  return p;
}

}  // namespace

TEST(RealDataDefaults, SolveReportsStddevsTheJackknifeAgreesWith) {
  cli::SolveArgs args;
  args.session = kDir;
  args.detector = cli::default_image_detector();
  if (!args.detector) GTEST_SKIP() << "this build has no mask detection (vision library)";
  std::ostringstream out, err;
  ASSERT_EQ(cli::run_solve(args, out, err), 0) << err.str();
  std::printf("%s", err.str().c_str());
  const json r = json::parse(out.str());
  EXPECT_EQ(r["views_used"], 15);
  // One flange_T_camera and one base_T_mask for all views at the reported poses: the data set's
  // README quotes 1.83 px for OpenCV's joint fit with fx, fy, cx, cy free; the robot's own error
  // keeps it above 1.5 px.
  const double rms = r["reprojection_rms_reported_poses_px"];
  EXPECT_LE(rms, 1.85);
  EXPECT_GT(rms, 1.5);
  // The principal point is 26 px off the nominal (320, 240): the model choice must estimate it.
  EXPECT_NE(r["camera"]["model"]["estimates"].get<std::string>().find("cx cy"), std::string::npos);
  EXPECT_NEAR(r["camera"]["principal_point_px"][1].get<double>(), 215.0, 6.0);
  // Jackknife over the 15 leave-one-view-out folds against the reported translation stddevs.
  const json& jack = r["validation"]["leave_one_out"]["jackknife"];
  ASSERT_EQ(jack["folds"], 15);
  for (int i = 0; i < 3; ++i) {
    const double ratio = jack["ratio_translation"][i];
    EXPECT_GT(ratio, 0.5) << "axis " << i;
    EXPECT_LT(ratio, 2.0) << "axis " << i;
  }
  EXPECT_FALSE(r["notes"].empty());
}

TEST(RealDataDefaults, PredictsEachViewFromTheOthers) {
  // Each view solved out with the defaults (the model and the weighting chosen again in every
  // fold), then predicted at its reported flange pose.
  const cli::ImageDetector detect = cli::default_image_detector();
  if (!detect) GTEST_SKIP() << "this build has no mask detection (vision library)";
  const core::CalibrationProblem p = detected_problem(detect);
  ASSERT_EQ(p.views.size(), 15u);
  // Every view in the release suite; under HANDEYE_TRIAL_FRACTION a part of them, spread over the
  // session (5 of 15 at the sanitizer stages' 0.25: views 1, 4, 8, 11, 15), each solved in full
  // with the same bounds: they hold for those folds alone (2.10 px RMS; all 15 views: 2.40).
  std::vector<std::size_t> every(p.views.size());
  for (std::size_t k = 0; k < every.size(); ++k) every[k] = k;
  const std::vector<std::size_t> folds = test::spread(every, test::trials(static_cast<int>(every.size()), 5));
  double sum = 0;
  int n = 0;
  for (const std::size_t k : folds) {
    core::CalibrationProblem q = p;
    q.views.erase(q.views.begin() + static_cast<std::ptrdiff_t>(k));
    const core::CalibrationResult r = core::calibrate(q);
    const core::Pose camera_T_mask = (p.views[k].base_T_flange * r.flange_T_camera).inverse() * r.base_T_mask;
    for (const auto& pt : p.views[k].points) {
      sum += (r.camera.project(camera_T_mask * p.mask.point_m(pt.row, pt.col)) - pt.px).squaredNorm();
      ++n;
    }
  }
  const double rms = std::sqrt(sum / n);
  std::printf("leave-one-view-out prediction: %.3f px RMS over %d points of %zu views\n", rms, n, folds.size());
  EXPECT_LE(rms, 2.45);
  EXPECT_GT(rms, 1.5);  // the robot's own pose error: no camera model predicts below it
}
