// The procedure's sequence of view poses (private to the procedure): the fixed plan's poses in
// order, or, with the adaptive plan (core/next_view.hpp), its seed views and then each next pose
// chosen from the live estimate when it is asked for.
//
// Contract: every pose handed out was checked by check_view_pose (plan_views or the chooser); the
// procedure checks it again right before it commands it. known(k) says whether view k's pose is
// decided without a newer estimate (the procedure then commands it while the previous frame is
// still being processed).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "handeye/core/next_view.hpp"
#include "handeye/core/plan.hpp"

namespace handeye::procedure {

class ViewSequence {
 public:
  ViewSequence(core::Plan fixed, const core::PlanOptions& plan, double target_rotation_deg, double target_translation_m,
               int min_views);

  /// The views planned for progress: the fixed plan's size, or the adaptive budget.
  [[nodiscard]] int planned() const;
  /// Whether view k's pose is decided without a newer estimate.
  [[nodiscard]] bool known(int k) const;
  /// View k's pose (k = the number of views decided so far, or one already decided). Adaptive:
  /// chosen from `live` (null: none); nullopt when the sequence ends, `why` saying why.
  std::optional<core::Pose> pose(int k, const core::CalibrationProblem& problem, const core::CalibrationResult* live,
                                 const core::PlanScene& scene, const core::PlanLimits& limits, std::string& why);
  /// View k's detection failed (or no frame came): the adaptive plan never chooses its pose again.
  void failed(int k);
  /// The poses decided so far, in view order (the session's plan).
  [[nodiscard]] const std::vector<core::Pose>& poses() const { return poses_; }
  /// The plan in words, for the "planned" progress event: views planned (or the budget and the
  /// seeds), candidates refused and the first reason.
  [[nodiscard]] std::string summary() const;
  /// The session's plan kind: "translations", "tilted" or "adaptive".
  [[nodiscard]] std::string kind() const;
  [[nodiscard]] bool adaptive() const { return adaptive_; }
  /// Adaptive: the views taken from the fixed plan before the chooser (core::AdaptiveOptions).
  [[nodiscard]] int seed_views() const { return options_.seed_views; }

 private:
  core::Plan fixed_;
  core::PlanOptions::Kind fixed_kind_;
  bool adaptive_ = false;
  core::AdaptiveOptions options_;
  std::vector<core::Pose> poses_;
};

}  // namespace handeye::procedure
