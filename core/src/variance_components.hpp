// Restricted maximum likelihood (REML) of the noise model's variances on the linearised
// calibration (private to core/).
//
// Groups: g = 0 the pixel variance sigma^2, g = 1 the flange rotation variance s_r^2, g = 2 the
// flange translation variance s_t^2. With the linearised model of mixed_system.hpp, the REML
// log-likelihood (constants dropped) is
//   l = -1/2 [ N log sigma^2 + sum_k log |D_k| + log |H| + Q ],
// N the number of pixel residuals, Q the penalised residual. Its derivative with respect to
// eta_g = log(variance_g) is (observed - redundancy) / 2: for the pose groups |u_g|^2 - r_g with
// r_g = 3K - trace(Cov u_g), for the pixels |e|^2_W / sigma^2 - r_0 with r_0 = N - p - r_1 - r_2.
// Setting it to zero is Foerstner's / Helmert's variance component estimate (each group's
// variance = its weighted squared residual / its redundancy); the maximiser here is a Newton
// ascent in eta with that analytic score, a finite-difference Hessian and a line search, falling
// back to the Foerstner step, with lower bounds (a pose variance whose effect on the pixels is
// below 1e-6 of the pixel variance is "unresolved", the bound is held when the score points
// below it). A declared value s0^2 is an inverse-gamma prior with nu0 pseudo-observations: the
// score gains nu0 (s0^2 / s^2 - 1) / 2, i.e. s^2 = (|delta|^2 + nu0 s0^2) / (r + nu0).
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "mixed_system.hpp"

namespace handeye::core::detail {

struct RemlSettings {
  std::array<bool, 3> free{true, true, true};          ///< which variances are estimated
  std::array<std::optional<double>, 3> prior_variance;  ///< declared values (pose groups)
  double prior_pseudo_observations = 6.0;
  /// Weak prior on the ratio of the flange sigmas when both are estimated without a declared value:
  /// log(s_t / (lever s_r)) ~ N(0, log(spread)^2). 0 disables.
  double ratio_lever_m = 0.0;
  double ratio_spread = 4.0;
  /// Upper bounds of the variances: sigma^2 (px^2), s_r^2 (rad^2), s_t^2 (m^2).
  std::array<double, 3> max_variance{1e6, 0.09, 0.01};
  int max_iterations = 40;
};

struct RemlResult {
  std::array<double, 3> variance{};  ///< sigma^2 (px^2), s_r^2 (rad^2), s_t^2 (m^2)
  std::array<double, 3> redundancy{};
  std::array<bool, 3> at_lower_bound{false, false, false};
  std::array<bool, 3> at_upper_bound{false, false, false};
  int iterations = 0;
  bool ok = false;
};

/// Estimates the free variances from `start` (the fixed ones stay).
RemlResult estimate_variances(const std::vector<ViewGram>& views, std::array<double, 3> start,
                              const RemlSettings& settings);

/// Per-component sigmas (rotation x3, translation x3) of variances (s_r^2, s_t^2).
Vector6d pose_sigmas(double rotation_variance, double translation_variance);

}  // namespace handeye::core::detail
