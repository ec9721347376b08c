// Detection power of the check of a stored result (core/verify.hpp) against the size of a camera
// mount knock, and its false alarm rate on an unchanged cell, over seeded synthetic cells: each
// seed calibrates once (15 views) and is checked on 4 fresh views of the cell with the mount
// moved. Prints a table for docs/benchmarks.md. Usage: verify_report [SEEDS] [CHECK_VIEWS]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/core/verify.hpp"
#include "synthetic_cells.hpp"  // verify_cell, shared with tests/core/verify_test.cpp

using namespace handeye::core;

namespace {

// The realistic cell of the verify tests (tests/support/synthetic_cells.hpp): 0.3 px, 0.2 mm /
// 0.02 deg undeclared flange pose error, the principal point 10 px off, a lens's k1.
using handeye::test::verify_cell;

struct Knock {
  const char* label;
  Eigen::Vector3d rotation_deg;
  Eigen::Vector3d translation_mm;
};

}  // namespace

int main(int argc, char** argv) {
  const int seeds = argc > 1 ? std::atoi(argv[1]) : 100;
  const int check_views = argc > 2 ? std::atoi(argv[2]) : 4;
  const std::vector<Knock> knocks = {
      {"none", {0, 0, 0}, {0, 0, 0}},           {"0.1 mm along x", {0, 0, 0}, {0.1, 0, 0}},
      {"0.2 mm along x", {0, 0, 0}, {0.2, 0, 0}}, {"0.5 mm along x", {0, 0, 0}, {0.5, 0, 0}},
      {"1 mm along x", {0, 0, 0}, {1.0, 0, 0}},
      {"0.2 mm along z", {0, 0, 0}, {0, 0, 0.2}}, {"0.5 mm along z", {0, 0, 0}, {0, 0, 0.5}},
      {"0.02 deg about x", {0.02, 0, 0}, {0, 0, 0}}, {"0.05 deg about x", {0.05, 0, 0}, {0, 0, 0}},
      {"0.1 deg about x", {0.1, 0, 0}, {0, 0, 0}},
      {"0.2 deg about x", {0.2, 0, 0}, {0, 0, 0}},   {"0.05 deg about z", {0, 0, 0.05}, {0, 0, 0}},
  };
  for (const auto plan : {SyntheticSceneOptions::Plan::kTranslations, SyntheticSceneOptions::Plan::kTiltedViews}) {
    std::vector<int> drifted(knocks.size(), 0);
    std::vector<double> rms(knocks.size(), 0.0), expected(knocks.size(), 0.0);
    for (int s = 1; s <= seeds; ++s) {
      const SyntheticScene cal = make_synthetic_scene(verify_cell(plan, static_cast<std::uint64_t>(s), 15));
      const StoredModel model = stored_model_of(calibrate(cal.problem));
      for (std::size_t k = 0; k < knocks.size(); ++k) {
        Eigen::Matrix<double, 6, 1> d;
        d << knocks[k].rotation_deg * M_PI / 180.0, knocks[k].translation_mm * 1e-3;
        SyntheticSceneOptions o = verify_cell(plan, static_cast<std::uint64_t>(s) + 100000, check_views);
        o.flange_T_camera = perturb_left(cal.true_flange_T_camera, d);  // about / along the flange axes
        o.base_T_mask = cal.true_base_T_mask;
        const PredictionCheck c = check_prediction(model, cal.problem.mask, make_synthetic_scene(o).problem.views);
        drifted[k] += c.verdict == CheckVerdict::kDrifted;
        rms[k] += c.rms_px / seeds;
        expected[k] += c.expected_rms_px / seeds;
      }
    }
    std::printf("\n%s plan, %d seeds, %d check views, false alarm rate 0.1 %%\n",
                plan == SyntheticSceneOptions::Plan::kTranslations ? "translations (taught mask)" : "tilted (mask estimated)", seeds,
                check_views);
    std::printf("| knock of the mount (flange axes) | reported drifted | mean RMS px | mean expected px |\n|---|---|---|---|\n");
    for (std::size_t k = 0; k < knocks.size(); ++k) {
      std::printf("| %s | %d of %d | %.3f | %.3f |\n", knocks[k].label, drifted[k], seeds, rms[k], expected[k]);
    }
  }
  return 0;
}
