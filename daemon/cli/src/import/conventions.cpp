#include "handeye/cli/import_conventions.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "handeye/core/calibrate.hpp"
#include "handeye/io/session.hpp"

namespace handeye::cli::importer {

namespace {

constexpr double kDeg = M_PI / 180.0;

bool uses_angles(RotationForm r) { return r == RotationForm::kRotationVector || r == RotationForm::kEuler; }

Eigen::Matrix3d rows_matrix(const std::vector<double>& v) {
  Eigen::Matrix3d M;
  M << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
  return M;
}

[[noreturn]] void fail_at(const RawPose& p, const std::string& problem) { throw io::InputError(p.origin.file, p.origin.key, problem); }

}  // namespace

std::string Convention::describe() const {
  std::ostringstream s;
  const char* unit = angle == AngleUnit::kDegrees ? "degrees" : "radians";
  switch (rotation) {
    case RotationForm::kMatrix: s << "rotation matrix row by row"; break;
    case RotationForm::kMatrixTransposed: s << "rotation matrix column by column"; break;
    case RotationForm::kRotationVector: s << "rotation vector in " << unit; break;
    case RotationForm::kEuler:
      s << "Euler " << euler.name() << (euler.intrinsic ? " (intrinsic)" : "") << " in " << unit;
      break;
    case RotationForm::kQuaternionXyzw: s << "quaternion x y z w"; break;
    case RotationForm::kQuaternionWxyz: s << "quaternion w x y z"; break;
  }
  s << ", " << (length == LengthUnit::kMillimetres ? "mm" : "m") << ", "
    << (direction == PoseDirection::kBaseTFlange ? "base_T_flange" : "flange_T_base (inverse)");
  return s.str();
}

bool Convention::operator==(const Convention& o) const {
  if (rotation != o.rotation || length != o.length || direction != o.direction) return false;
  if (rotation == RotationForm::kEuler && !(euler == o.euler)) return false;
  if (uses_angles(rotation) && angle != o.angle) return false;
  return true;
}

void check_raw_pose(const RawPose& p) {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(p.translation[i])) fail_at(p, "translation is not finite");
  }
  for (double v : p.rotation) {
    if (!std::isfinite(v)) fail_at(p, "rotation is not finite");
  }
  const std::size_t n = p.rotation.size();
  if (n == 9) {
    const Eigen::Matrix3d M = rows_matrix(p.rotation);
    const double off = (M.transpose() * M - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    const double det = M.determinant();
    if (off > 1e-3 || det < 0) {
      std::ostringstream s;
      s << "not a rotation matrix (largest |R^T R - I| = " << off << ", det = " << det
        << "; expected orthonormal with det +1)";
      fail_at(p, s.str());
    }
  } else if (n == 4) {
    const double norm = Eigen::Vector4d(p.rotation[0], p.rotation[1], p.rotation[2], p.rotation[3]).norm();
    if (std::abs(norm - 1.0) > 1e-2) {
      fail_at(p, "not a unit quaternion (norm " + std::to_string(norm) + ")");
    }
  } else if (n != 3) {
    fail_at(p, "a rotation needs 3 (rotation vector or Euler angles), 4 (quaternion) or 9 (matrix) numbers, got " +
                   std::to_string(n));
  }
}

core::Pose apply_convention(const RawPose& p, const Convention& c) {
  const double angle_scale = c.angle == AngleUnit::kDegrees ? kDeg : 1.0;
  const std::vector<double>& r = p.rotation;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  switch (c.rotation) {
    case RotationForm::kMatrix: R = core::nearest_rotation(rows_matrix(r)); break;
    case RotationForm::kMatrixTransposed: R = core::nearest_rotation(rows_matrix(r).transpose()); break;
    case RotationForm::kRotationVector:
      R = core::rotation_vector_to_matrix(Eigen::Vector3d(r[0], r[1], r[2]) * angle_scale);
      break;
    case RotationForm::kEuler: R = core::euler_to_matrix(Eigen::Vector3d(r[0], r[1], r[2]) * angle_scale, c.euler); break;
    case RotationForm::kQuaternionXyzw: R = core::quaternion_xyzw_to_matrix(Eigen::Vector4d(r[0], r[1], r[2], r[3])); break;
    case RotationForm::kQuaternionWxyz: R = core::quaternion_xyzw_to_matrix(Eigen::Vector4d(r[1], r[2], r[3], r[0])); break;
  }
  const double length_scale = c.length == LengthUnit::kMillimetres ? 1e-3 : 1.0;
  const core::Pose P = core::make_pose(R, p.translation * length_scale);
  return c.direction == PoseDirection::kBaseTFlange ? P : core::Pose(P.inverse());
}

std::vector<core::EulerConvention> all_euler_conventions() {
  using core::Axis;
  const Axis orders[6][3] = {{Axis::kX, Axis::kY, Axis::kZ}, {Axis::kX, Axis::kZ, Axis::kY}, {Axis::kY, Axis::kX, Axis::kZ},
                             {Axis::kY, Axis::kZ, Axis::kX}, {Axis::kZ, Axis::kX, Axis::kY}, {Axis::kZ, Axis::kY, Axis::kX}};
  std::vector<core::EulerConvention> out;
  for (bool intrinsic : {true, false}) {
    for (const auto& o : orders) out.push_back({o[0], o[1], o[2], intrinsic});
  }
  return out;
}

std::vector<Convention> candidate_conventions(int arity, bool rows_known) {
  std::vector<Convention> rotations;
  if (arity == 9) {
    rotations.push_back({RotationForm::kMatrix});
    if (!rows_known) rotations.push_back({RotationForm::kMatrixTransposed});
  } else if (arity == 4) {
    rotations.push_back({RotationForm::kQuaternionXyzw});
    rotations.push_back({RotationForm::kQuaternionWxyz});
  } else if (arity == 3) {
    for (AngleUnit a : {AngleUnit::kRadians, AngleUnit::kDegrees}) {
      Convention rv{RotationForm::kRotationVector};
      rv.angle = a;
      rotations.push_back(rv);
      for (const core::EulerConvention& e : all_euler_conventions()) {
        Convention c{RotationForm::kEuler, e, a};
        rotations.push_back(c);
      }
    }
  }
  std::vector<Convention> out;
  for (const Convention& r : rotations) {
    for (LengthUnit l : {LengthUnit::kMetres, LengthUnit::kMillimetres}) {
      for (PoseDirection d : {PoseDirection::kBaseTFlange, PoseDirection::kFlangeTBase}) {
        Convention c = r;
        c.length = l;
        c.direction = d;
        out.push_back(c);
      }
    }
  }
  return out;
}

bool satisfies(const Convention& c, const ConventionConstraints& k) {
  if (k.rotation && c.rotation != *k.rotation) return false;
  if (k.euler && (c.rotation != RotationForm::kEuler || !(c.euler == *k.euler))) return false;
  if (k.angle && uses_angles(c.rotation) && c.angle != *k.angle) return false;
  if (k.length && c.length != *k.length) return false;
  if (k.direction && c.direction != *k.direction) return false;
  return true;
}

std::string to_string(DetectionVerdict v) {
  switch (v) {
    case DetectionVerdict::kChosen: return "chosen";
    case DetectionVerdict::kAmbiguous: return "ambiguous";
    case DetectionVerdict::kInconsistent: return "inconsistent";
    case DetectionVerdict::kContradicted: return "contradicted";
  }
  return "?";
}

}  // namespace handeye::cli::importer
