#include "handeye/core/next_view.hpp"

#include <Eigen/Cholesky>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>

#include "handeye/core/rotation.hpp"

namespace handeye::core {

namespace {

constexpr double kDeg = M_PI / 180.0;
/// Moves stop this far inside the distance range: the start is the pose as read (its flange pose
/// error included), and a move to the limit itself would keep it only within the reading's error.
constexpr double kLimitMargin_m = 1e-3;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

Eigen::Vector3d mask_centre(const PlanScene& scene) {
  const Eigen::Vector3d centre((scene.mask.cols - 1) * scene.mask.pitch_m / 2, (scene.mask.rows - 1) * scene.mask.pitch_m / 2, 0);
  if (scene.setup == Setup::kEyeToHand) return scene.start_base_T_flange * (scene.base_T_mask * centre);  // carried by the flange
  return scene.base_T_mask * centre;
}

/// Where the scene's estimate sees the mask from base_T_flange. The eye-in-hand expression is kept
/// as it was (the chooser's eye-in-hand choices stay bit for bit); eye_to_hand: setup.hpp.
Pose scene_camera_T_mask(const PlanScene& scene, const Pose& base_T_flange) {
  if (scene.setup == Setup::kEyeToHand) {
    return camera_T_mask_of(scene.setup, base_T_flange, scene.flange_T_camera, scene.base_T_mask);
  }
  return (base_T_flange * scene.flange_T_camera).inverse() * scene.base_T_mask;
}

/// The flange at the start moved rigidly by `motion` (a pose in the base frame: the mask it carries
/// moves with it), then translated by `shift` (base frame).
Pose moved_flange(const PlanScene& scene, const Pose& motion, const Eigen::Vector3d& shift) {
  Pose p = motion * scene.start_base_T_flange;
  p.translation() += shift;
  return p;
}

/// A rotation by angle_rad about `axis` (base frame, unit) through the point c.
Pose turn_about(const Eigen::Vector3d& axis, double angle_rad, const Eigen::Vector3d& c) {
  Pose turn = Pose::Identity();
  turn.linear() = Eigen::AngleAxisd(angle_rad, axis).toRotationMatrix();
  turn.translation() = c - turn.linear() * c;
  return turn;
}

/// 0 and +-k step for k = 1, 2, ... up to range_m (at least one step), each at most range_m less
/// margin_m.
std::vector<double> symmetric_steps(double step_m, double range_m, double margin_m) {
  std::vector<double> out = {0.0};
  range_m = std::max(step_m, range_m);
  for (int k = 1; step_m > 0 && k * step_m <= range_m * (1 + 1e-9); ++k) {
    const double d = std::min(k * step_m, range_m - margin_m);
    out.push_back(-d);
    out.push_back(d);
  }
  return out;
}

/// The lateral steps at the start orientation: 0 and +-k translation_m up to lateral_range_m.
std::vector<double> lateral_steps(const CandidateOptions& o) { return symmetric_steps(o.translation_m, o.lateral_range_m, 0.0); }

/// Eye-to-hand candidates: the same views relative to the fixed camera as eye-in-hand's, made by
/// moving the mask the flange carries. The start orientation with lateral steps along the camera's
/// x and y axes; the mask turned about the vertical line (base z) through its centre (yaw);
/// turned about its centre by the half and the full tilt about axes across the line of sight, in
/// `azimuths` azimuths (tilt); each of these also spun about the line of sight through the mask
/// centre (spin) and moved along the camera's viewing axis by the distance steps.
std::vector<Pose> mask_motion_candidates(const PlanScene& scene, const CandidateOptions& o, const std::vector<double>& spins,
                                         const std::vector<double>& dz) {
  const Eigen::Vector3d centre = mask_centre(scene);
  const Eigen::Matrix3d base_R_camera = scene.flange_T_camera.linear();
  const Eigen::Vector3d sight = (centre - scene.flange_T_camera.translation()).normalized();  // camera to mask
  const Eigen::Vector3d viewing = base_R_camera.col(2);
  std::vector<Pose> turns = {Pose::Identity()};
  if (o.allowed.yaw) {
    for (const double yaw : {o.yaw_deg, -o.yaw_deg, 0.5 * o.yaw_deg, -0.5 * o.yaw_deg}) {
      turns.push_back(turn_about(Eigen::Vector3d::UnitZ(), yaw * kDeg, centre));
    }
  }
  if (o.allowed.tilt) {
    const Eigen::Vector3d e1 = sight.unitOrthogonal(), e2 = sight.cross(e1);
    for (const double scale : {0.5, 1.0}) {
      for (int a = 0; a < o.azimuths; ++a) {
        const double az = 2 * M_PI * (a + (scale == 1.0 ? 0.0 : 0.5)) / o.azimuths;
        turns.push_back(turn_about(std::cos(az) * e1 + std::sin(az) * e2, o.tilt_deg * scale * kDeg, centre));
      }
    }
  }
  std::vector<Pose> out;
  for (std::size_t i = 0; i < turns.size(); ++i) {
    const std::vector<double> lateral = i == 0 ? lateral_steps(o) : std::vector<double>{0.0};
    for (const double dx : lateral) {
      for (const double dy : lateral) {
        for (const double d : dz) {
          const Eigen::Vector3d shift = base_R_camera * Eigen::Vector3d(dx, dy, 0) + viewing * d;
          for (const double spin : spins) {
            // The spin about the line of sight through the (turned) mask centre, then the shift.
            out.push_back(moved_flange(scene, turn_about(sight, spin, centre) * turns[i], shift));
          }
        }
      }
    }
  }
  return out;
}

/// base_T_camera spun about its own viewing axis by the angle (rad), and moved along it by dz.
Pose spun_and_moved(const Pose& base_T_camera, double spin_rad, double dz_m) {
  Pose p = base_T_camera;
  p.linear() = base_T_camera.linear() * axis_rotation(Axis::kZ, spin_rad);
  p.translation() += base_T_camera.linear().col(2) * dz_m;
  return p;
}

/// The start camera turned about the vertical line (base z) through the mask centre.
Pose turned_about_base_z(const Pose& base_T_camera, const Eigen::Vector3d& centre, double yaw_rad) {
  Pose turn = Pose::Identity();
  turn.linear() = axis_rotation(Axis::kZ, yaw_rad);
  turn.translation() = centre - turn.linear() * centre;
  return turn * base_T_camera;
}

/// The camera poses (before spins and distance changes): the start and orbits about the mask
/// centre at the start distance, looking at it, keeping the start's x axis as far as possible.
std::vector<Pose> viewpoints(const PlanScene& scene, const CandidateOptions& o) {
  const Pose start_camera = scene.start_base_T_flange * scene.flange_T_camera;
  std::vector<Pose> out = {start_camera};
  const Eigen::Vector3d centre = mask_centre(scene);
  if (o.allowed.yaw) {
    for (const double yaw : {o.yaw_deg, -o.yaw_deg, 0.5 * o.yaw_deg, -0.5 * o.yaw_deg}) {
      out.push_back(turned_about_base_z(start_camera, centre, yaw * kDeg));
    }
  }
  if (!o.allowed.tilt) return out;
  const Eigen::Vector3d c0 = start_camera.translation();
  const double dist = (centre - c0).norm();
  const Eigen::Vector3d back = (c0 - centre).normalized();
  const Eigen::Vector3d e1 = back.unitOrthogonal(), e2 = back.cross(e1);
  const Eigen::Vector3d x_hint = start_camera.linear().col(0);
  for (const double scale : {0.5, 1.0}) {
    const double tilt = o.tilt_deg * scale * kDeg;
    for (int a = 0; a < o.azimuths; ++a) {
      const double az = 2 * M_PI * (a + (scale == 1.0 ? 0.0 : 0.5)) / o.azimuths;
      const Eigen::Vector3d dir = std::cos(tilt) * back + std::sin(tilt) * (std::cos(az) * e1 + std::sin(az) * e2);
      const Eigen::Vector3d pos = centre + dist * dir;
      const Eigen::Vector3d z = (centre - pos).normalized();
      const Eigen::Vector3d x = (x_hint - x_hint.dot(z) * z).normalized();
      Eigen::Matrix3d R;
      R << x, z.cross(x), z;
      out.push_back(make_pose(R, pos));
    }
  }
  return out;
}

/// The relative reduction the best candidate brings, in stddev units for every criterion: of the
/// largest scaled stddev, of the root of the sum of squares, of the geometric mean stddev
/// (exp(log det / 12) for a 6 x 6 covariance).
double gain(const NextView& v, NextViewCriterion criterion) {
  if (criterion == NextViewCriterion::kLogDeterminant) return 1.0 - std::exp((v.score_predicted - v.score_now) / 12.0);
  if (criterion == NextViewCriterion::kSumOfSquares) return 1.0 - std::sqrt(v.score_predicted / v.score_now);
  return 1.0 - v.score_predicted / v.score_now;
}

/// Refuses a candidate that repeats a pose to avoid (or a view taken, unless repeats are allowed).
PoseCheck repeats(const Pose& p, const CalibrationProblem& problem, const NextViewOptions& o) {
  const auto close = [&](const Pose& q) {
    return translation_error_m(p, q) < o.min_separation_m && rotation_error_deg(p, q) < o.min_separation_deg;
  };
  for (std::size_t k = 0; !o.repeats_allowed && k < problem.views.size(); ++k) {
    if (close(problem.views[k].base_T_flange)) {
      return PoseCheck::refuse(PoseRefusal::kRepeatsView, "repeats view " + std::to_string(k + 1));
    }
  }
  for (const Pose& q : o.avoid) {
    if (close(q)) return PoseCheck::refuse(PoseRefusal::kRepeatsFailedPose, "repeats a pose whose view failed");
  }
  return {};
}

/// With the mask taught the linear start is the virtual target over the largest set of views at one
/// flange orientation (calibrate.cpp largest_orientation_group; ties go to the set of the earliest
/// view, the start's). A candidate away from the start orientation must leave the start's set the
/// largest with any one of its views left out (the final validation's leave-one-out solves): its
/// reason when its own orientation's views, with it, would be as many as the start's; empty when
/// not. (Repeats of one chosen pose at another orientation once made that set the largest, and the
/// virtual target over it, views all at one position, was refused: the eye_to_hand system test.)
PoseCheck crowds_the_start_orientation(const Pose& p, const CalibrationProblem& problem) {
  if (problem.views.empty()) return {};
  const double tol = CalibrationOptions{}.same_orientation_tolerance_deg;
  const Pose& start = problem.views.front().base_T_flange;
  if (rotation_error_deg(p, start) < tol) return {};
  int at_start = 0, at_p = 1;
  for (const View& v : problem.views) {
    at_start += rotation_error_deg(v.base_T_flange, start) < tol;
    at_p += rotation_error_deg(v.base_T_flange, p) < tol;
  }
  if (at_p < at_start) return {};
  return PoseCheck::refuse(PoseRefusal::kCrowdsStartOrientation,
                           "would make " + std::to_string(at_p) + " views at one orientation against " + std::to_string(at_start) +
                               " at the start's (the virtual target, the mask taught, would be made over them)");
}

}  // namespace

namespace {

/// With the mask taught the linear start is the paper's virtual target over the views at one
/// flange orientation (calibrate.cpp virtual_target): their translations must span two
/// directions. The final validation solves again without each view, so it must still hold with
/// any one of the views at the start orientation left out.
bool linear_start_survives_any_view_left_out(const CalibrationProblem& problem) {
  if (problem.views.empty()) return false;
  const Pose& start = problem.views.front().base_T_flange;
  std::vector<Eigen::Vector3d> t;
  for (const View& v : problem.views) {
    if (rotation_error_deg(v.base_T_flange, start) < CalibrationOptions{}.same_orientation_tolerance_deg) {
      t.push_back(v.base_T_flange.translation());
    }
  }
  for (std::size_t out = 0; out < t.size(); ++out) {
    std::vector<Eigen::Vector3d> rest;
    for (std::size_t k = 0; k < t.size(); ++k) {
      if (k != out) rest.push_back(t[k]);
    }
    if (rest.size() < 3) return false;
    Eigen::MatrixXd D(3, static_cast<Eigen::Index>(rest.size() - 1));
    for (std::size_t k = 1; k < rest.size(); ++k) D.col(static_cast<Eigen::Index>(k - 1)) = rest[k] - rest[0];
    const Eigen::VectorXd sv = Eigen::JacobiSVD<Eigen::MatrixXd>(D).singularValues();
    if (sv.size() < 2 || !(sv[1] >= 0.05 * sv[0])) return false;  // calibrate.cpp refuses below 0.02
  }
  return true;
}

/// Dot (r, c)'s edge, 8 points, in the camera frame.
std::array<Eigen::Vector3d, 8> dot_edge(const MaskSpec& m, const Pose& camera_T_mask, int r, int c, double radius) {
  std::array<Eigen::Vector3d, 8> e;
  for (int a = 0; a < 8; ++a) {
    e[static_cast<std::size_t>(a)] =
        camera_T_mask * (m.point_m(r, c) + radius * Eigen::Vector3d(std::cos(a * M_PI / 4), std::sin(a * M_PI / 4), 0));
  }
  return e;
}

/// The imaged area (px^2) of a dot's edge polygon; 0 when part of it is behind the camera.
double imaged_area(const PlanScene& scene, const std::array<Eigen::Vector3d, 8>& edge) {
  std::array<Eigen::Vector2d, 8> px;
  for (std::size_t a = 0; a < 8; ++a) {
    if (!(edge[a].z() > 0)) return 0.0;
    px[a] = scene.camera.project(edge[a]);
  }
  double twice = 0.0;
  for (std::size_t a = 0; a < 8; ++a) twice += px[a].x() * px[(a + 1) % 8].y() - px[(a + 1) % 8].x() * px[a].y();
  return 0.5 * std::abs(twice);
}

/// A modified circle grid's origin dot must image distinctly larger than every other dot: the
/// detector (vision labelling.cpp label_modified) needs it 1.6 x the median dot's area and every
/// other dot below the mean of the two; here with a safety factor of 1.25 on each, since blur and
/// the threshold change the areas it measures.
PoseCheck origin_dot_distinct(const PlanScene& scene, const Pose& camera_T_mask) {
  const MaskSpec& m = scene.mask;
  std::vector<double> areas;
  for (int r = 0; r < m.rows; ++r) {
    for (int col = 0; col < m.cols; ++col) {
      if (r == 0 && col == 0) continue;
      areas.push_back(imaged_area(scene, dot_edge(m, camera_T_mask, r, col, 0.5 * m.dot_diameter_m)));
    }
  }
  const double origin = imaged_area(scene, dot_edge(m, camera_T_mask, 0, 0, 0.5 * m.origin_dot_diameter_m));
  std::vector<double> sorted = areas;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
  const double median = sorted[sorted.size() / 2];
  const double largest = *std::max_element(areas.begin(), areas.end());
  constexpr double kSafety = 1.25;
  if (origin < kSafety * 1.6 * median || kSafety * largest > 0.5 * (origin + median)) {
    return PoseCheck::refuse(PoseRefusal::kOriginDotIndistinct,
                             "the origin dot would image at " + std::to_string(static_cast<int>(origin)) + " px^2 against " +
                                 std::to_string(static_cast<int>(largest)) + " px^2 for the largest other dot (median " +
                                 std::to_string(static_cast<int>(median)) +
                                 "): not distinctly larger, the detector could not tell the origin");
  }
  return {};
}

}  // namespace

PoseCheck check_dot_extent(const Pose& base_T_flange, const PlanScene& scene, double margin_px) {
  const MaskSpec& m = scene.mask;
  const Pose camera_T_mask = scene_camera_T_mask(scene, base_T_flange);
  const bool modified = m.type == MaskType::kModifiedCircleGrid && m.origin_dot_diameter_m > 0 && m.dot_diameter_m > 0;
  for (int r = 0; r < m.rows; ++r) {
    for (int col = 0; col < m.cols; ++col) {
      if (r != 0 && r != m.rows - 1 && col != 0 && col != m.cols - 1) continue;  // the border dots bound the image
      const bool origin = r == 0 && col == 0 && m.type == MaskType::kModifiedCircleGrid && m.origin_dot_diameter_m > 0;
      const double radius = 0.5 * (origin ? m.origin_dot_diameter_m : m.dot_diameter_m);
      for (const Eigen::Vector3d& q : dot_edge(m, camera_T_mask, r, col, radius)) {
        const Eigen::Vector2d px = q.z() > 0 ? scene.camera.project(q) : Eigen::Vector2d(-1e9, -1e9);
        if (px.x() < margin_px || px.y() < margin_px || px.x() > scene.image_width_px - 1 - margin_px ||
            px.y() > scene.image_height_px - 1 - margin_px) {
          return PoseCheck::refuse(PoseRefusal::kDotOutsideImage,
                                   std::string(origin ? "the origin dot" : "the dot") + " at mask point (" + std::to_string(r) +
                                       ", " + std::to_string(col) + ") would reach outside the image less a " +
                                       std::to_string(static_cast<int>(margin_px)) + " px margin");
        }
      }
    }
  }
  if (modified) return origin_dot_distinct(scene, camera_T_mask);
  return {};
}

AllowedMotions allowed_motions(RotationFreedom freedom) {
  switch (freedom) {
    case RotationFreedom::kFree: return {true, true, false};  // tilts and spins span it: the six-axis candidates as before
    case RotationFreedom::kNone: return {false, false, false};
    case RotationFreedom::kAboutBaseZ: return {false, false, true};
  }
  return {false, false, false};
}

std::vector<Pose> view_candidates(const PlanScene& scene, const CandidateOptions& o) {
  std::vector<double> spins = {0.0};
  if (o.allowed.spin) spins = {0.0, o.spin_deg * kDeg, -o.spin_deg * kDeg};
  const std::vector<double> dz = symmetric_steps(o.distance_m, o.distance_range_m, o.limit_margin_m);
  if (scene.setup == Setup::kEyeToHand) return mask_motion_candidates(scene, o, spins, dz);
  const Pose camera_T_flange = scene.flange_T_camera.inverse();
  std::vector<Pose> out;
  const std::vector<Pose> views = viewpoints(scene, o);
  for (std::size_t i = 0; i < views.size(); ++i) {
    // Lateral steps at the start orientation only: the orbits already move the camera sideways.
    const std::vector<double> lateral = i == 0 ? lateral_steps(o) : std::vector<double>{0.0};
    for (const double dx : lateral) {
      for (const double dy : lateral) {
        Pose base_T_camera = views[i];
        base_T_camera.translation() += views[i].linear() * Eigen::Vector3d(dx, dy, 0);
        for (const double d : dz) {
          for (const double spin : spins) out.push_back(spun_and_moved(base_T_camera, spin, d) * camera_T_flange);
        }
      }
    }
  }
  return out;
}

PredictedStddev stddev_of(const Matrix6d& covariance, const UncertaintyTarget& target) {
  PredictedStddev s;
  for (int i = 0; i < 3; ++i) {
    s.rotation_deg[i] = std::sqrt(std::max(0.0, covariance(i, i))) / kDeg;
    s.translation_m[i] = std::sqrt(std::max(0.0, covariance(i + 3, i + 3)));
  }
  s.criterion = std::max(s.rotation_deg.maxCoeff() / target.rotation_deg, s.translation_m.maxCoeff() / target.translation_m);
  return s;
}

double criterion_score(const Matrix6d& covariance, const UncertaintyTarget& target, NextViewCriterion criterion) {
  Eigen::Matrix<double, 6, 1> unit;
  unit << Eigen::Vector3d::Constant(target.rotation_deg * kDeg), Eigen::Vector3d::Constant(target.translation_m);
  const Matrix6d scaled = unit.cwiseInverse().asDiagonal() * covariance * unit.cwiseInverse().asDiagonal();
  switch (criterion) {
    case NextViewCriterion::kLargestRatio: return std::sqrt(scaled.diagonal().maxCoeff());
    case NextViewCriterion::kSumOfSquares: return scaled.trace();
    case NextViewCriterion::kLogDeterminant: {
      const Eigen::LLT<Matrix6d> llt(scaled);
      if (llt.info() != Eigen::Success) return INFINITY;
      return 2.0 * llt.matrixLLT().diagonal().array().log().sum();
    }
  }
  return INFINITY;
}

CovariancePredictor::CovariancePredictor(const CalibrationProblem& problem, const CalibrationResult& estimate) {
  if (!estimate.refined) {
    throw CalibrationError(CalibrationErrorKind::kInvalidInput, "the covariance prediction needs a refined estimate");
  }
  parameters_ = {estimate.flange_T_camera, estimate.base_T_mask, estimate.camera};
  options_.estimate_mask_pose = estimate.mask_pose_estimated;
  options_.intrinsics = estimate.model.chosen;
  // Held: not in the information (refine.hpp). The flange-mounted transform's translation:
  // flange_T_camera's (eye_in_hand), flange_T_mask's (eye_to_hand).
  const std::string flange_mount =
      problem.setup == Setup::kEyeToHand ? mask_mount_name(problem.setup) : camera_mount_name(problem.setup);
  for (const HeldParameter& h : estimate.held) {
    for (std::size_t i = 0; i < 3; ++i) {
      if (h.name == flange_mount + ".t" + "xyz"[i]) options_.hold_flange_translation[i] = true;
    }
  }
  const RefineResult& r = estimate.refinement;
  sigma_px_ = r.sigma_px;
  // The flange pose error enters as the solve weighted it: not at all with the pixel-only weighting.
  if (estimate.weighting.chosen == PoseWeighting::kNoiseModel) flange_ = r.variances.flange;
  CalibrationProblem used = problem;
  used.views.clear();
  for (const int k : estimate.views_used_index) used.views.push_back(problem.views[static_cast<std::size_t>(k)]);
  blocks_ = view_information(used, parameters_, options_, sigma_px_, flange_);
  const int p = static_cast<int>(blocks_.empty() ? 0 : blocks_.front().rows());
  H_ = Eigen::MatrixXd::Zero(p, p);
  for (const auto& b : blocks_) H_ += b;
  free_ = ReprojectionModel(used, options_).free_parameters();
  if (p < 6 || Eigen::LLT<Eigen::MatrixXd>(Eigen::MatrixXd(H_(free_, free_))).info() != Eigen::Success) {
    throw CalibrationError(CalibrationErrorKind::kNotDetermined, "the views so far do not determine the unknowns");
  }
  candidate_ = used;
  candidate_.views.assign(1, View{});
  for (int row = 0; row < problem.mask.rows; ++row) {
    for (int col = 0; col < problem.mask.cols; ++col) candidate_.views[0].points.push_back({row, col, Eigen::Vector2d::Zero()});
  }
}

Matrix6d CovariancePredictor::corner_of(const Eigen::MatrixXd& H) const {
  const Eigen::LLT<Eigen::MatrixXd> llt(Eigen::MatrixXd(H(free_, free_)));
  if (llt.info() != Eigen::Success) return Matrix6d::Constant(INFINITY);
  const auto n = static_cast<Eigen::Index>(free_.size());
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(H.rows(), H.cols());  // held components: 0
  const Eigen::MatrixXd inverse = llt.solve(Eigen::MatrixXd::Identity(n, n));
  cov(free_, free_) = inverse;
  return cov.topLeftCorner<6, 6>();
}

Matrix6d CovariancePredictor::now() const { return corner_of(H_); }

Matrix6d CovariancePredictor::with_view(const Pose& base_T_flange) const { return corner_of(H_ + candidate_block(base_T_flange)); }

CovariancePredictor::Scatter CovariancePredictor::expected_scatter() const { return scatter_of(H_, nullptr); }

CovariancePredictor::Scatter CovariancePredictor::expected_scatter(const Pose& base_T_flange) const {
  const Eigen::MatrixXd b = candidate_block(base_T_flange);
  return scatter_of(H_ + b, &b);
}

CovariancePredictor::Scatter CovariancePredictor::scatter_of(const Eigen::MatrixXd& H, const Eigen::MatrixXd* extra) const {
  Scatter out;
  const auto n = static_cast<double>(blocks_.size() + (extra ? 1 : 0));
  if (n < 3) return out;
  const Eigen::MatrixXd Hf = H(free_, free_);
  const Eigen::LLT<Eigen::MatrixXd> llt(Hf);
  if (llt.info() != Eigen::Success) return out;
  const auto m = static_cast<Eigen::Index>(free_.size());
  const Eigen::MatrixXd C = llt.solve(Eigen::MatrixXd::Identity(m, m));
  Eigen::VectorXd jack = Eigen::VectorXd::Zero(m);
  const auto add = [&](const Eigen::MatrixXd& block) {
    const Eigen::LLT<Eigen::MatrixXd> drop(Eigen::MatrixXd(Hf - block(free_, free_)));
    if (drop.info() != Eigen::Success) {  // the view alone determines a direction: unbounded scatter
      jack.setConstant(INFINITY);
      return;
    }
    jack += (drop.solve(Eigen::MatrixXd::Identity(m, m)) - C).diagonal();
  };
  for (const auto& b : blocks_) add(b);
  if (extra) add(*extra);
  double ratio = 0.0;
  int axes = 0;
  for (Eigen::Index i = 0; i < m; ++i) {
    if (free_[static_cast<std::size_t>(i)] >= 6 || !(C(i, i) > 0)) continue;  // flange_T_camera's axes only
    ratio += (n - 1) / n * jack[i] / C(i, i);
    ++axes;
  }
  out.ratio = axes ? ratio / axes : 1.0;
  if (out.ratio > 1.0 + 2.0 * std::sqrt(2.0 / (n - 1.0))) out.scale = out.ratio;  // refine.cpp finish()
  return out;
}

Eigen::MatrixXd CovariancePredictor::candidate_block(const Pose& base_T_flange) const {
  CalibrationProblem c = candidate_;
  View& v = c.views[0];
  v.base_T_flange = base_T_flange;
  const Pose camera_T_mask = c.setup == Setup::kEyeToHand
                                 ? camera_T_mask_of(c.setup, base_T_flange, parameters_.flange_T_camera, parameters_.base_T_mask)
                                 : Pose((base_T_flange * parameters_.flange_T_camera).inverse() * parameters_.base_T_mask);
  // The predicted observations: exactly where the estimate images the mask (residuals zero; only
  // the derivatives matter for the information).
  for (PointObservation& o : v.points) o.px = parameters_.camera.project(camera_T_mask * c.mask.point_m(o.row, o.col));
  return view_information(c, parameters_, options_, sigma_px_, flange_).front();
}

std::string to_string(NextViewStatus status) {
  switch (status) {
    case NextViewStatus::kChosen: return "chosen";
    case NextViewStatus::kTargetMet: return "target_met";
    case NextViewStatus::kNoCandidate: return "no_candidate";
    case NextViewStatus::kNoGain: return "no_gain";
  }
  return "unknown";
}

NextView choose_next_view(const CalibrationProblem& problem, const CalibrationResult& estimate, const PlanScene& scene,
                          const PlanLimits& limits, const NextViewOptions& options) {
  NextView out;
  PlanScene live = scene;
  live.flange_T_camera = estimate.flange_T_camera;
  live.base_T_mask = estimate.base_T_mask;
  live.camera = estimate.camera;
  out.now.rotation_deg = estimate.stddev.rotation_deg;
  out.now.translation_m = estimate.stddev.translation_m;
  out.now.criterion = std::max(out.now.rotation_deg.maxCoeff() / options.target.rotation_deg,
                               out.now.translation_m.maxCoeff() / options.target.translation_m);
  if (out.now.criterion <= 1.0) {
    out.status = NextViewStatus::kTargetMet;
    return out;
  }
  const CovariancePredictor predictor(problem, estimate);
  const Matrix6d cov_now = predictor.now();
  out.now_noise_model = stddev_of(cov_now, options.target);
  // The foreseen scale ranks only where it is a smooth guide: not while single views still carry
  // whole directions alone (the taught mask's seed translations: ratios of 1e3-1e5), where the
  // ranking would chase the threshold rather than the stddevs.
  const CovariancePredictor::Scatter scatter_now = predictor.expected_scatter();
  const bool foresee = options.foresee_scatter && scatter_now.ratio < options.max_foreseen_ratio;
  out.scale_now = foresee ? scatter_now.scale : 1.0;
  out.score_now = criterion_score(out.scale_now * cov_now, options.target, options.criterion);
  bool any = false;
  CandidateOptions candidates = options.candidates;
  if (candidates.distance_range_m <= 0) {
    candidates.distance_range_m = limits.max_distance_from_start_m;
    candidates.limit_margin_m = kLimitMargin_m;
  }
  const AllowedMotions arm = allowed_motions(limits.rotation);
  candidates.allowed.tilt = candidates.allowed.tilt && arm.tilt;
  candidates.allowed.spin = candidates.allowed.spin && arm.spin;
  candidates.allowed.yaw = candidates.allowed.yaw && arm.yaw;
  const Pose& start = scene.start_base_T_flange;
  for (const Pose& p : view_candidates(live, candidates)) {
    if (options.start_orientation_only && rotation_error_deg(p, start) > 1e-6) continue;
    ++out.candidates;
    PoseCheck c = check_view_pose(p, live, limits, options.margin_px);
    if (c.ok()) c = check_dot_extent(p, live, options.margin_px);
    if (c.ok()) c = repeats(p, problem, options);
    if (c.ok() && !estimate.mask_pose_estimated) c = crowds_the_start_orientation(p, problem);
    if (!c.ok()) {
      if (out.rejected++ == 0) out.first_rejection = c;
      continue;
    }
    const double scale = foresee ? predictor.expected_scatter(p).scale : 1.0;
    const Matrix6d cov = scale * predictor.with_view(p);
    const double score = criterion_score(cov, options.target, options.criterion);
    if (!any || score < out.score_predicted) {
      any = true;
      out.score_predicted = score;
      out.predicted = stddev_of(cov, options.target);
      out.scale_predicted = scale;
      out.base_T_flange = p;
    }
  }
  if (!any) {
    out.status = NextViewStatus::kNoCandidate;
  } else if (!(gain(out, options.criterion) >= options.min_relative_gain)) {
    out.status = NextViewStatus::kNoGain;
  } else {
    out.status = NextViewStatus::kChosen;
  }
  if (out.status != NextViewStatus::kChosen) out.base_T_flange = Pose::Identity();
  return out;
}

namespace {

/// The direction (base frame) a flange translation brings the camera and the mask closer along
/// the viewing axis at the start: the camera's viewing axis (eye_in_hand: the camera moves), its
/// opposite (eye_to_hand: the mask moves towards the fixed camera).
Eigen::Vector3d closer_along_viewing_axis(const PlanScene& scene) {
  if (scene.setup == Setup::kEyeToHand) return -scene.flange_T_camera.linear().col(2);
  return (scene.start_base_T_flange.linear() * scene.flange_T_camera.linear()).col(2);
}

/// A seed at the start orientation moved along the viewing axis by the largest distance change
/// that passes every check, closer or farther first (AdaptiveOptions::seed_distance); the seed itself
/// when none does.
Pose seed_at_distance(const Pose& seed, const PlanScene& scene, const PlanLimits& limits, const AdaptiveOptions& o) {
  const double step = o.next.candidates.distance_m;
  const double range = o.next.candidates.distance_range_m > 0 ? o.next.candidates.distance_range_m : limits.max_distance_from_start_m;
  if (!(step > 0) || rotation_error_deg(seed, scene.start_base_T_flange) > 1e-6) return seed;
  const Eigen::Vector3d closer = closer_along_viewing_axis(scene);
  const int steps = static_cast<int>(std::floor(range / step * (1 + 1e-9)));
  const double first = o.seed_distance == AdaptiveOptions::SeedDistance::kFartherFirst ? -1.0 : 1.0;
  for (const double sign : {first, -first}) {
    for (int k = steps; k >= 1; --k) {
      Pose p = seed;
      // At most the limit less kLimitMargin_m.
      p.translation() += sign * std::min(k * step, range - kLimitMargin_m) * closer;
      if (check_view_pose(p, scene, limits, o.next.margin_px).ok() && check_dot_extent(p, scene, o.next.margin_px).ok()) {
        return p;
      }
    }
  }
  return seed;
}

}  // namespace

AdaptiveStep adaptive_step(const Plan& fixed, int views_taken, const CalibrationProblem& problem,
                           const CalibrationResult* estimate, const PlanScene& scene, const PlanLimits& limits,
                           const AdaptiveOptions& options) {
  AdaptiveStep step;
  if (views_taken >= options.views) {
    step.budget_used = true;
    return step;
  }
  const auto k = static_cast<std::size_t>(views_taken);
  const bool seeding = views_taken < options.seed_views;
  if (!seeding && estimate != nullptr && estimate->refined) {
    try {
      NextViewOptions next = options.next;
      if (static_cast<int>(problem.views.size()) < options.min_views) {  // good views: a failed one does not count
        // Too few views to end: targets scaled alike (the ranking is unchanged), no gain too small.
        next.target.rotation_deg *= 1e-9;
        next.target.translation_m *= 1e-9;
        next.min_relative_gain = -INFINITY;
      }
      // Taught mask: views at the start orientation until the linear start survives any one view
      // left out (the final validation's leave-one-out solves need it).
      next.start_orientation_only = !estimate->mask_pose_estimated && !linear_start_survives_any_view_left_out(problem);
      if (!options.stop_at_target) {  // no target configured: the units rank, they do not end the plan
        next.target.rotation_deg *= 1e-9;
        next.target.translation_m *= 1e-9;
      }
      step.choice = choose_next_view(problem, *estimate, scene, limits, next);
      if (step.choice.status == NextViewStatus::kChosen) {
        step.kind = AdaptiveStep::Kind::kChosen;
        step.base_T_flange = step.choice.base_T_flange;
      }
      return step;
    } catch (const CalibrationError&) {  // not determined yet: continue the fixed plan
    }
  }
  if (k >= fixed.base_T_flange.size()) return step;  // the fixed plan is used up
  step.kind = seeding ? AdaptiveStep::Kind::kSeed : AdaptiveStep::Kind::kFallback;
  step.base_T_flange = fixed.base_T_flange[k];
  if (seeding && k > 0 && options.seed_distance != AdaptiveOptions::SeedDistance::kPlan && problem.base_T_mask.has_value()) {
    if (options.seed_distance != AdaptiveOptions::SeedDistance::kStartCloser) {
      step.base_T_flange = seed_at_distance(step.base_T_flange, scene, limits, options);
    } else if (k > 1) {  // the start, then the plan's second step, ..., each moved closer
      step.base_T_flange = seed_at_distance(fixed.base_T_flange[k == 2 ? 0 : k - 1], scene, limits, options);
    }
  }
  return step;
}

}  // namespace handeye::core
