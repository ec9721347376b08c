// Where the camera and the mask are: the camera on the flange looking at a mask fixed in the cell
// (eye-in-hand), or the camera fixed in the cell looking at a mask the flange carries (eye-to-hand).
//
//   eye_in_hand:  base_T_flange_k * flange_T_camera = base_T_mask   * mask_T_camera_k
//   eye_to_hand:  base_T_camera   * camera_T_mask_k = base_T_flange_k * flange_T_mask
//
// The solver's problem and result keep one pair of fields for the two unknown transforms (the
// camera's mount and the mask's mount): in eye_in_hand they are flange_T_camera and base_T_mask, in
// eye_to_hand base_T_camera and flange_T_mask (problem.hpp, calibrate.hpp). Everything that names
// them to a user (covariance names, files, messages) takes the names from here.
#pragma once

#include <optional>
#include <string>

#include "handeye/core/pose.hpp"

namespace handeye::core {

enum class Setup {
  kEyeInHand,  ///< camera on the flange, mask fixed in the cell (the default)
  kEyeToHand,  ///< camera fixed in the cell, mask carried by the flange
};
/// "eye_in_hand", "eye_to_hand" (the configuration's and handeye-session/1's `setup` values).
std::string to_string(Setup setup);
/// The inverse of to_string; nullopt for anything else.
std::optional<Setup> setup_from_string(const std::string& text);

/// The camera's mount: "flange_T_camera" (eye_in_hand), "base_T_camera" (eye_to_hand).
std::string camera_mount_name(Setup setup);
/// The mask's mount: "base_T_mask" (eye_in_hand), "flange_T_mask" (eye_to_hand).
std::string mask_mount_name(Setup setup);

/// The one formula for where the mask is seen from: camera_T_mask of a view at base_T_flange, the
/// camera's mount and the mask's mount as above.
///   eye_in_hand:  inv(flange_T_camera) * inv(base_T_flange) * base_T_mask
///   eye_to_hand:  inv(base_T_camera)   * base_T_flange      * flange_T_mask
Pose camera_T_mask_of(Setup setup, const Pose& base_T_flange, const Pose& camera_mount, const Pose& mask_mount);

/// The flange pose in the eye-in-hand form of the calibration equation: base_T_flange itself
/// (eye_in_hand), its inverse (eye_to_hand). With it, eye_to_hand's
///   inv(base_T_camera) * base_T_flange * flange_T_mask
/// reads as eye_in_hand's inv(X) * inv(P) * Z with P = inv(base_T_flange), X = base_T_camera and
/// Z = flange_T_mask: the linear stage and A X = Z B run unchanged on it. (The robot's pose error
/// does not carry over as simply: refine.hpp keeps it on the real base_T_flange.)
Pose eye_in_hand_form(Setup setup, const Pose& base_T_flange);

}  // namespace handeye::core
