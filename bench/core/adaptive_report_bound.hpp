#pragma once
// The oracle bound of adaptive_report (ADAPTIVE_BOUND=1): the noise model's stddevs of the best
// views the chooser's candidate generator offers, chosen with the truth known.
#include <cstdint>

#include "handeye/core/plan.hpp"
#include "synthetic_cells.hpp"

namespace handeye::bench {

/// Prints, per seed, the noise model's predicted stddevs of flange_T_camera at the truth (true
/// mounts, true camera, true pixel sigma and flange pose sigmas) for the best `views` views: the
/// fixed plan's 4 seed views and the rest chosen greedily then improved by exchange (Fedorov) on
/// the largest-ratio criterion, and the same with the seeds exchangeable too; then which
/// parameter limits it (the same views with the principal point known, with no flange pose
/// error, with both).
void print_bound(bool taught, int seeds, int first_seed, int views, const handeye::test::CellNoise& noise,
                 core::Setup setup, const core::PlanLimits& limits);

}  // namespace handeye::bench
