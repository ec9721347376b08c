#include "handeye/core/plan.hpp"

#include <cmath>
#include <sstream>

#include "handeye/core/rotation.hpp"

namespace handeye::core {

namespace {

std::string fmt(double v, int precision = 3) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

constexpr double kDeg = M_PI / 180.0;

// The paper's translation pattern along the camera's axes: the start, then single-axis moves, then
// diagonals, each at the full and half step, alternating signs so that the set spans three
// directions early.
std::vector<Eigen::Vector3d> translation_steps(double s) {
  std::vector<Eigen::Vector3d> steps = {{0, 0, 0}};
  for (double f : {1.0, 0.5}) {
    for (const Eigen::Vector3d& d : {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(0, 0, 1),
                                     Eigen::Vector3d(-1, 0, 0), Eigen::Vector3d(0, -1, 0), Eigen::Vector3d(0, 0, -1)}) {
      steps.push_back(f * s * d);
    }
    for (int sx : {1, -1})
      for (int sy : {1, -1})
        for (int sz : {1, -1}) steps.push_back(f * s * Eigen::Vector3d(sx, sy, sz) / std::sqrt(3.0));
  }
  return steps;
}

bool eye_to_hand(const PlanScene& scene) { return scene.setup == Setup::kEyeToHand; }

// The mask in the base frame with the flange at the start (eye_to_hand: carried by the flange).
Pose start_base_T_mask(const PlanScene& scene) {
  return eye_to_hand(scene) ? Pose(scene.start_base_T_flange * scene.base_T_mask) : scene.base_T_mask;
}

// The camera's orientation in the base frame with the flange at the start (eye_to_hand: fixed).
Eigen::Matrix3d start_base_R_camera(const PlanScene& scene) {
  return eye_to_hand(scene) ? Eigen::Matrix3d(scene.flange_T_camera.linear())
                            : Eigen::Matrix3d(scene.start_base_T_flange.linear() * scene.flange_T_camera.linear());
}

Eigen::Vector3d mask_centre(const PlanScene& scene) {
  return start_base_T_mask(scene) *
         Eigen::Vector3d((scene.mask.cols - 1) * scene.mask.pitch_m / 2, (scene.mask.rows - 1) * scene.mask.pitch_m / 2, 0);
}

std::vector<Pose> translation_candidates(const PlanScene& scene, double step_m) {
  // Eye-in-hand the camera moves along its own axes; eye-to-hand the mask moves along the fixed
  // camera's axes: in both the flange translates by base_R_camera * d, its orientation kept.
  const Eigen::Matrix3d base_R_camera = start_base_R_camera(scene);
  std::vector<Pose> out;
  for (const auto& d : translation_steps(step_m)) {
    Pose p = scene.start_base_T_flange;
    p.translation() += base_R_camera * d;
    out.push_back(p);
  }
  return out;
}

// The start turned about the vertical line (base z) through the mask centre by yaw_rad, then moved
// by step_m along the turned camera's viewing axis.
Pose turned_about_base_z(const PlanScene& scene, double yaw_rad, double step_m) {
  const Eigen::Vector3d c = mask_centre(scene);
  Eigen::Vector3d vertical_point = c;
  vertical_point.z() = 0.0;  // the line through c along base z
  Pose turn = Pose::Identity();
  turn.linear() = axis_rotation(Axis::kZ, yaw_rad);
  turn.translation() = vertical_point - turn.linear() * vertical_point;
  Pose p = turn * scene.start_base_T_flange;
  // Along the viewing axis: the turned camera's (eye_in_hand), the fixed camera's (eye_to_hand).
  const Eigen::Vector3d viewing = eye_to_hand(scene) ? Eigen::Vector3d(scene.flange_T_camera.linear().col(2))
                                                     : Eigen::Vector3d((p.linear() * scene.flange_T_camera.linear()).col(2));
  p.translation() += viewing * step_m;
  return p;
}

// kNone: the translation steps with distance changes of twice the step after the single-axis moves
// (with the mask taught they separate the principal point from the camera's position across its
// viewing axis: the camera never tilts).
std::vector<Pose> none_candidates(const PlanScene& scene, double step_m) {
  std::vector<Pose> out = translation_candidates(scene, step_m);
  const Eigen::Vector3d viewing = start_base_R_camera(scene).col(2);
  std::vector<Pose> far = {scene.start_base_T_flange, scene.start_base_T_flange};
  far[0].translation() -= 2 * step_m * viewing;
  far[1].translation() += 2 * step_m * viewing;
  out.insert(out.begin() + 7, far.begin(), far.end());
  return out;
}

// kAboutBaseZ: the translation steps interleaved with turns about base z (see plan.hpp).
std::vector<Pose> about_base_z_candidates(const PlanScene& scene, const PlanOptions& options) {
  const std::vector<Pose> moves = translation_candidates(scene, options.translation_m);
  const double y = options.yaw_deg * kDeg, s = options.translation_m;
  // Distance changes of twice the step with the turns: with the mask taught they separate the
  // principal point from the camera's position across its viewing axis (next_view.hpp).
  const std::vector<Pose> turns = {
      turned_about_base_z(scene, y, 0.0),          turned_about_base_z(scene, -y, 0.0),
      turned_about_base_z(scene, 0.5 * y, 2 * s),  turned_about_base_z(scene, -0.5 * y, -2 * s),
      turned_about_base_z(scene, y, -2 * s),       turned_about_base_z(scene, -y, 2 * s),
      turned_about_base_z(scene, 0.5 * y, -s),     turned_about_base_z(scene, -0.5 * y, s),
      turned_about_base_z(scene, 0.75 * y, 0.0),   turned_about_base_z(scene, -0.75 * y, 0.0)};
  // start, +x, +y, +z, two turns, -x, -y, -z, then turns and moves alternately.
  std::vector<Pose> out(moves.begin(), moves.begin() + 4);
  out.insert(out.end(), turns.begin(), turns.begin() + 2);
  out.insert(out.end(), moves.begin() + 4, moves.begin() + 7);
  std::size_t m = 7, t = 2;
  while (m < moves.size() || t < turns.size()) {
    if (t < turns.size()) out.push_back(turns[t++]);
    if (m < moves.size()) out.push_back(moves[m++]);
  }
  return out;
}

// The tilted plans' steps, in this order: the tilt at 1, 0.5 and 1.5 times tilt_deg, each in 8
// azimuths (the 0.5 and 1.5 rings offset by half a step). One list for both set-ups' orbits.
struct OrbitStep {
  double tilt = 0.0;     ///< rad
  double azimuth = 0.0;  ///< rad, about the line of sight
};
std::vector<OrbitStep> orbit_steps(double tilt_deg) {
  constexpr int kAzimuths = 8;
  std::vector<OrbitStep> out;
  for (double tilt_scale : {1.0, 0.5, 1.5}) {
    for (int a = 0; a < kAzimuths; ++a) {
      out.push_back({tilt_deg * tilt_scale * kDeg, 2 * M_PI * (a + (tilt_scale == 1.0 ? 0.0 : 0.5)) / kAzimuths});
    }
  }
  return out;
}

// kTilted, eye_to_hand: the mask the flange carries turned about its centre by the tilt about axes
// across the line of sight from the fixed camera, in the same azimuths and tilt scales as the
// eye-in-hand orbit (the same views relative to the camera).
std::vector<Pose> tilted_mask_candidates(const PlanScene& scene, const PlanOptions& options) {
  const Eigen::Vector3d centre = mask_centre(scene);
  const Eigen::Vector3d sight = (centre - scene.flange_T_camera.translation()).normalized();  // camera to mask
  const Eigen::Vector3d e1 = sight.unitOrthogonal(), e2 = sight.cross(e1);
  std::vector<Pose> out = {scene.start_base_T_flange};
  for (const OrbitStep& step : orbit_steps(options.tilt_deg)) {
    const Eigen::Vector3d axis = std::cos(step.azimuth) * e1 + std::sin(step.azimuth) * e2;
    Pose turn = Pose::Identity();
    turn.linear() = Eigen::AngleAxisd(step.tilt, axis).toRotationMatrix();
    turn.translation() = centre - turn.linear() * centre;
    out.push_back(turn * scene.start_base_T_flange);
  }
  return out;
}

// kTilted: orbit the mask centre at the start distance; keep the start spin about the viewing axis.
std::vector<Pose> tilted_candidates(const PlanScene& scene, const PlanOptions& options) {
  if (eye_to_hand(scene)) return tilted_mask_candidates(scene, options);
  const Pose start_camera = scene.start_base_T_flange * scene.flange_T_camera;
  const Eigen::Vector3d centre = mask_centre(scene);
  const Eigen::Vector3d c0 = start_camera.translation();
  const double dist = (centre - c0).norm();
  const Eigen::Vector3d back = (c0 - centre).normalized();  // from the mask to the camera
  const Eigen::Vector3d x_hint = start_camera.linear().col(0);
  std::vector<Pose> out = {scene.start_base_T_flange};
  const Eigen::Vector3d e1 = back.unitOrthogonal(), e2 = back.cross(e1);
  for (const OrbitStep& step : orbit_steps(options.tilt_deg)) {
    const double tilt = step.tilt, az = step.azimuth;
    const Eigen::Vector3d dir = std::cos(tilt) * back + std::sin(tilt) * (std::cos(az) * e1 + std::sin(az) * e2);
    const Eigen::Vector3d pos = centre + dist * dir;
    const Eigen::Vector3d z = (centre - pos).normalized();
    Eigen::Vector3d x = x_hint - x_hint.dot(z) * z;
    x.normalize();
    Eigen::Matrix3d R;
    R << x, z.cross(x), z;
    out.push_back(make_pose(R, pos) * scene.flange_T_camera.inverse());
  }
  return out;
}

}  // namespace

PoseCheck check_view_pose(const Pose& base_T_flange, const PlanScene& scene, const PlanLimits& limits,
                          double margin_px) {
  using R = PoseRefusal;
  if (!base_T_flange.matrix().allFinite()) return PoseCheck::refuse(R::kNotFinite, "pose is not finite");
  const Eigen::Vector3d t = base_T_flange.translation();
  const char* axis = "xyz";
  for (int i = 0; i < 3; ++i) {
    if (t[i] < limits.workspace_min_m[i] || t[i] > limits.workspace_max_m[i]) {
      return PoseCheck::refuse(R::kOutsideWorkspace, std::string("flange ") + axis[i] + " = " + fmt(t[i]) +
                                                         " m is outside the workspace [" + fmt(limits.workspace_min_m[i]) +
                                                         ", " + fmt(limits.workspace_max_m[i]) + "] m");
    }
  }
  const double dist = (t - scene.start_base_T_flange.translation()).norm();
  if (dist > limits.max_distance_from_start_m) {
    return PoseCheck::refuse(R::kTooFarFromStart, "flange moves " + fmt(dist) + " m from the start pose (limit " +
                                                      fmt(limits.max_distance_from_start_m) + " m)");
  }
  const double rot = rotation_error_deg(base_T_flange, scene.start_base_T_flange);
  if (rot > limits.max_rotation_from_start_deg) {
    return PoseCheck::refuse(R::kTurnedTooFar, "flange turns " + fmt(rot, 1) + " deg from the start pose (limit " +
                                                   fmt(limits.max_rotation_from_start_deg, 1) + " deg)");
  }
  const double excess = rotation_freedom_excess_deg(base_T_flange.linear(), scene.start_base_T_flange.linear(), limits.rotation);
  if (excess > limits.rotation_freedom_tolerance_deg) {
    return PoseCheck::refuse(R::kRotationFreedom, "flange orientation departs " + fmt(excess, 6) +
                                                      " deg from what limits.rotation = \"" + to_string(limits.rotation) +
                                                      "\" allows from the start pose");
  }
  const Pose camera_T_mask = camera_T_mask_of(scene.setup, base_T_flange, scene.flange_T_camera, scene.base_T_mask);
  for (int r = 0; r < scene.mask.rows; ++r) {
    for (int col = 0; col < scene.mask.cols; ++col) {
      const Eigen::Vector3d p = camera_T_mask * scene.mask.point_m(r, col);
      const std::string point = "mask point (" + std::to_string(r) + ", " + std::to_string(col) + ")";
      if (!(p.z() > 0)) return PoseCheck::refuse(R::kMaskBehindCamera, point + " would be behind the camera");
      const Eigen::Vector2d px = scene.camera.project(p);
      if (px.x() < margin_px || px.y() < margin_px || px.x() > scene.image_width_px - 1 - margin_px ||
          px.y() > scene.image_height_px - 1 - margin_px) {
        return PoseCheck::refuse(R::kMaskOutsideImage, point + " would image at (" + fmt(px.x(), 1) + ", " + fmt(px.y(), 1) +
                                                           ") px, outside the image less a " + fmt(margin_px, 0) + " px margin");
      }
    }
  }
  return {};
}

const char* to_string(PoseRefusal refusal) {
  switch (refusal) {
    case PoseRefusal::kNone: return "none";
    case PoseRefusal::kNotFinite: return "not_finite";
    case PoseRefusal::kOutsideWorkspace: return "outside_workspace";
    case PoseRefusal::kTooFarFromStart: return "too_far_from_start";
    case PoseRefusal::kTurnedTooFar: return "turned_too_far";
    case PoseRefusal::kRotationFreedom: return "rotation_freedom";
    case PoseRefusal::kMaskBehindCamera: return "mask_behind_camera";
    case PoseRefusal::kMaskOutsideImage: return "mask_outside_image";
    case PoseRefusal::kDotOutsideImage: return "dot_outside_image";
    case PoseRefusal::kOriginDotIndistinct: return "origin_dot_indistinct";
    case PoseRefusal::kRepeatsView: return "repeats_view";
    case PoseRefusal::kRepeatsFailedPose: return "repeats_failed_pose";
    case PoseRefusal::kCrowdsStartOrientation: return "crowds_start_orientation";
    case PoseRefusal::kNearARecordedView: return "near_a_recorded_view";
  }
  return "unknown";
}

Plan plan_views(const PlanScene& scene, const PlanLimits& limits, const PlanOptions& options) {
  Plan plan;
  std::vector<Pose> candidates;
  if (limits.rotation == RotationFreedom::kAboutBaseZ) {
    candidates = about_base_z_candidates(scene, options);
  } else if (limits.rotation == RotationFreedom::kNone) {
    candidates = none_candidates(scene, options.translation_m);
  } else if (options.kind == PlanOptions::Kind::kTranslations) {
    candidates = translation_candidates(scene, options.translation_m);
  } else {
    candidates = tilted_candidates(scene, options);
  }
  for (const Pose& p : candidates) {
    if (static_cast<int>(plan.base_T_flange.size()) >= options.views) break;
    const PoseCheck c = check_view_pose(p, scene, limits, options.margin_px);
    if (c.ok()) {
      plan.base_T_flange.push_back(p);
    } else {
      plan.rejected.push_back(c);
    }
  }
  return plan;
}

}  // namespace handeye::core
