#include "handeye/core/rotation_freedom.hpp"

#include <cmath>

#include "handeye/core/rotation.hpp"

namespace handeye::core {

namespace {
constexpr double kDeg = M_PI / 180.0;
}  // namespace

std::string to_string(RotationFreedom freedom) {
  switch (freedom) {
    case RotationFreedom::kFree: return "free";
    case RotationFreedom::kNone: return "none";
    case RotationFreedom::kAboutBaseZ: return "about_z";
  }
  return "unknown";
}

std::optional<RotationFreedom> rotation_freedom_from_string(const std::string& text) {
  for (const RotationFreedom f : {RotationFreedom::kFree, RotationFreedom::kNone, RotationFreedom::kAboutBaseZ}) {
    if (text == to_string(f)) return f;
  }
  return std::nullopt;
}

double rotation_freedom_excess_deg(const Eigen::Matrix3d& base_R_flange, const Eigen::Matrix3d& start_R_flange,
                                   RotationFreedom freedom) {
  if (freedom == RotationFreedom::kFree) return 0.0;
  const Eigen::Vector3d w = matrix_to_rotation_vector(base_R_flange * start_R_flange.transpose());  // base frame
  if (freedom == RotationFreedom::kNone) return w.norm() / kDeg;
  return w.head<2>().norm() / kDeg;
}

}  // namespace handeye::core
