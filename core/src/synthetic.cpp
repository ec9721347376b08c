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

}  // namespace

SyntheticScene make_synthetic_scene(const SyntheticSceneOptions& o) {
  if (o.num_views < 1) throw std::invalid_argument("synthetic scene: num_views must be >= 1");
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);

  SyntheticScene s;
  s.true_flange_T_camera = o.flange_T_camera;
  s.true_base_T_mask = o.base_T_mask;
  s.true_camera = o.camera;
  s.true_camera.principal_point_px += o.principal_point_offset_px;
  s.true_camera.k1 += o.lens_k1;
  s.true_camera.k2 += o.lens_k2;
  const CameraModel& camera = s.true_camera;
  s.problem.camera = o.camera;
  s.problem.mask = o.mask;
  s.problem.image_size_px = Eigen::Vector2i(o.image_width_px, o.image_height_px);
  if (o.mask_pose_taught) s.problem.base_T_mask = o.base_T_mask;
  if (o.declare_flange_noise) {
    s.problem.flange_pose_sigma = FlangePoseSigma{o.flange_translation_noise_m, o.flange_rotation_noise_deg};
  }
  s.exact = s.problem;
  s.exact.camera = s.true_camera;

  const Eigen::Vector3d centre_mask((o.mask.cols - 1) * o.mask.pitch_m / 2, (o.mask.rows - 1) * o.mask.pitch_m / 2, 0);
  const Eigen::Vector3d centre = o.base_T_mask * centre_mask;
  const Eigen::Vector3d mask_z = o.base_T_mask.linear().col(2);
  const Eigen::Vector3d mask_x = o.base_T_mask.linear().col(0);
  const Eigen::Vector3d start_pos = centre - o.standoff_m * mask_z;
  const Eigen::Matrix3d spin = axis_rotation(Axis::kZ, o.camera_spin_deg * M_PI / 180.0);
  const Eigen::Matrix3d start_R = look_at(start_pos, centre, mask_x) * spin;

  int attempts = 0;
  for (int k = 0; k < o.num_views;) {
    if (++attempts > 1000 * o.num_views) throw std::runtime_error("synthetic scene: cannot place views seeing the mask");
    Pose base_T_camera;
    if (o.plan == SyntheticSceneOptions::Plan::kTranslations) {
      Eigen::Vector3d delta = Eigen::Vector3d::Zero();
      if (k > 0) delta = Eigen::Vector3d(uni(rng), uni(rng), uni(rng)) * o.translation_range_m;
      base_T_camera = make_pose(start_R, start_pos + delta);
    } else {
      const double tilt = (k == 0 ? 0.0 : (0.25 + 0.75 * unit(rng)) * o.max_tilt_deg) * M_PI / 180.0;
      const double azimuth = 2 * M_PI * unit(rng);
      const Eigen::Vector3d away = -mask_z;  // from the mask towards the camera side
      const Eigen::Vector3d e1 = mask_x, e2 = away.cross(mask_x);
      const Eigen::Vector3d dir = std::cos(tilt) * away + std::sin(tilt) * (std::cos(azimuth) * e1 + std::sin(azimuth) * e2);
      const double dist = o.standoff_m * (0.9 + 0.2 * unit(rng));
      const Eigen::Vector3d pos = centre + dist * dir;
      const Eigen::Vector3d aim = centre + 0.01 * Eigen::Vector3d(uni(rng), uni(rng), 0);
      const Eigen::Matrix3d R = look_at(pos, aim, mask_x) * spin * axis_rotation(Axis::kZ, 0.5 * uni(rng));
      base_T_camera = make_pose(R, pos);
    }
    const Pose camera_T_mask = base_T_camera.inverse() * o.base_T_mask;
    View exact_view, noisy_view;
    exact_view.base_T_flange = base_T_camera * o.flange_T_camera.inverse();
    int visible = 0;
    for (int r = 0; r < o.mask.rows; ++r) {
      for (int c = 0; c < o.mask.cols; ++c) {
        const Eigen::Vector3d pc = camera_T_mask * o.mask.point_m(r, c);
        if (pc.z() <= 0) continue;
        const Eigen::Vector2d px = camera.project(pc);
        if (px.x() < 0 || px.y() < 0 || px.x() > o.image_width_px - 1 || px.y() > o.image_height_px - 1) continue;
        exact_view.points.push_back({r, c, px});
        ++visible;
      }
    }
    if (visible < o.min_visible_fraction * o.mask.rows * o.mask.cols) continue;
    noisy_view = exact_view;
    for (auto& p : noisy_view.points) p.px += o.pixel_noise_px * Eigen::Vector2d(gauss(rng), gauss(rng));
    for (int i = 0; i < o.outliers_per_view && !noisy_view.points.empty(); ++i) {
      auto& p = noisy_view.points[static_cast<std::size_t>(unit(rng) * static_cast<double>(noisy_view.points.size())) %
                                  noisy_view.points.size()];
      const double mag = 5.0 + 15.0 * unit(rng), ang = 2 * M_PI * unit(rng);
      p.px += mag * Eigen::Vector2d(std::cos(ang), std::sin(ang));
    }
    Eigen::Matrix<double, 6, 1> pose_noise;
    pose_noise << o.flange_rotation_noise_deg * M_PI / 180.0 * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)),
        o.flange_translation_noise_m * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
    noisy_view.base_T_flange = perturb_left(exact_view.base_T_flange, pose_noise);
    s.true_base_T_flange.push_back(exact_view.base_T_flange);
    s.exact.views.push_back(std::move(exact_view));
    s.problem.views.push_back(std::move(noisy_view));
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
  const Eigen::Vector3d centre = o_.base_T_mask * Eigen::Vector3d((o_.mask.cols - 1) * o_.mask.pitch_m / 2,
                                                                  (o_.mask.rows - 1) * o_.mask.pitch_m / 2, 0);
  const Eigen::Vector3d start_pos = centre - o_.standoff_m * o_.base_T_mask.linear().col(2);
  const Eigen::Matrix3d R =
      look_at(start_pos, centre, o_.base_T_mask.linear().col(0)) * axis_rotation(Axis::kZ, o_.camera_spin_deg * M_PI / 180.0);
  return make_pose(R, start_pos) * o_.flange_T_camera.inverse();
}

CalibrationProblem SyntheticCell::empty_problem() const {
  CalibrationProblem p;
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
  const Pose camera_T_mask = (commanded * o_.flange_T_camera).inverse() * o_.base_T_mask;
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
