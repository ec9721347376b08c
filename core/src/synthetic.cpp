#include "handeye/core/synthetic.hpp"

#include <cmath>
#include <random>
#include <stdexcept>

#include "handeye/core/rotation.hpp"

namespace handeye::core {

CameraModel SyntheticSceneOptions::default_camera() {
  CameraModel c;
  c.focal_length_px = 1200.0;
  c.principal_point_px = {640.0, 512.0};
  return c;
}

Pose SyntheticSceneOptions::default_flange_T_camera() {
  // A camera beside the tool, looking along the flange z axis, turned a little.
  return make_pose(euler_to_matrix(Eigen::Vector3d(92.0, 4.0, -3.0) * M_PI / 180.0, kIntrinsicZYX),
                   Eigen::Vector3d(0.045, -0.030, 0.085));
}

Pose SyntheticSceneOptions::default_base_T_mask() {
  // On the table, z into the table (away from a camera above it).
  return make_pose(axis_rotation(Axis::kX, M_PI) * axis_rotation(Axis::kZ, 0.3),
                   Eigen::Vector3d(0.55, -0.12, 0.02));
}

Pose SyntheticSceneOptions::default_base_T_camera() {
  // Above the working volume, looking down (camera z = -base z), turned a little about its axis.
  return make_pose(axis_rotation(Axis::kX, M_PI) * euler_to_matrix(Eigen::Vector3d(20.0, 3.0, -2.0) * M_PI / 180.0, kIntrinsicZYX),
                   Eigen::Vector3d(0.70, 0.20, 1.30));
}

Pose SyntheticSceneOptions::default_flange_T_mask() {
  // On the flange face, off its axis, z into the flange.
  return make_pose(axis_rotation(Axis::kX, M_PI) * axis_rotation(Axis::kZ, 0.4), Eigen::Vector3d(0.03, -0.02, 0.06));
}

SyntheticSceneOptions SyntheticSceneOptions::eye_to_hand() {
  SyntheticSceneOptions o;
  o.setup = Setup::kEyeToHand;
  o.flange_T_camera = default_base_T_camera();
  o.base_T_mask = default_flange_T_mask();
  return o;
}

namespace {

Eigen::Matrix3d look_at(const Eigen::Vector3d& from, const Eigen::Vector3d& to, const Eigen::Vector3d& x_hint) {
  const Eigen::Vector3d z = (to - from).normalized();
  Eigen::Vector3d x = x_hint - x_hint.dot(z) * z;
  if (x.norm() < 1e-6) x = z.unitOrthogonal();
  x.normalize();
  Eigen::Matrix3d R;
  R << x, z.cross(x), z;
  return R;
}

/// The scene's random numbers, drawn in one order (a seed gives the same scene).
struct Draws {
  explicit Draws(std::uint64_t seed) : rng(seed) {}
  std::mt19937_64 rng;
  std::normal_distribution<double> gauss{0.0, 1.0};
  std::uniform_real_distribution<double> uni{-1.0, 1.0};
  std::uniform_real_distribution<double> unit{0.0, 1.0};
};

/// The mask centre and axes in the base frame, and the start camera pose looking at the centre.
struct SceneFrame {
  Eigen::Vector3d centre, mask_z, mask_x, start_pos;
  Eigen::Matrix3d spin, start_R;
};

SceneFrame scene_frame(const SyntheticSceneOptions& o) {
  SceneFrame f;
  const Eigen::Vector3d centre_mask((o.mask.cols - 1) * o.mask.pitch_m / 2, (o.mask.rows - 1) * o.mask.pitch_m / 2, 0);
  f.centre = o.base_T_mask * centre_mask;
  f.mask_z = o.base_T_mask.linear().col(2);
  f.mask_x = o.base_T_mask.linear().col(0);
  f.start_pos = f.centre - o.standoff_m * f.mask_z;
  f.spin = axis_rotation(Axis::kZ, o.camera_spin_deg * M_PI / 180.0);
  f.start_R = look_at(f.start_pos, f.centre, f.mask_x) * f.spin;
  return f;
}

/// View k's camera pose: the start pose translated (translation plan), or a tilted view of the
/// mask centre from about the standoff.
Pose draw_camera_pose(const SyntheticSceneOptions& o, const SceneFrame& f, int k, Draws& d) {
  if (o.plan == SyntheticSceneOptions::Plan::kTranslations) {
    Eigen::Vector3d delta = Eigen::Vector3d::Zero();
    if (k > 0) delta = Eigen::Vector3d(d.uni(d.rng), d.uni(d.rng), d.uni(d.rng)) * o.translation_range_m;
    return make_pose(f.start_R, f.start_pos + delta);
  }
  const double tilt = (k == 0 ? 0.0 : (0.25 + 0.75 * d.unit(d.rng)) * o.max_tilt_deg) * M_PI / 180.0;
  const double azimuth = 2 * M_PI * d.unit(d.rng);
  const Eigen::Vector3d away = -f.mask_z;  // from the mask towards the camera side
  const Eigen::Vector3d e1 = f.mask_x, e2 = away.cross(f.mask_x);
  const Eigen::Vector3d dir = std::cos(tilt) * away + std::sin(tilt) * (std::cos(azimuth) * e1 + std::sin(azimuth) * e2);
  const double dist = o.standoff_m * (0.9 + 0.2 * d.unit(d.rng));
  const Eigen::Vector3d pos = f.centre + dist * dir;
  const Eigen::Vector3d aim = f.centre + 0.01 * Eigen::Vector3d(d.uni(d.rng), d.uni(d.rng), 0);
  const Eigen::Matrix3d R = look_at(pos, aim, f.mask_x) * f.spin * axis_rotation(Axis::kZ, 0.5 * d.uni(d.rng));
  return make_pose(R, pos);
}

/// The scene in which the plan's camera poses are drawn: the options themselves (eye_in_hand), or,
/// in eye_to_hand, the same with the mask at the eye-in-hand default pose (only camera_T_mask is
/// taken from it).
SyntheticSceneOptions drawing_scene(const SyntheticSceneOptions& o) {
  SyntheticSceneOptions d = o;
  if (o.setup == Setup::kEyeToHand) d.base_T_mask = SyntheticSceneOptions::default_base_T_mask();
  return d;
}

/// The flange pose that gives the camera pose `drawn` of the drawing scene.
Pose flange_pose_of(const SyntheticSceneOptions& o, const SyntheticSceneOptions& drawing, const Pose& drawn) {
  if (o.setup != Setup::kEyeToHand) return drawn * o.flange_T_camera.inverse();
  return o.flange_T_camera * drawn.inverse() * drawing.base_T_mask * o.base_T_mask.inverse();
}

/// The exact view from the camera pose `drawn` of the drawing scene: every mask point in front of
/// the camera and inside the image.
View exact_view_at(const SyntheticSceneOptions& o, const SyntheticSceneOptions& drawing, const CameraModel& camera,
                   const Pose& drawn) {
  const Pose camera_T_mask = drawn.inverse() * drawing.base_T_mask;
  View v;
  v.base_T_flange = flange_pose_of(o, drawing, drawn);
  for (int r = 0; r < o.mask.rows; ++r) {
    for (int c = 0; c < o.mask.cols; ++c) {
      const Eigen::Vector3d pc = camera_T_mask * o.mask.point_m(r, c);
      if (pc.z() <= 0) continue;
      const Eigen::Vector2d px = camera.project(pc);
      if (px.x() < 0 || px.y() < 0 || px.x() > o.image_width_px - 1 || px.y() > o.image_height_px - 1) continue;
      v.points.push_back({r, c, px});
    }
  }
  return v;
}

/// The view as reported: pixel noise, outliers, and the flange pose error.
View noisy_view_of(const SyntheticSceneOptions& o, const View& exact, Draws& d) {
  View v = exact;
  for (auto& p : v.points) p.px += o.pixel_noise_px * Eigen::Vector2d(d.gauss(d.rng), d.gauss(d.rng));
  for (int i = 0; i < o.outliers_per_view && !v.points.empty(); ++i) {
    auto& p = v.points[static_cast<std::size_t>(d.unit(d.rng) * static_cast<double>(v.points.size())) % v.points.size()];
    const double mag = 5.0 + 15.0 * d.unit(d.rng), ang = 2 * M_PI * d.unit(d.rng);
    p.px += mag * Eigen::Vector2d(std::cos(ang), std::sin(ang));
  }
  Eigen::Matrix<double, 6, 1> pose_noise;
  pose_noise << o.flange_rotation_noise_deg * M_PI / 180.0 * Eigen::Vector3d(d.gauss(d.rng), d.gauss(d.rng), d.gauss(d.rng)),
      o.flange_translation_noise_m * Eigen::Vector3d(d.gauss(d.rng), d.gauss(d.rng), d.gauss(d.rng));
  v.base_T_flange = perturb_left(exact.base_T_flange, pose_noise);
  return v;
}

/// The scene's truth and its problems, without views.
SyntheticScene empty_scene(const SyntheticSceneOptions& o) {
  SyntheticScene s;
  s.true_flange_T_camera = o.flange_T_camera;
  s.true_base_T_mask = o.base_T_mask;
  s.true_camera = o.camera;
  s.true_camera.principal_point_px += o.principal_point_offset_px;
  s.true_camera.k1 += o.lens_k1;
  s.true_camera.k2 += o.lens_k2;
  s.problem.setup = o.setup;
  s.problem.camera = o.camera;
  s.problem.mask = o.mask;
  s.problem.image_size_px = Eigen::Vector2i(o.image_width_px, o.image_height_px);
  if (o.mask_pose_taught) s.problem.base_T_mask = o.base_T_mask;
  if (o.declare_flange_noise) {
    s.problem.flange_pose_sigma = FlangePoseSigma{o.flange_translation_noise_m, o.flange_rotation_noise_deg};
  }
  s.exact = s.problem;
  s.exact.camera = s.true_camera;
  return s;
}

}  // namespace

SyntheticScene make_synthetic_scene(const SyntheticSceneOptions& o) {
  if (o.num_views < 1) throw std::invalid_argument("synthetic scene: num_views must be >= 1");
  Draws d(o.seed);
  SyntheticScene s = empty_scene(o);
  const SyntheticSceneOptions drawing = drawing_scene(o);
  const SceneFrame frame = scene_frame(drawing);
  int attempts = 0;
  for (int k = 0; k < o.num_views;) {
    if (++attempts > 1000 * o.num_views) throw std::runtime_error("synthetic scene: cannot place views seeing the mask");
    View exact = exact_view_at(o, drawing, s.true_camera, draw_camera_pose(drawing, frame, k, d));
    if (static_cast<double>(exact.points.size()) < o.min_visible_fraction * o.mask.rows * o.mask.cols) continue;
    View noisy = noisy_view_of(o, exact, d);
    s.true_base_T_flange.push_back(exact.base_T_flange);
    s.exact.views.push_back(std::move(exact));
    s.problem.views.push_back(std::move(noisy));
    ++k;
  }
  return s;
}

SyntheticCell::SyntheticCell(const SyntheticSceneOptions& options) : o_(options), true_camera_(options.camera), rng_(options.seed) {
  true_camera_.principal_point_px += o_.principal_point_offset_px;
  true_camera_.k1 += o_.lens_k1;
  true_camera_.k2 += o_.lens_k2;
}

Pose SyntheticCell::start_base_T_flange() const {
  if (o_.setup == Setup::kEyeToHand) {
    const SyntheticSceneOptions drawing = drawing_scene(o_);
    const SceneFrame f = scene_frame(drawing);
    return flange_pose_of(o_, drawing, make_pose(f.start_R, f.start_pos));
  }
  const Eigen::Vector3d centre = o_.base_T_mask * Eigen::Vector3d((o_.mask.cols - 1) * o_.mask.pitch_m / 2,
                                                                  (o_.mask.rows - 1) * o_.mask.pitch_m / 2, 0);
  const Eigen::Vector3d start_pos = centre - o_.standoff_m * o_.base_T_mask.linear().col(2);
  const Eigen::Matrix3d R =
      look_at(start_pos, centre, o_.base_T_mask.linear().col(0)) * axis_rotation(Axis::kZ, o_.camera_spin_deg * M_PI / 180.0);
  return make_pose(R, start_pos) * o_.flange_T_camera.inverse();
}

CalibrationProblem SyntheticCell::empty_problem() const {
  CalibrationProblem p;
  p.setup = o_.setup;
  p.camera = o_.camera;
  p.mask = o_.mask;
  p.image_size_px = Eigen::Vector2i(o_.image_width_px, o_.image_height_px);
  if (o_.mask_pose_taught) p.base_T_mask = o_.base_T_mask;
  if (o_.declare_flange_noise) p.flange_pose_sigma = FlangePoseSigma{o_.flange_translation_noise_m, o_.flange_rotation_noise_deg};
  return p;
}

View SyntheticCell::view_at(const Pose& commanded) {
  std::normal_distribution<double> gauss(0.0, 1.0);
  View v;
  const Pose camera_T_mask = o_.setup == Setup::kEyeToHand ? camera_T_mask_of(o_.setup, commanded, o_.flange_T_camera, o_.base_T_mask)
                                                          : Pose((commanded * o_.flange_T_camera).inverse() * o_.base_T_mask);
  for (int r = 0; r < o_.mask.rows; ++r) {
    for (int c = 0; c < o_.mask.cols; ++c) {
      const Eigen::Vector3d pc = camera_T_mask * o_.mask.point_m(r, c);
      if (pc.z() <= 0) continue;
      const Eigen::Vector2d px = true_camera_.project(pc) + o_.pixel_noise_px * Eigen::Vector2d(gauss(rng_), gauss(rng_));
      if (px.x() < 0 || px.y() < 0 || px.x() > o_.image_width_px - 1 || px.y() > o_.image_height_px - 1) continue;
      v.points.push_back({r, c, px});
    }
  }
  Eigen::Matrix<double, 6, 1> e;
  e << o_.flange_rotation_noise_deg * M_PI / 180.0 * Eigen::Vector3d(gauss(rng_), gauss(rng_), gauss(rng_)),
      o_.flange_translation_noise_m * Eigen::Vector3d(gauss(rng_), gauss(rng_), gauss(rng_));
  v.base_T_flange = perturb_left(commanded, e);
  return v;
}

}  // namespace handeye::core
