// Mask-viewing poses for the calibration procedure, each checked before it may be commanded.
//
// Plans are built around the start pose from the current estimates (flange_T_camera, base_T_mask,
// the camera), and every pose is checked against the motion limits (workspace box for the flange
// origin, distance and rotation from the start pose) and against the predicted visibility of the
// whole mask (every point in front of the camera and inside the image by a margin). A pose that
// fails is left out with its reason; nothing unchecked is returned.
//
//  - kTranslations: the paper's plan. The flange keeps its orientation and moves along the
//    camera's own axes (so that some moves go along the viewing direction), in a pattern of steps.
//  - kTilted: views orbiting the mask centre at the start distance, tilted by tilt_deg in several
//    azimuths, looking at the mask centre, with the start pose's spin about the viewing axis.
//
// Eye-to-hand (PlanScene::setup): the camera is fixed and the flange carries the mask, so the same
// plans move the mask instead: kTranslations moves the flange (its orientation kept) along the
// fixed camera's axes; kTilted turns the mask about its own centre by tilt_deg about axes across
// the line of sight (the same views relative to the camera, at the same distance); the restricted
// plans move along, and turn about base z through, the mask centre the same way. Every limit is
// checked on the flange poses these give, and the visibility on the mask the flange carries.
//
// Arms with restricted rotation (PlanLimits::rotation, configured as limits.rotation): a gantry
// that only translates (kNone) or a SCARA / 4-axis arm that also turns about the base's vertical
// axis (kAboutBaseZ). check_view_pose refuses any pose whose orientation differs from the start's
// beyond what the freedom allows, so nothing any planner returns can ask for more; plan_views
// builds its candidates within the freedom whatever the kind:
//  - kNone: the translation plan with two distance changes of twice the step after the single-axis
//    moves (with the mask unknown the solver then needs the camera's position given: it is not
//    observable, calibrate.hpp).
//  - kAboutBaseZ: the translation plan's steps interleaved with turns of the flange about the
//    vertical line (base z) through the mask centre by +-yaw_deg and +-yaw_deg / 2, at the start
//    height and a step above and below (the lever arm of those turns gives the camera's position
//    across the axis; its height along the axis needs the mask taught or a given value).
#pragma once

#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/problem.hpp"
#include "handeye/core/rotation_freedom.hpp"

namespace handeye::core {

struct PlanLimits {
  Eigen::Vector3d workspace_min_m{-1.0, -1.0, 0.0};  ///< flange origin, base frame
  Eigen::Vector3d workspace_max_m{1.0, 1.0, 1.0};
  double max_distance_from_start_m = 0.15;
  double max_rotation_from_start_deg = 40.0;
  RotationFreedom rotation = RotationFreedom::kFree;
  /// A restricted pose may depart from the freedom by at most this (deg): rounding only.
  double rotation_freedom_tolerance_deg = 1e-6;
};

struct PlanScene {
  /// eye_in_hand: the two mounts below are flange_T_camera and base_T_mask; eye_to_hand:
  /// base_T_camera and flange_T_mask (setup.hpp), and the flange carries the mask in front of the
  /// fixed camera.
  Setup setup = Setup::kEyeInHand;
  Pose start_base_T_flange = Pose::Identity();
  Pose flange_T_camera = Pose::Identity();  ///< current estimate of the camera's mount
  Pose base_T_mask = Pose::Identity();      ///< current estimate of the mask's mount
  CameraModel camera;
  int image_width_px = 0;
  int image_height_px = 0;
  MaskSpec mask;
};

struct PlanOptions {
  enum class Kind { kTranslations, kTilted };
  Kind kind = Kind::kTranslations;
  int views = 12;
  double translation_m = 0.04;  ///< largest step along each camera axis
  double tilt_deg = 20.0;
  double yaw_deg = 25.0;        ///< kAboutBaseZ: the largest turn about base z
  double margin_px = 20.0;      ///< every mask point at least this far inside the image
  /// The procedure's adaptive plan (next_view.hpp): this plan's first views, then each next view
  /// chosen from the live estimate; `views` is then the budget. plan_views ignores it.
  bool adaptive = false;
};

/// Why a flange pose is refused (kNone: it passes). One per check, in the order they run.
enum class PoseRefusal {
  kNone,
  kNotFinite,            ///< the pose holds a NaN or an infinity
  kOutsideWorkspace,     ///< the flange origin is outside limits.workspace_{min,max}_m
  kTooFarFromStart,      ///< beyond limits.max_distance_from_start_m
  kTurnedTooFar,         ///< beyond limits.max_rotation_from_start_deg
  kRotationFreedom,      ///< an orientation limits.rotation does not allow (RotationFreedom)
  kMaskBehindCamera,     ///< a mask point would be behind the camera
  kMaskOutsideImage,     ///< a mask point (a dot centre) would image outside the image less the margin
  kDotOutsideImage,      ///< a dot's edge would (check_dot_extent, next_view.hpp)
  kOriginDotIndistinct,  ///< a modified grid's origin dot would not image distinctly larger
  kRepeatsView,          ///< the adaptive planner: too close to a view taken
  kRepeatsFailedPose,    ///< the adaptive planner: too close to a pose whose view failed
  kCrowdsStartOrientation,  ///< the adaptive planner, mask taught: as many views at one turned orientation as at the start's
  kNearARecordedView,    ///< a check's pose (verify.hpp): too close to a view the calibration recorded
};

/// The refusal's name in snake case ("outside_workspace", ...; "none" for kNone).
const char* to_string(PoseRefusal refusal);

/// A pose check's outcome: the kind decides, the reason is the operator's sentence (naming the
/// limit or the point; empty when the pose passes).
struct PoseCheck {
  PoseRefusal refusal = PoseRefusal::kNone;
  std::string reason;
  bool ok() const { return refusal == PoseRefusal::kNone; }
  static PoseCheck refuse(PoseRefusal why, std::string reason) { return {why, std::move(reason)}; }
};

/// Checks one flange pose against the limits and the mask's predicted visibility.
PoseCheck check_view_pose(const Pose& base_T_flange, const PlanScene& scene, const PlanLimits& limits,
                          double margin_px);

struct Plan {
  std::vector<Pose> base_T_flange;    ///< every one passed check_view_pose
  std::vector<PoseCheck> rejected;  ///< candidates left out, each with its refusal
};

/// Plans up to options.views poses (fewer when candidates fail their checks).
Plan plan_views(const PlanScene& scene, const PlanLimits& limits, const PlanOptions& options);

}  // namespace handeye::core
