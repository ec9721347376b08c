// What orientations an arm can take relative to a start pose: any (a six-axis arm), none (a
// Cartesian gantry), or turns about the base's vertical axis only (a SCARA, a 4-axis palletiser).
// Configured as limits.rotation; the planner never asks for more (plan.hpp), and the solver says
// what such views cannot determine (calibrate.hpp).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>

namespace handeye::core {

/// What orientations the arm can take relative to the start pose's.
enum class RotationFreedom {
  kFree,        ///< any (a six-axis arm): within max_rotation_from_start_deg
  kNone,        ///< the start orientation only (a Cartesian gantry)
  kAboutBaseZ,  ///< the start orientation turned about the base's z axis only (SCARA, 4-axis palletiser)
};
/// "free", "none", "about_z" (the configuration's limits.rotation values).
std::string to_string(RotationFreedom freedom);
/// The inverse of to_string; nullopt for anything else.
std::optional<RotationFreedom> rotation_freedom_from_string(const std::string& text);

/// The angle (deg) by which base_R_flange departs from what `freedom` allows from start_R_flange:
/// kFree 0; kNone the angle between them; kAboutBaseZ the part of their relative rotation (base
/// frame) that is not about base z (the rotation vector's component across z, in deg).
double rotation_freedom_excess_deg(const Eigen::Matrix3d& base_R_flange, const Eigen::Matrix3d& start_R_flange,
                                   RotationFreedom freedom);

}  // namespace handeye::core
