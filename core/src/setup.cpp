#include "handeye/core/setup.hpp"

namespace handeye::core {

std::string to_string(Setup setup) {
  switch (setup) {
    case Setup::kEyeInHand: return "eye_in_hand";
    case Setup::kEyeToHand: return "eye_to_hand";
  }
  return "unknown";
}

std::optional<Setup> setup_from_string(const std::string& text) {
  if (text == "eye_in_hand") return Setup::kEyeInHand;
  if (text == "eye_to_hand") return Setup::kEyeToHand;
  return std::nullopt;
}

std::string camera_mount_name(Setup setup) {
  return setup == Setup::kEyeToHand ? "base_T_camera" : "flange_T_camera";
}

std::string mask_mount_name(Setup setup) { return setup == Setup::kEyeToHand ? "flange_T_mask" : "base_T_mask"; }

Pose camera_T_mask_of(Setup setup, const Pose& base_T_flange, const Pose& camera_mount, const Pose& mask_mount) {
  if (setup == Setup::kEyeToHand) return camera_mount.inverse() * base_T_flange * mask_mount;
  return camera_mount.inverse() * base_T_flange.inverse() * mask_mount;
}

Pose eye_in_hand_form(Setup setup, const Pose& base_T_flange) {
  return setup == Setup::kEyeToHand ? Pose(base_T_flange.inverse()) : base_T_flange;
}

}  // namespace handeye::core
