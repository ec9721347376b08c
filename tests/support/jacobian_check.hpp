// The refinement's analytic Jacobians against central differences, for one view: the parameters'
// (J) and the view's pose correction's (B), at a given correction. One check for both set-ups'
// tests (tests/core/calibrate_test.cpp, tests/core/eye_to_hand_test.cpp).
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "handeye/core/refine.hpp"

namespace handeye::test {

inline void expect_jacobians_match_central_differences(const core::ReprojectionModel& model, int view,
                                                       const core::ModelParameters& p, const core::PoseCorrection& delta) {
  Eigen::VectorXd r, rp, rm;
  Eigen::MatrixXd J, B;
  model.view(view, p, delta, r, &J, &B);
  for (int j = 0; j < model.num_parameters(); ++j) {
    const std::string& name = model.names()[static_cast<std::size_t>(j)];
    const double h = name == "focal_length_px" ? 1e-3 : name.rfind("principal", 0) == 0 ? 1e-4 : 1e-6;
    Eigen::VectorXd dx = Eigen::VectorXd::Zero(model.num_parameters());
    dx[j] = h;
    model.view(view, model.plus(p, dx), delta, rp);
    model.view(view, model.plus(p, -dx), delta, rm);
    const Eigen::VectorXd num = (rp - rm) / (2 * h);
    EXPECT_LT((J.col(j) - num).norm(), 1e-5 * num.norm()) << name;
  }
  for (int j = 0; j < 6; ++j) {
    core::PoseCorrection d = delta;
    d[j] += 1e-7;
    model.view(view, p, d, rp);
    d[j] -= 2e-7;
    model.view(view, p, d, rm);
    const Eigen::VectorXd num = (rp - rm) / 2e-7;
    EXPECT_LT((B.col(j) - num).norm(), 1e-5 * num.norm()) << "pose correction " << j;
  }
}

}  // namespace handeye::test
