#include "view_sequence.hpp"

#include <cmath>
#include <cstdio>

namespace handeye::procedure {

ViewSequence::ViewSequence(core::Plan fixed, const core::PlanOptions& plan, double target_rotation_deg,
                           double target_translation_m, int min_views)
    : fixed_(std::move(fixed)), fixed_kind_(plan.kind), adaptive_(plan.adaptive) {
  options_.views = plan.views;
  options_.min_views = min_views;
  options_.next.margin_px = plan.margin_px;
  options_.next.candidates.translation_m = plan.translation_m;
  options_.next.candidates.distance_m = plan.translation_m;
  options_.next.candidates.tilt_deg = plan.tilt_deg;
  // No target: the chooser still needs units to weigh rotation against translation.
  if (target_rotation_deg > 0) options_.next.target.rotation_deg = target_rotation_deg;
  if (target_translation_m > 0) options_.next.target.translation_m = target_translation_m;
  options_.stop_at_target = target_rotation_deg > 0 || target_translation_m > 0;
  if (!adaptive_) poses_ = fixed_.base_T_flange;
}

void ViewSequence::failed(int k) {
  if (k >= 0 && k < static_cast<int>(poses_.size())) options_.next.avoid.push_back(poses_[static_cast<std::size_t>(k)]);
}

int ViewSequence::planned() const { return adaptive_ ? options_.views : static_cast<int>(fixed_.base_T_flange.size()); }

bool ViewSequence::known(int k) const {
  if (k < static_cast<int>(poses_.size())) return true;
  return adaptive_ && k < options_.seed_views && k < static_cast<int>(fixed_.base_T_flange.size());
}

std::string ViewSequence::kind() const {
  if (adaptive_) return "adaptive";
  return fixed_kind_ == core::PlanOptions::Kind::kTilted ? "tilted" : "translations";
}

std::string ViewSequence::summary() const {
  const std::string fixed_kind = fixed_kind_ == core::PlanOptions::Kind::kTilted ? "tilted" : "translations";
  const std::string refused = std::to_string(fixed_.rejected.size()) + " candidates refused" +
                              (fixed_.rejected.empty() ? std::string() : " (first: " + fixed_.rejected.front().reason + ")");
  if (!adaptive_) return std::to_string(planned()) + " views planned, " + refused;
  return "adaptive plan: up to " + std::to_string(planned()) + " views, the first " + std::to_string(options_.seed_views) +
         " from the " + fixed_kind + " plan (" + std::to_string(fixed_.base_T_flange.size()) +
         " fit), then each chosen from the live estimate; " + refused;
}

namespace {
/// The largest stddevs of s, each times sqrt(scale) (the covariance scale the view scatter is
/// expected to apply: NextView::scale_now, scale_predicted).
std::string stddevs(const core::PredictedStddev& s, double scale) {
  char buf[96];
  const double f = std::sqrt(scale);
  std::snprintf(buf, sizeof buf, "%.4f deg, %.4f mm", f * s.rotation_deg.maxCoeff(), f * s.translation_m.maxCoeff() * 1e3);
  return buf;
}
}  // namespace

std::optional<core::Pose> ViewSequence::pose(int k, const core::CalibrationProblem& problem, const core::CalibrationResult* live,
                                             const core::PlanScene& scene, const core::PlanLimits& limits, std::string& why) {
  why.clear();
  if (k < static_cast<int>(poses_.size())) return poses_[static_cast<std::size_t>(k)];
  if (!adaptive_) return std::nullopt;
  const core::AdaptiveStep step = core::adaptive_step(fixed_, k, problem, live, scene, limits, options_);
  switch (step.kind) {
    case core::AdaptiveStep::Kind::kSeed: why = "seed view of the fixed plan"; break;
    case core::AdaptiveStep::Kind::kFallback: why = "no estimate yet: the fixed plan's next view"; break;
    case core::AdaptiveStep::Kind::kChosen:
      why = "chosen among " + std::to_string(step.choice.candidates - step.choice.rejected) +
            " candidates: largest stddevs " + stddevs(step.choice.now_noise_model, step.choice.scale_now) + " now, " +
            stddevs(step.choice.predicted, 1.0) + " predicted";  // predicted carries scale_predicted already
      break;
    case core::AdaptiveStep::Kind::kStop:
      if (step.budget_used) {
        why = "the view budget is used";
      } else if (step.choice.status == core::NextViewStatus::kNoGain) {
        why = "no candidate reduces the largest stddev by " +
              std::to_string(static_cast<int>(options_.next.min_relative_gain * 100)) + " %";
      } else if (step.choice.status == core::NextViewStatus::kNoCandidate) {
        why = "no candidate passes the limits and visibility checks (first: " + step.choice.first_rejection.reason + ")";
      } else if (step.choice.status == core::NextViewStatus::kTargetMet) {
        why = "the uncertainty target is met";
      } else {
        why = "the fixed plan is used up";
      }
      return std::nullopt;
  }
  poses_.push_back(step.base_T_flange);
  return step.base_T_flange;
}

}  // namespace handeye::procedure
