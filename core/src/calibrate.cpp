#include "handeye/core/calibrate.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "handeye/core/linear.hpp"
#include "handeye/core/rotation.hpp"

namespace handeye::core {
namespace {

constexpr double kDeg = M_PI / 180.0;

// A set of image points known to lie on one world line of direction `dir`.
struct LineGroup {
  Eigen::Vector3d dir;
  std::vector<Eigen::Vector2d> pts;  // centred pixels
};

// Lines of one view in the mask frame: rows (+x), columns (+y), both diagonals.
std::vector<LineGroup> view_lines(const View& view, const CameraModel& camera) {
  std::map<int, std::vector<Eigen::Vector2d>> rows, cols, diag, anti;
  for (const auto& p : view.points) {
    const Eigen::Vector2d c = camera.centred(p.px);
    rows[p.row].push_back(c);
    cols[p.col].push_back(c);
    diag[p.row - p.col].push_back(c);
    anti[p.row + p.col].push_back(c);
  }
  std::vector<LineGroup> out;
  auto take = [&](const std::map<int, std::vector<Eigen::Vector2d>>& m, const Eigen::Vector3d& dir,
                  std::size_t min_points) {
    for (const auto& [key, pts] : m) {
      (void)key;
      if (pts.size() >= min_points) out.push_back({dir, pts});
    }
  };
  take(rows, {1, 0, 0}, 2);
  take(cols, {0, 1, 0}, 2);
  take(diag, {1, 1, 0}, 3);   // +1 row, +1 col
  take(anti, {1, -1, 0}, 3);  // -1 row, +1 col
  return out;
}

}  // namespace

double line_equation_variance(const Eigen::Matrix3d& M, const Eigen::Vector3d& world_dir,
                              const std::vector<Eigen::Vector2d>& pts) {
  // e = v . L with v = M^T r and L = (cos t, sin t, -d) the total-least-squares line. A normal
  // displacement delta_i of point i turns the line by -t_i delta_i / S about the centroid c and
  // shifts it by delta_i / N (t_i: along-line coordinate from c, S = sum t_i^2).
  const Eigen::Vector3d L = fit_image_line(pts);
  const Eigen::Vector2d n = L.head<2>();
  const Eigen::Vector2d along(-n.y(), n.x());
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const auto& p : pts) c += p;
  c /= static_cast<double>(pts.size());
  double S = 0.0;
  for (const auto& p : pts) S += std::pow(along.dot(p - c), 2);
  const Eigen::Vector3d v = M.transpose() * world_dir.normalized();
  const double a = v.head<2>().dot(along);  // de/dtheta
  const double N = static_cast<double>(pts.size());
  double var = 0.0;
  for (const auto& p : pts) {
    const double t = along.dot(p - c);
    const double de = -a * t / S - v.z() * (1.0 / N - along.dot(c) * t / S);
    var += de * de;
  }
  return var;
}

namespace {

// Weight of a line equation: 1 / its variance under unit pixel noise at the current estimate
// (a Sampson-style weighting of the algebraic residual).
double line_weight(const Eigen::Matrix3d& M, const LineGroup& g) {
  const double scale = M.norm();
  return 1.0 / std::max(line_equation_variance(M, g.dir, g.pts), 1e-24 * scale * scale);
}

// Solves a line system twice: unit weights, then weights from the first estimate.
LineSystem::Estimate solve_lines(LineSystem::Form form, const std::vector<LineGroup>& groups,
                                 std::optional<double> focal_prior, bool fix_focal = false) {
  std::vector<Eigen::Vector3d> fitted;
  fitted.reserve(groups.size());
  for (const auto& g : groups) fitted.push_back(fit_image_line(g.pts));
  LineSystem first(form);
  for (std::size_t i = 0; i < groups.size(); ++i) first.add(groups[i].dir, fitted[i]);
  const LineSystem::Estimate e1 = first.estimate(focal_prior, fix_focal);
  if (!e1.solution.well_posed) return e1;
  LineSystem second(form);
  for (std::size_t i = 0; i < groups.size(); ++i) {
    second.add(groups[i].dir, fitted[i], line_weight(e1.M, groups[i]));
  }
  LineSystem::Estimate e2 = second.estimate(focal_prior, fix_focal);
  return e2.well_posed ? e2 : e1;
}

struct WorldPoint {
  Eigen::Vector3d world;
  Eigen::Vector2d px;  // centred
};

// Eq. 14 twice: unit weights, then 1 / depth^2.
TranslationSystem::Estimate solve_translation(const Eigen::Matrix3d& world_R_camera, double f,
                                              const std::vector<WorldPoint>& pts) {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  for (const auto& p : pts) origin += p.world;
  origin /= static_cast<double>(std::max<std::size_t>(1, pts.size()));
  TranslationSystem first(world_R_camera, f, origin);
  for (const auto& p : pts) first.add(p.world, p.px);
  const auto e1 = first.estimate();
  if (!e1.well_posed || !(e1.min_depth_m > 0)) return e1;
  TranslationSystem second(world_R_camera, f, origin);
  for (const auto& p : pts) {
    const double depth = (world_R_camera.transpose() * (p.world - e1.world_t_camera)).z();
    second.add(p.world, p.px, 1.0 / std::max(depth * depth, 1e-12));
  }
  const auto e2 = second.estimate();
  return e2.well_posed ? e2 : e1;
}

std::string view_name(int k) { return "view " + std::to_string(k); }

// Checks one view's points: throws CalibrationError (kInvalidInput, kTooFewPoints,
// kCollinearPoints) saying why it is not usable.
void check_view(const View& v, const MaskSpec& mask, int min_points) {
  auto refuse = [](CalibrationErrorKind kind, const std::string& why) { throw CalibrationError(kind, why); };
  std::set<std::pair<int, int>> seen;
  for (std::size_t i = 0; i < v.points.size(); ++i) {
    const auto& p = v.points[i];
    if (p.row < 0 || p.row >= mask.rows || p.col < 0 || p.col >= mask.cols) {
      refuse(CalibrationErrorKind::kInvalidInput, "point " + std::to_string(i) + " has label (" + std::to_string(p.row) + ", " +
                                                      std::to_string(p.col) + ") outside the " + std::to_string(mask.rows) + " x " +
                                                      std::to_string(mask.cols) + " mask");
    }
    if (!p.px.allFinite()) refuse(CalibrationErrorKind::kInvalidInput, "point " + std::to_string(i) + " has a non-finite pixel position");
    if (!seen.insert({p.row, p.col}).second) {
      refuse(CalibrationErrorKind::kInvalidInput, "label (" + std::to_string(p.row) + ", " + std::to_string(p.col) + ") appears twice");
    }
  }
  if (static_cast<int>(v.points.size()) < min_points) {
    refuse(CalibrationErrorKind::kTooFewPoints, "too few points: " + std::to_string(v.points.size()) + ", need at least " + std::to_string(min_points));
  }
  // Collinear labels: the mask coordinates' scatter has rank 1.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : v.points) mean += Eigen::Vector2d(p.col, p.row);
  mean /= static_cast<double>(v.points.size());
  Eigen::Matrix2d S = Eigen::Matrix2d::Zero();
  for (const auto& p : v.points) {
    const Eigen::Vector2d d = Eigen::Vector2d(p.col, p.row) - mean;
    S += d * d.transpose();
  }
  if (Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(S).eigenvalues()[0] < 1e-9) {
    refuse(CalibrationErrorKind::kCollinearPoints, "points are collinear (they all lie on one line of the mask)");
  }
  // Collinear pixels (the mask seen edge-on) make every image line the same.
  Eigen::Vector2d pm = Eigen::Vector2d::Zero();
  for (const auto& p : v.points) pm += p.px;
  pm /= static_cast<double>(v.points.size());
  Eigen::Matrix2d Sp = Eigen::Matrix2d::Zero();
  for (const auto& p : v.points) Sp += (p.px - pm) * (p.px - pm).transpose();
  const Eigen::Vector2d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(Sp).eigenvalues();
  if (ev[0] < 1e-6 * ev[1] || ev[0] < 1e-6) {
    refuse(CalibrationErrorKind::kCollinearPoints, "image points are collinear (mask seen edge-on)");
  }
}

void check_problem(const CalibrationProblem& p) {
  auto bad = [](const std::string& what) { throw CalibrationError(CalibrationErrorKind::kInvalidInput, what); };
  if (p.mask.rows < 2 || p.mask.cols < 2) bad("mask: rows and cols must be at least 2");
  if (!(p.mask.pitch_m > 0) || !std::isfinite(p.mask.pitch_m)) bad("mask: pitch_m must be positive");
  if (!(p.camera.focal_length_px > 0) || !std::isfinite(p.camera.focal_length_px)) {
    bad("camera: focal_length_px must be positive (it is the initial guess)");
  }
  if (!p.camera.principal_point_px.allFinite()) bad("camera: principal_point_px must be finite");
  if (p.views.empty()) throw CalibrationError(CalibrationErrorKind::kTooFewPoints, "no views given");
  for (std::size_t k = 0; k < p.views.size(); ++k) {
    if (!p.views[k].base_T_flange.matrix().allFinite()) bad(view_name(static_cast<int>(k)) + ": base_T_flange is not finite");
  }
}

Pose average_poses(const std::vector<Pose>& poses) {
  Eigen::Matrix3d Rsum = Eigen::Matrix3d::Zero();
  Eigen::Vector3d tsum = Eigen::Vector3d::Zero();
  for (const auto& p : poses) {
    Rsum += p.linear();
    tsum += p.translation();
  }
  return make_pose(nearest_rotation(Rsum), tsum / static_cast<double>(poses.size()));
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// Largest set of views sharing one flange orientation.
std::vector<int> largest_orientation_group(const CalibrationProblem& p, const std::vector<int>& usable,
                                           double tol_rad) {
  std::vector<int> best;
  for (int a : usable) {
    std::vector<int> g;
    for (int b : usable) {
      if (rotation_angle_between(p.views[a].base_T_flange.linear(), p.views[b].base_T_flange.linear()) < tol_rad) {
        g.push_back(b);
      }
    }
    if (g.size() > best.size()) best = g;
  }
  return best;
}

// The virtual 3-D target's degeneracy: the translations d (relative to the reference view, in the
// base frame) must span two directions, not both in the mask plane (normal: the mask's z axis).
void check_virtual_target_translations(const std::vector<Eigen::Vector3d>& d, const Eigen::Vector3d& normal) {
  Eigen::MatrixXd D(3, static_cast<int>(d.size()));
  for (std::size_t i = 0; i < d.size(); ++i) D.col(static_cast<int>(i)) = d[i];
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(D, Eigen::ComputeThinU);
  const Eigen::VectorXd sv = svd.singularValues();
  if (sv[0] < 1e-4) {
    throw CalibrationError(CalibrationErrorKind::kParallelTranslations,
                           "the views do not translate (all flange positions within 0.1 mm): the virtual 3-D "
                           "target needs translations in at least two directions");
  }
  if (sv.size() < 2 || sv[1] < 0.02 * sv[0]) {
    throw CalibrationError(CalibrationErrorKind::kParallelTranslations,
                           "all translations are parallel: the virtual 3-D target needs translations in at "
                           "least two directions, one of them with a component along the viewing direction");
  }
  double out_of_plane = 0.0;
  for (const auto& di : d) out_of_plane = std::max(out_of_plane, std::abs(normal.dot(di)));
  if (out_of_plane < 0.02 * sv[0]) {
    throw CalibrationError(CalibrationErrorKind::kPlanarTranslations,
                           "every translation lies in the mask plane: the line system is then planar; "
                           "add translations towards or away from the mask");
  }
}

// The paper's virtual 3-D target over views that share one flange orientation (mask taught).
LinearEstimate virtual_target(const CalibrationProblem& p, const std::vector<int>& group) {
  const Pose& base_T_mask = *p.base_T_mask;
  const Pose& ref = p.views[group.front()].base_T_flange;
  // Translations of the camera relative to the reference view, in the base frame.
  std::vector<Eigen::Vector3d> d;
  for (int k : group) d.push_back(p.views[k].base_T_flange.translation() - ref.translation());
  check_virtual_target_translations(d, base_T_mask.linear().col(2));

  std::vector<LineGroup> lines;
  std::vector<WorldPoint> points;
  for (std::size_t gi = 0; gi < group.size(); ++gi) {
    const View& v = p.views[group[gi]];
    for (LineGroup g : view_lines(v, p.camera)) {
      g.dir = base_T_mask.linear() * g.dir;
      lines.push_back(std::move(g));
    }
    for (const auto& o : v.points) {
      points.push_back({base_T_mask * p.mask.point_m(o.row, o.col) - d[gi], p.camera.centred(o.px)});
    }
  }
  // Lines through the same dot in two views: direction d_a - d_b.
  for (std::size_t a = 0; a < group.size(); ++a) {
    std::map<std::pair<int, int>, Eigen::Vector2d> pa;
    for (const auto& o : p.views[group[a]].points) pa[{o.row, o.col}] = p.camera.centred(o.px);
    for (std::size_t b = a + 1; b < group.size(); ++b) {
      const Eigen::Vector3d dir = d[a] - d[b];
      if (dir.norm() < 1e-4) continue;
      for (const auto& o : p.views[group[b]].points) {
        const auto it = pa.find({o.row, o.col});
        if (it == pa.end()) continue;
        const Eigen::Vector2d pb = p.camera.centred(o.px);
        if ((pb - it->second).norm() < 2.0) continue;  // too short to define a line
        lines.push_back({dir, {it->second, pb}});
      }
    }
  }
  const LineSystem::Estimate e = solve_lines(LineSystem::Form::kFull, lines, std::nullopt);
  if (!e.well_posed) {
    throw CalibrationError(CalibrationErrorKind::kParallelTranslations,
                           "the virtual 3-D target's line system is rank deficient: the translations do "
                           "not give line directions out of the mask plane in two independent directions");
  }
  const auto t = solve_translation(e.world_R_camera, e.focal_length_px, points);
  if (!t.well_posed) {
    throw CalibrationError(CalibrationErrorKind::kTooFewPoints, "translation system (eq. 14) is rank deficient");
  }
  if (!(t.min_depth_m > 0)) {
    throw CalibrationError(CalibrationErrorKind::kMaskBehindCamera,
                           "the linear solution puts mask points behind the camera (depth " +
                               std::to_string(t.min_depth_m) + " m): check " + mask_mount_name(p.setup) + " and the point labels");
  }
  LinearEstimate out;
  out.flange_T_camera = ref.inverse() * make_pose(e.world_R_camera, t.world_t_camera);
  out.base_T_mask = base_T_mask;
  out.focal_length_px = e.focal_length_px;
  out.method = "virtual_target";
  return out;
}

// What the views cannot determine of the flange-mounted transform's translation (flange_T_camera;
// flange_T_mask in eye_to_hand) with the mask pose unknown, from their relative rotations
// (calibrate.hpp): the flange axes and why; none when they rotate about two axes.
struct Unobservable {
  CalibrationErrorKind kind = CalibrationErrorKind::kNoRotation;
  std::vector<int> axes;  // flange x, y, z
  std::string why;
};

// The transform carried by the flange: the camera (eye_in_hand) or the mask (eye_to_hand). Its
// translation is what CalibrationOptions::given_flange_translation_m gives.
std::string flange_mount_name(Setup setup) {
  return setup == Setup::kEyeToHand ? mask_mount_name(setup) : camera_mount_name(setup);
}
std::string translation_name(Setup setup, std::size_t axis) {
  return flange_mount_name(setup) + (axis == 0 ? ".tx" : axis == 1 ? ".ty" : ".tz");
}

// The robot's base_R_flange of view k of a problem in the linear stage's eye-in-hand form.
Eigen::Matrix3d flange_rotation(const CalibrationProblem& p, int k) {
  const Eigen::Matrix3d A = p.views[static_cast<std::size_t>(k)].base_T_flange.linear();
  return p.setup == Setup::kEyeToHand ? Eigen::Matrix3d(A.transpose()) : A;
}

// The problem in the eye-in-hand form of its calibration equation (setup.hpp eye_in_hand_form):
// what the linear stage solves. Its setup stays, for the names.
CalibrationProblem linear_form(const CalibrationProblem& problem) {
  if (problem.setup != Setup::kEyeToHand) return problem;
  CalibrationProblem p = problem;
  for (View& v : p.views) v.base_T_flange = eye_in_hand_form(problem.setup, v.base_T_flange);
  return p;
}

std::string fmt_fixed(double v, int precision) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

Unobservable unobservable_translation(const CalibrationProblem& p, const std::vector<int>& usable) {
  std::vector<Eigen::Vector3d> axes, flange_axes;  // unit rotation axes: base frame, first view's flange frame
  double max_angle = 0.0;
  for (std::size_t a = 0; a < usable.size(); ++a) {
    for (std::size_t b = a + 1; b < usable.size(); ++b) {
      const Eigen::Matrix3d Ra = flange_rotation(p, usable[a]);
      const Eigen::Matrix3d Rb = flange_rotation(p, usable[b]);
      const Eigen::Vector3d w = matrix_to_rotation_vector(Ra.transpose() * Rb);
      max_angle = std::max(max_angle, w.norm());
      if (w.norm() > 2.0 * kDeg) {
        axes.push_back(Ra * w.normalized());
        flange_axes.push_back(w.normalized());
      }
    }
  }
  Unobservable u;
  const bool to_hand = p.setup == Setup::kEyeToHand;
  const std::string trade = to_hand ? "the mask's position on the flange trades one for one with the camera's in the cell"
                                    : "its position trades one for one with the mask's";
  if (max_angle < 2.0 * kDeg) {
    u.axes = {0, 1, 2};
    u.why = "the flange does not rotate between views (largest rotation " + fmt_fixed(max_angle / kDeg, 3) +
            " deg): translations fix the camera's rotation, but " + trade;
    return u;
  }
  for (std::size_t i = 0; i < axes.size(); ++i) {
    for (std::size_t j = i + 1; j < axes.size(); ++j) {
      if (axes[i].cross(axes[j]).norm() > std::sin(5.0 * kDeg)) return {};
    }
  }
  // One axis u (base): R_k^T u is the same flange direction in every view; a move along it is not seen.
  const Eigen::Vector3d d = flange_rotation(p, usable.front()).transpose() * axes.front();
  int nearest = 0;
  d.cwiseAbs().maxCoeff(&nearest);
  u.kind = CalibrationErrorKind::kSingleRotationAxis;
  u.axes = {nearest};
  u.why = "every rotation between views is about one axis (flange direction (" + fmt_fixed(d.x(), 2) + ", " +
          fmt_fixed(d.y(), 2) + ", " + fmt_fixed(d.z(), 2) + ")): " +
          (to_hand ? std::string("the mask's position on the flange along it trades one for one with the camera's along the axis")
                   : std::string("the camera's position along it trades one for one with the mask's"));
  return u;
}

// The components to hold (given values), or the refusal naming those not given.
std::array<std::optional<double>, 3> held_translation(const CalibrationProblem& p, const std::vector<int>& usable,
                                                      const CalibrationOptions& options, CalibrationResult& result) {
  std::array<std::optional<double>, 3> held;
  const Unobservable u = unobservable_translation(p, usable);
  std::vector<std::string> missing;
  for (const int i : u.axes) {
    const auto& given = options.given_flange_translation_m[static_cast<std::size_t>(i)];
    if (given) {
      held[static_cast<std::size_t>(i)] = given;
      result.held.push_back({translation_name(p.setup, static_cast<std::size_t>(i)), *given, "given", u.why});
    } else {
      missing.emplace_back(translation_name(p.setup, static_cast<std::size_t>(i)));
    }
  }
  if (missing.empty()) return held;
  std::string names;
  for (const std::string& m : missing) names += (names.empty() ? "" : ", ") + m;
  const std::string mask = mask_mount_name(p.setup);
  throw CalibrationError(u.kind,
                         "the mask pose is unknown (no " + mask + ") and " + u.why + ": " + names +
                             (missing.size() > 1 ? " are" : " is") + " not observable; teach " + mask + ", give " +
                             (missing.size() > 1 ? "their values" : "its value") +
                             (u.kind == CalibrationErrorKind::kSingleRotationAxis ? ", or add views rotated about a second axis"
                                                                                  : ", or add views rotated about two different axes"),
                         missing);
}

// A X = Z B with the translation components `held` at their values (the others and the mask
// pose unknown), for views that cannot determine them: X's (eye_in_hand, flange_T_camera) or, with
// on_z, Z's (the eye-in-hand form of eye_to_hand: flange_T_mask). The translation relation
//   R_A,k t_X + t_A,k = Z_R t_B,k + t_Z
// is linear in vec(Z_R), the free translation (t_Z, or t_X with on_z) and the held one's free
// components; Z_R is the nearest rotation of its solution, R_X the average of R_A,k^T Z_R R_B,k,
// then the translations again with Z_R.
std::pair<Pose, Pose> solve_ax_zb_held(const std::vector<Pose>& A, const std::vector<Pose>& B,
                                       const std::array<std::optional<double>, 3>& held, bool on_z) {
  std::vector<int> free;
  Eigen::Vector3d given = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3; ++i) {
    if (held[static_cast<std::size_t>(i)]) {
      given[i] = *held[static_cast<std::size_t>(i)];
    } else {
      free.push_back(i);
    }
  }
  const int n = static_cast<int>(A.size()), nf = static_cast<int>(free.size());
  // Per view: the coefficients of the whole translation (t_Z; t_X with on_z), of the held one's
  // free components, and the right-hand side without the Z_R t_B term.
  auto other = [&](const Eigen::Matrix3d& RA) -> Eigen::Matrix3d { return on_z ? Eigen::Matrix3d(-RA) : Eigen::Matrix3d::Identity(); };
  auto held_col = [&](const Eigen::Matrix3d& RA, int f) -> Eigen::Vector3d {
    return on_z ? Eigen::Vector3d(Eigen::Vector3d::Unit(free[static_cast<std::size_t>(f)])) : Eigen::Vector3d(-RA.col(free[static_cast<std::size_t>(f)]));
  };
  auto rhs_of = [&](const Pose& Ak) -> Eigen::Vector3d {
    return on_z ? Eigen::Vector3d(Ak.translation() - given) : Eigen::Vector3d(Ak.translation() + Ak.linear() * given);
  };
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(3 * n, 12 + nf);
  Eigen::VectorXd rhs(3 * n);
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d b = B[static_cast<std::size_t>(k)].translation();
    const Eigen::Matrix3d RA = A[static_cast<std::size_t>(k)].linear();
    for (int j = 0; j < 3; ++j) M.block<3, 3>(3 * k, 3 * j) = b[j] * Eigen::Matrix3d::Identity();  // Z_R b
    M.block<3, 3>(3 * k, 9) = other(RA);
    for (int f = 0; f < nf; ++f) M.block<3, 1>(3 * k, 12 + f) = held_col(RA, f);
    rhs.segment<3>(3 * k) = rhs_of(A[static_cast<std::size_t>(k)]);
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(M);
  if (qr.rank() < M.cols()) {
    throw CalibrationError(CalibrationErrorKind::kParallelTranslations,
                           std::string("the mask pose is unknown and the ") + (on_z ? "mask positions seen from the camera" : "camera positions seen from the mask") +
                               " do not span three dimensions: add views translated towards or away from the " +
                               (on_z ? "camera" : "mask") + " and sideways");
  }
  const Eigen::VectorXd x = qr.solve(rhs);
  const Eigen::Matrix3d RZ = nearest_rotation(Eigen::Map<const Eigen::Matrix3d>(x.data()));
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (int k = 0; k < n; ++k) sum += A[static_cast<std::size_t>(k)].linear().transpose() * RZ * B[static_cast<std::size_t>(k)].linear();
  const Eigen::Matrix3d RX = nearest_rotation(sum);
  Eigen::MatrixXd T = Eigen::MatrixXd::Zero(3 * n, 3 + nf);
  for (int k = 0; k < n; ++k) {
    const Eigen::Matrix3d RA = A[static_cast<std::size_t>(k)].linear();
    T.block<3, 3>(3 * k, 0) = other(RA);
    for (int f = 0; f < nf; ++f) T.block<3, 1>(3 * k, 3 + f) = held_col(RA, f);
    rhs.segment<3>(3 * k) = rhs_of(A[static_cast<std::size_t>(k)]) - RZ * B[static_cast<std::size_t>(k)].translation();
  }
  const Eigen::VectorXd t = T.colPivHouseholderQr().solve(rhs);
  Eigen::Vector3d t_held = given;
  for (int f = 0; f < nf; ++f) t_held[free[static_cast<std::size_t>(f)]] = t[3 + f];
  const Eigen::Vector3d t_other = t.head<3>();
  if (on_z) return {make_pose(RX, t_other), make_pose(RZ, t_held)};
  return {make_pose(RX, t_held), make_pose(RZ, t_other)};
}

}  // namespace

SingleViewPose single_view_pose(const View& view, const MaskSpec& mask, const CameraModel& camera, bool fix_focal) {
  const std::vector<LineGroup> lines = view_lines(view, camera);
  std::set<std::tuple<long, long>> directions;
  for (const auto& g : lines) directions.insert({std::lround(g.dir.x()), std::lround(g.dir.y())});
  if (lines.size() < 5 || directions.size() < 3) {
    throw CalibrationError(CalibrationErrorKind::kTooFewPoints, "too few mask lines (" + std::to_string(lines.size()) + " lines in " +
                                                                    std::to_string(directions.size()) + " directions; need 5 in 3)");
  }
  const LineSystem::Estimate e = solve_lines(LineSystem::Form::kReduced, lines, camera.focal_length_px, fix_focal);
  if (!e.well_posed) throw CalibrationError(CalibrationErrorKind::kNotDetermined, "the view's line system is rank deficient");
  std::vector<WorldPoint> pts;
  for (const auto& o : view.points) pts.push_back({mask.point_m(o.row, o.col), camera.centred(o.px)});
  for (const Eigen::Matrix3d& R : {e.world_R_camera, e.alternative}) {
    const auto t = solve_translation(R, e.focal_length_px, pts);
    if (t.well_posed && t.min_depth_m > 0) {
      SingleViewPose out;
      out.mask_T_camera = make_pose(R, t.world_t_camera);
      out.focal_length_px = e.focal_length_px;
      out.focal_observable = e.focal_observable;
      return out;
    }
  }
  throw CalibrationError(CalibrationErrorKind::kMaskBehindCamera, "no linear solution has the mask in front of the camera");
}

std::pair<Pose, Pose> solve_ax_zb(const std::vector<Pose>& A, const std::vector<Pose>& B) {
  if (A.size() != B.size() || A.size() < 3) {
    throw CalibrationError(CalibrationErrorKind::kTooFewPoints, "A X = Z B needs at least 3 pose pairs");
  }
  const int n = static_cast<int>(A.size());
  // R_A R_X = R_Z R_B  ->  (I (x) R_A) vec(R_X) - (R_B^T (x) I) vec(R_Z) = 0 (column-major vec).
  Eigen::MatrixXd K(9 * n, 18);
  for (int k = 0; k < n; ++k) {
    const Eigen::Matrix3d RA = A[k].linear(), RB = B[k].linear();
    Eigen::Matrix<double, 9, 9> left = Eigen::Matrix<double, 9, 9>::Zero();
    Eigen::Matrix<double, 9, 9> right;
    for (int i = 0; i < 3; ++i) left.block<3, 3>(3 * i, 3 * i) = RA;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) right.block<3, 3>(3 * i, 3 * j) = RB(j, i) * Eigen::Matrix3d::Identity();
    K.block<9, 9>(9 * k, 0) = left;
    K.block<9, 9>(9 * k, 9) = -right;
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(K, Eigen::ComputeFullV);
  const Eigen::VectorXd v = svd.matrixV().col(17);
  Eigen::Matrix3d X = Eigen::Map<const Eigen::Matrix3d>(v.data());
  Eigen::Matrix3d Z = Eigen::Map<const Eigen::Matrix3d>(v.data() + 9);
  if (X.determinant() < 0) {
    X = -X;
    Z = -Z;
  }
  const Eigen::Matrix3d RX = nearest_rotation(X), RZ = nearest_rotation(Z);
  // R_A t_X - t_Z = R_Z t_B - t_A
  Eigen::MatrixXd M(3 * n, 6);
  Eigen::VectorXd rhs(3 * n);
  for (int k = 0; k < n; ++k) {
    M.block<3, 3>(3 * k, 0) = A[k].linear();
    M.block<3, 3>(3 * k, 3) = -Eigen::Matrix3d::Identity();
    rhs.segment<3>(3 * k) = RZ * B[k].translation() - A[k].translation();
  }
  const Eigen::VectorXd t = M.colPivHouseholderQr().solve(rhs);
  return {make_pose(RX, t.head<3>()), make_pose(RZ, t.tail<3>())};
}

std::string to_string(PoseWeighting weighting) {
  return weighting == PoseWeighting::kNoiseModel ? "noise_model" : "pixel_only";
}

namespace {

// Views that pass check_view; the others go to views_rejected. Refuses when none is left.
std::vector<int> usable_views(const CalibrationProblem& problem, const CalibrationOptions& options,
                              CalibrationResult& result) {
  std::vector<int> usable;
  int collinear = 0;
  for (int k = 0; k < static_cast<int>(problem.views.size()); ++k) {
    try {
      check_view(problem.views[k], problem.mask, options.min_points_per_view);
      usable.push_back(k);
    } catch (const CalibrationError& e) {
      if (e.kind() == CalibrationErrorKind::kCollinearPoints) ++collinear;
      result.views_rejected.push_back({k, e.what()});
    }
  }
  if (!usable.empty()) return usable;
  const ViewRejection& first = result.views_rejected.front();
  throw CalibrationError(collinear > 0 ? CalibrationErrorKind::kCollinearPoints : CalibrationErrorKind::kTooFewPoints,
                         "no usable view: " + std::string(collinear > 0 ? "the points of every view are collinear (" : "") +
                             first.reason + (collinear > 0 ? ")" : "") + " in view " + std::to_string(first.view));
}

// Each view alone, one focal length for all, then A X = Z B (mask unknown) or the average of
// eq. 18 (mask taught). Returns the views that gave a linear pose.
std::vector<int> per_view_linear(const CalibrationProblem& problem, const std::vector<int>& usable,
                                 const std::array<std::optional<double>, 3>& held, CalibrationResult& result) {
  const bool taught = problem.base_T_mask.has_value();
  // One focal length for all: the median of the views that observe it (robust to a near
  // fronto-parallel view whose estimate is poor), and every view again with it.
  std::vector<double> focal;
  for (int k : usable) {
    try {
      const SingleViewPose pose = single_view_pose(problem.views[k], problem.mask, problem.camera);
      if (pose.focal_observable) focal.push_back(pose.focal_length_px);
    } catch (const CalibrationError&) {  // refused below, with the common focal length
    }
  }
  CameraModel common = problem.camera;
  if (!focal.empty()) common.focal_length_px = median(focal);
  std::vector<Pose> A, B;
  std::vector<int> kept;
  for (int k : usable) {
    try {
      const SingleViewPose pose = single_view_pose(problem.views[k], problem.mask, common, true);
      A.push_back(problem.views[k].base_T_flange);
      B.push_back(pose.mask_T_camera);
      kept.push_back(k);
    } catch (const CalibrationError& e) {
      result.views_rejected.push_back({k, e.what()});
    }
  }
  if (kept.empty()) {
    throw CalibrationError(CalibrationErrorKind::kTooFewPoints, "no view gives a linear pose: " + result.views_rejected.back().reason);
  }
  result.linear.focal_length_px = common.focal_length_px;
  if (taught) {
    std::vector<Pose> X;
    for (std::size_t i = 0; i < A.size(); ++i) X.push_back(A[i].inverse() * *problem.base_T_mask * B[i]);
    result.linear.flange_T_camera = average_poses(X);
    result.linear.base_T_mask = *problem.base_T_mask;
    result.linear.method = "per_view";
  } else {
    if (A.size() < 3) {
      throw CalibrationError(CalibrationErrorKind::kTooFewViews, "the mask pose is unknown: fewer than 3 views gave a linear pose");
    }
    const bool holding = held[0] || held[1] || held[2];
    const auto [X, Z] = holding ? solve_ax_zb_held(A, B, held, problem.setup == Setup::kEyeToHand) : solve_ax_zb(A, B);
    result.linear.flange_T_camera = X;
    result.linear.base_T_mask = Z;
    result.linear.method = holding ? "per_view_axzb_held" : "per_view_axzb";
  }
  return kept;
}

// The paper's linear stage (virtual target or per view). Returns the views it used.
std::vector<int> linear_stage(const CalibrationProblem& problem, const CalibrationOptions& options,
                              std::vector<int> usable, CalibrationResult& result) {
  const bool taught = problem.base_T_mask.has_value();
  const std::vector<int> group = largest_orientation_group(problem, usable, options.same_orientation_tolerance_deg * kDeg);
  const bool translation_only = group.size() == usable.size();
  if (taught && group.size() >= 3 && !options.force_per_view_linear &&
      (translation_only || group.size() * 2 >= usable.size())) {
    result.linear = virtual_target(problem, group);
    return usable;
  }
  if (!taught) {
    if (usable.size() < 3) {
      throw CalibrationError(CalibrationErrorKind::kTooFewViews,
                             "the mask pose is unknown: at least 3 usable views are needed, have " + std::to_string(usable.size()));
    }
    const std::array<std::optional<double>, 3> held = held_translation(problem, usable, options, result);
    return per_view_linear(problem, usable, held, result);
  } else if (usable.size() < 2) {
    throw CalibrationError(CalibrationErrorKind::kTooFewViews,
                           "at least 2 usable views are needed (one view cannot tell " + camera_mount_name(problem.setup) +
                               " from that view's own robot pose error), have " + std::to_string(usable.size()));
  } else if (translation_only && group.size() >= 2 && !options.force_per_view_linear) {
    result.linear = virtual_target(problem, group);  // refuses with the reason
  }
  return per_view_linear(problem, usable, {}, result);
}

// The solve's options; flange translation components are held where options.given_flange_translation_m
// has a value (calibrate() keeps only those the views cannot determine).
RefineOptions refine_options(const CalibrationOptions& options, bool taught, const CameraModelSpec& spec) {
  RefineOptions ro;
  ro.estimate_mask_pose = !taught;
  for (std::size_t i = 0; i < 3; ++i) ro.hold_flange_translation[i] = options.given_flange_translation_m[i].has_value();
  ro.intrinsics = spec;
  ro.huber_threshold_px = options.huber_threshold_px;
  ro.noise = options.noise;
  return ro;
}

// The model given by the settings alone (nothing left to choose, or the linear stage only), or
// the reused one with the settings' forced entries applied.
std::optional<CameraModelSpec> given_model(const CalibrationOptions& options) {
  const std::vector<CameraModelSpec> candidates = candidate_models(options.intrinsics);
  if (!options.reuse_model) {
    if (candidates.size() == 1 || !options.refine) return candidates.front();
    return std::nullopt;
  }
  CameraModelSpec s = *options.reuse_model;
  auto force = [](IntrinsicSetting st, bool& field) {
    if (st == IntrinsicSetting::kEstimate) field = true;
    if (st == IntrinsicSetting::kHold) field = false;
  };
  const IntrinsicSettings& in = options.intrinsics;
  force(in.focal_length, s.focal_length);
  force(in.principal_point, s.principal_point);
  force(in.aspect, s.aspect);
  force(in.k1, s.k1);
  force(in.k2, s.k2);
  return s;
}

struct ModelSolve {
  RefineResult fit;
  CameraModelChoice choice;
};

// Solves the candidates from `start`, each from the simplest candidate's solution when that
// solved (the linear start otherwise); one that fails or diverges is left out.
void solve_candidates(const CalibrationProblem& used, const ModelParameters& start, const CalibrationOptions& options,
                      bool taught, const std::vector<CameraModelSpec>& specs, std::vector<SolvedCandidate>& solved) {
  std::optional<CalibrationError> first_failure;
  for (const CameraModelSpec& spec : specs) {
    ModelParameters from = start;
    if (!solved.empty()) {
      from.flange_T_camera = solved.front().fit.parameters.flange_T_camera;
      from.base_T_mask = solved.front().fit.parameters.base_T_mask;
      from.camera.focal_length_px = solved.front().fit.parameters.camera.focal_length_px;
    }
    try {
      solved.push_back({spec, refine(used, from, refine_options(options, taught, spec))});
    } catch (const CalibrationError& e) {
      if (!first_failure) first_failure = e;
    }
  }
  if (solved.empty()) throw *first_failure;
}

// The camera model chosen (model_choice.hpp). S_x is rarely needed: when it is the caller's to
// choose, the candidates without it are compared first, then the choice with S_x added joins them.
ModelSolve solve_choosing_model(const CalibrationProblem& used, const ModelParameters& start,
                                const CalibrationOptions& options, bool taught) {
  const std::vector<CameraModelSpec> all = candidate_models(options.intrinsics);
  const bool stage_aspect = options.intrinsics.aspect == IntrinsicSetting::kChoose;
  std::vector<CameraModelSpec> first;
  for (const CameraModelSpec& c : all) {
    if (!stage_aspect || !c.aspect) first.push_back(c);
  }
  std::vector<SolvedCandidate> solved;
  solve_candidates(used, start, options, taught, first, solved);
  ModelSolve out;
  out.choice = choose_camera_model(solved, options.intrinsics, used);
  if (stage_aspect) {
    CameraModelSpec with = out.choice.chosen;
    with.aspect = true;
    if (std::find(all.begin(), all.end(), with) == all.end()) with.principal_point = true;  // S_x comes with it
    if (std::find(all.begin(), all.end(), with) != all.end()) {
      std::vector<SolvedCandidate> extra;
      extra.push_back(solved.front());  // its solution is the start, as for the others
      solve_candidates(used, start, options, taught, {with}, extra);
      if (extra.size() > 1) solved.push_back(std::move(extra.back()));
      out.choice = choose_camera_model(solved, options.intrinsics, used);
    }
  }
  for (SolvedCandidate& c : solved) {
    if (c.spec == out.choice.chosen) out.fit = std::move(c.fit);
  }
  return out;
}

// Pixel-only weighting against the noise model's, by leave-one-view-out prediction at the reported
// poses: the pixel-only fit is kept only when it predicts clearly better, by 10 % of the RMS and by
// more than two standard errors of the paired per-view difference (the noise model is the
// default: with independent pose errors it is the efficient estimator).
void choose_weighting(const CalibrationProblem& used, const CalibrationOptions& options, bool taught,
                      CalibrationResult& result) {
  const RefineResult& gls = result.refinement;
  const int K = static_cast<int>(used.views.size());
  if (!options.refine || !options.noise.pose_corrections || !options.noise.choose_weighting || K < 4) return;
  // Only when the noise model looks wrong: its variances at their bound, or the views scattering
  // beyond its covariance. Otherwise it describes the views, and it is the efficient estimator.
  const VarianceComponents& v = gls.variances;
  const bool suspicious = v.flange_rotation_at_bound || v.flange_translation_at_bound ||
                          gls.view_scatter_ratio > 1.0 + 2.0 * std::sqrt(2.0 / (K - 1.0));
  if (!suspicious) return;
  RefineOptions ro = refine_options(options, taught, result.model.chosen);
  ro.noise.pose_corrections = false;
  RefineResult ls = refine(used, gls.parameters, ro);
  std::vector<double> a, b;
  double sa = 0, sb = 0;
  for (int k = 0; k < K; ++k) {
    const double n = static_cast<double>(used.views[static_cast<std::size_t>(k)].points.size());
    a.push_back(std::pow(gls.view_loo_rms_px[static_cast<std::size_t>(k)], 2) * n);
    b.push_back(std::pow(ls.view_loo_rms_px[static_cast<std::size_t>(k)], 2) * n);
    sa += a.back();
    sb += b.back();
  }
  WeightingChoice& w = result.weighting;
  w.compared = true;
  w.loo_rms_noise_model_px = gls.loo_rms_px;
  w.loo_rms_pixel_only_px = ls.loo_rms_px;
  if (!std::isfinite(sa) || !std::isfinite(sb)) return;
  double mean = (sa - sb) / K, ss = 0;
  for (int k = 0; k < K; ++k) ss += std::pow(a[static_cast<std::size_t>(k)] - b[static_cast<std::size_t>(k)] - mean, 2);
  const double se = std::sqrt(K * ss / (K - 1));
  if (sa - sb > 2.0 * se && sb < 0.81 * sa) {
    w.chosen = PoseWeighting::kPixelOnly;
    w.noise_model_fit = std::move(result.refinement);
    result.refinement = std::move(ls);
  }
}

// Standard deviations from the refinement's covariance; refuses a zero or non-finite one.
void fill_stddevs(CalibrationResult& result, bool taught) {
  const RefineResult& r = result.refinement;
  for (std::size_t i = 0; i < r.names.size(); ++i) {
    const double v = r.covariance(static_cast<int>(i), static_cast<int>(i));
    const bool held = std::any_of(result.held.begin(), result.held.end(), [&](const HeldParameter& h) { return h.name == r.names[i]; });
    if (held) continue;  // not estimated: its stddev is 0 and result.held says so
    if (!(v > 0) || !std::isfinite(v)) {
      throw CalibrationError(CalibrationErrorKind::kNotDetermined,
                             "the views cannot determine " + r.names[i] + " (its variance is " + std::to_string(v) +
                                 "): add views, or hold it at its nominal value");
    }
  }
  auto sd = [&](const std::string& name) {
    for (std::size_t i = 0; i < r.names.size(); ++i) {
      if (r.names[i] == name) return std::sqrt(r.covariance(static_cast<int>(i), static_cast<int>(i)));
    }
    return 0.0;
  };
  auto sd3 = [&](const std::string& prefix, const char* a, const char* b, const char* c) {
    return Eigen::Vector3d(sd(prefix + a), sd(prefix + b), sd(prefix + c));
  };
  StandardDeviations& s = result.stddev;
  s = {};
  const std::string camera = camera_mount_name(result.setup) + ".", mask = mask_mount_name(result.setup) + ".";
  s.rotation_deg = sd3(camera, "rx", "ry", "rz") / kDeg;
  s.translation_m = sd3(camera, "tx", "ty", "tz");
  s.focal_length_px = sd("focal_length_px");
  if (!taught) {
    s.mask_rotation_deg = sd3(mask, "rx", "ry", "rz") / kDeg;
    s.mask_translation_m = sd3(mask, "tx", "ty", "tz");
  }
  const CameraModelSpec& m = result.model.chosen;
  if (m.principal_point) s.principal_point_px = Eigen::Vector2d(sd("principal_point_px.x"), sd("principal_point_px.y"));
  if (m.k1) s.k1 = sd("k1");
  if (m.k2) s.k2 = sd("k2");
  if (m.aspect) s.scale_factor_x = sd("scale_factor_x");
}

// The outlier-view rule: views far off at their reported pose are dropped and the solve repeated.
std::optional<CalibrationResult> without_outlier_views(const CalibrationProblem& problem, const CalibrationOptions& options,
                                                       const CalibrationResult& result) {
  const std::vector<double>& rms = result.refinement.view_rms_reported_px;
  if (!options.refine || options.outlier_view_factor <= 0 || rms.size() < 4) return std::nullopt;
  std::vector<double> sorted = rms;
  std::sort(sorted.begin(), sorted.end());
  const double limit = std::max(options.outlier_view_factor * sorted[sorted.size() / 2], options.outlier_view_min_px);
  std::vector<int> keep;
  std::vector<ViewRejection> dropped;
  for (std::size_t i = 0; i < rms.size(); ++i) {
    const int k = result.views_used_index[i];
    if (rms[i] > limit) {
      dropped.push_back({k, "outlier view: reprojection RMS " + std::to_string(rms[i]) + " px at its reported pose, more than " +
                                std::to_string(limit) + " px (the frame may not belong to its pose)"});
    } else {
      keep.push_back(k);
    }
  }
  if (dropped.empty() || keep.size() < 3) return std::nullopt;
  CalibrationProblem reduced = problem;
  reduced.views.clear();
  for (int k : keep) reduced.views.push_back(problem.views[static_cast<std::size_t>(k)]);
  CalibrationOptions once = options;
  once.outlier_view_factor = 0.0;
  CalibrationResult again = calibrate(reduced, once);
  for (auto& k : again.views_used_index) k = keep[static_cast<std::size_t>(k)];
  for (auto& v : again.views_rejected) v.view = keep[static_cast<std::size_t>(v.view)];
  again.views_rejected.insert(again.views_rejected.end(), result.views_rejected.begin(), result.views_rejected.end());
  again.views_rejected.insert(again.views_rejected.end(), dropped.begin(), dropped.end());
  std::sort(again.views_rejected.begin(), again.views_rejected.end(),
            [](const ViewRejection& a, const ViewRejection& b) { return a.view < b.view; });
  return again;
}

}  // namespace

namespace {

// The options the solve runs with: given translation components kept only where held.
CalibrationOptions solve_options_of(const CalibrationOptions& options, const CalibrationResult& result) {
  CalibrationOptions o = options;
  for (std::size_t i = 0; i < 3; ++i) {
    const bool held = std::any_of(result.held.begin(), result.held.end(),
                                  [&](const HeldParameter& h) { return h.name == translation_name(result.setup, i); });
    if (!held) o.given_flange_translation_m[i].reset();
  }
  // Views that never tilt the camera against an unknown mask: a principal point offset looks like a
  // turn of the camera about its x, y axes, and holding it at a wrong nominal biases the rotation
  // beyond its stddev (docs/method.md); estimated unless the caller decides.
  if (!result.held.empty() && o.intrinsics.principal_point == IntrinsicSetting::kChoose) {
    o.intrinsics.principal_point = IntrinsicSetting::kEstimate;
  }
  return o;
}

// What was held, given values that were not needed, and views rotating beyond the arm's freedom.
std::vector<std::string> restriction_notes(const CalibrationProblem& problem, const CalibrationOptions& options,
                                           const CalibrationResult& result) {
  std::vector<std::string> notes;
  for (const HeldParameter& h : result.held) {
    notes.push_back("held fixed: " + h.name + " = " + fmt_fixed(h.value, 4) + " m (" + h.origin + "; not estimated, no stddev): " +
                    h.why);
  }
  if (!result.held.empty() && options.intrinsics.principal_point == IntrinsicSetting::kChoose) {
    notes.push_back("principal point estimated without a choice: the views never tilt the camera against the unknown mask, "
                    "so an offset of it would pass for a turn of the camera");
  }
  for (std::size_t i = 0; i < 3; ++i) {
    const auto& g = options.given_flange_translation_m[i];
    if (!g) continue;
    const std::string name = translation_name(result.setup, i);
    const bool held = std::any_of(result.held.begin(), result.held.end(), [&](const HeldParameter& h) { return h.name == name; });
    const Pose& mount = result.setup == Setup::kEyeToHand ? result.base_T_mask : result.flange_T_camera;
    if (!held) {
      notes.push_back("the given " + name + " (" + fmt_fixed(*g, 4) + " m) was not needed: the views determine it, and it is estimated (" +
                      fmt_fixed(mount.translation()[static_cast<Eigen::Index>(i)], 4) + " m)");
    }
  }
  double excess = 0.0;
  for (const int k : result.views_used_index) {
    excess = std::max(excess, rotation_freedom_excess_deg(problem.views[static_cast<std::size_t>(k)].base_T_flange.linear(),
                                                          problem.views[static_cast<std::size_t>(result.views_used_index.front())].base_T_flange.linear(),
                                                          options.rotation));
  }
  if (excess > 0.5) {
    notes.push_back("the views rotate " + fmt_fixed(excess, 2) + " deg beyond what rotation = \"" + to_string(options.rotation) +
                    "\" allows: check limits.rotation");
  }
  return notes;
}

}  // namespace

CalibrationResult calibrate(const CalibrationProblem& problem, const CalibrationOptions& options) {
  check_problem(problem);
  CalibrationResult result;
  result.setup = problem.setup;
  const bool taught = problem.base_T_mask.has_value();
  result.mask_pose_estimated = !taught;
  const std::vector<int> usable = linear_stage(linear_form(problem), options, usable_views(problem, options, result), result);
  const CalibrationOptions solve = solve_options_of(options, result);

  CalibrationProblem used = problem;
  used.views.clear();
  for (int k : usable) used.views.push_back(problem.views[k]);
  std::sort(result.views_rejected.begin(), result.views_rejected.end(),
            [](const ViewRejection& a, const ViewRejection& b) { return a.view < b.view; });
  ModelParameters start;
  start.flange_T_camera = result.linear.flange_T_camera;
  start.base_T_mask = result.linear.base_T_mask;
  start.camera = problem.camera;
  if (solve.intrinsics.focal_length != IntrinsicSetting::kHold) start.camera.focal_length_px = result.linear.focal_length_px;

  const std::optional<CameraModelSpec> given = given_model(solve);
  if (given) {
    result.model = given_camera_model(*given, solve.intrinsics, solve.reuse_model.has_value());
    const RefineOptions ro = refine_options(solve, taught, *given);
    result.refinement = solve.refine ? refine(used, start, ro) : evaluate(used, start, ro);
  } else {
    ModelSolve m = solve_choosing_model(used, start, solve, taught);
    result.model = std::move(m.choice);
    result.refinement = std::move(m.fit);
  }
  // The camera model stays the one the noise model chose: its score weighs each view's pose-like
  // error by its variance, so it judges the intrinsics on what the views show within themselves.
  choose_weighting(used, solve, taught, result);
  result.refined = solve.refine;
  const RefineResult& r = result.refinement;
  result.flange_T_camera = r.parameters.flange_T_camera;
  result.base_T_mask = r.parameters.base_T_mask;
  result.camera = r.parameters.camera;
  result.nominal_camera = problem.camera;
  result.reprojection_rms_px = r.rms_px;
  result.view_rms_px = r.view_rms_px;
  result.views_used = static_cast<int>(usable.size());
  result.views_used_index = usable;
  result.points_used = r.points_used;
  result.noise = result.weighting.noise_model_fit ? result.weighting.noise_model_fit->variances : r.variances;
  result.loo_prediction_rms_px = r.loo_rms_px;
  fill_stddevs(result, taught);
  if (std::optional<CalibrationResult> again = without_outlier_views(problem, options, result)) return std::move(*again);
  result.budget = error_budget(result, used);
  result.weakest = weakest_direction(result, used);
  result.verdict = verdict_of(result.budget);
  result.notes = operator_notes(result);
  for (std::string& n : restriction_notes(problem, options, result)) result.notes.push_back(std::move(n));
  return result;
}

namespace {

// Jackknife standard errors over the solved folds, and their ratios to the stddevs.
void jackknife(LeaveOneOut& out, const std::vector<Eigen::Matrix<double, 6, 1>>& folds, const StandardDeviations& sd) {
  const int n = static_cast<int>(folds.size());
  out.folds_solved = n;
  if (n < 3) return;
  Eigen::Matrix<double, 6, 1> mean = Eigen::Matrix<double, 6, 1>::Zero();
  for (const auto& f : folds) mean += f;
  mean /= n;
  Eigen::Matrix<double, 6, 1> ss = Eigen::Matrix<double, 6, 1>::Zero();
  for (const auto& f : folds) ss += (f - mean).cwiseAbs2();
  const Eigen::Matrix<double, 6, 1> se = (ss * (n - 1.0) / n).cwiseSqrt();
  out.jackknife_rotation_deg = se.head<3>();
  out.jackknife_translation_m = se.tail<3>();
  out.jackknife_ratio_rotation = se.head<3>().cwiseQuotient(sd.rotation_deg);
  for (int a = 0; a < 3; ++a) {
    out.jackknife_ratio_translation[a] = sd.translation_m[a] > 0 ? se[3 + a] / sd.translation_m[a] : 0.0;  // 0: held
  }
}

}  // namespace

LeaveOneOut leave_one_out(const CalibrationProblem& problem, const CalibrationResult& full, const CalibrationOptions& options) {
  LeaveOneOut out;
  CalibrationOptions once = options;
  once.outlier_view_factor = 0.0;
  once.reuse_model = full.model.chosen;
  once.noise.choose_weighting = false;
  once.noise.pose_corrections = full.weighting.chosen == PoseWeighting::kNoiseModel && options.noise.pose_corrections;
  const Eigen::Matrix3d R = full.flange_T_camera.linear();
  std::vector<Eigen::Matrix<double, 6, 1>> folds;
  for (const int left_out : full.views_used_index) {
    CalibrationProblem reduced = problem;
    reduced.views.clear();
    for (const int k : full.views_used_index) {
      if (k != left_out) reduced.views.push_back(problem.views[static_cast<std::size_t>(k)]);
    }
    LeaveOneOutView v;
    v.view = left_out;
    try {
      const CalibrationResult r = calibrate(reduced, once);
      const Eigen::Vector3d dw =
          matrix_to_rotation_vector(r.flange_T_camera.linear() * R.transpose()) / kDeg;  // left update, as the stddevs
      const Eigen::Vector3d dt = r.flange_T_camera.translation() - full.flange_T_camera.translation();
      v.rotation_deg = dw.norm();
      v.translation_m = dt.norm();
      for (int a = 0; a < 3; ++a) {
        v.normalised = std::max(v.normalised, std::abs(dw[a]) / full.stddev.rotation_deg[a]);
        if (full.stddev.translation_m[a] > 0) {  // 0: held (not estimated)
          v.normalised = std::max(v.normalised, std::abs(dt[a]) / full.stddev.translation_m[a]);
        }
      }
      Eigen::Matrix<double, 6, 1> f;
      f << dw, dt;
      folds.push_back(f);
    } catch (const CalibrationError& e) {
      v.normalised = std::numeric_limits<double>::infinity();
      v.refused = e.what();
    }
    out.max_rotation_deg = std::max(out.max_rotation_deg, v.rotation_deg);
    out.max_translation_m = std::max(out.max_translation_m, v.translation_m);
    if (out.worst_view < 0 || v.normalised > out.max_normalised) {
      out.max_normalised = v.normalised;
      out.worst_view = left_out;
    }
    out.views.push_back(v);
  }
  jackknife(out, folds, full.stddev);
  return out;
}

}  // namespace handeye::core
