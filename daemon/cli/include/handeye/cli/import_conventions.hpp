// Pose conventions of other tools' sample files, and telling them apart from the data.
//
// A robot pose in someone else's file is numbers: a translation and a rotation written as a 3 x 3
// matrix, three angles (a rotation vector or Euler angles of some order), or a quaternion (x y z w
// or w x y z), in metres or millimetres, degrees or radians, and either base_T_flange or its
// inverse. A Convention says how to read them. When a file does not state it, every candidate is
// tried: each turns the numbers into base_T_flange_k, and together with the camera's pose in each
// view (mask_T_camera_k, from the detected points or as the other tool recorded it) the
// eye-in-hand relation
//     base_T_flange_k * flange_T_camera = base_T_mask * mask_T_camera_k       (A_k X = Z B_k)
// holds for the right one and fails for the others. evaluate_consistency() solves it for X and Z
// (least squares on the mask's points carried into the camera by both sides) and reports what it
// leaves: millimetres at the mask, degrees and millimetres per view. detect_convention() ranks the
// candidates, merges those that give the same poses on these data, and decides:
//   - kChosen:       the best leaves at most max_mask_rms_m and the next distinct candidate leaves
//                    at least min_margin times as much;
//   - kAmbiguous:    the next best is closer than that (e.g. the flange never rotates, so no
//                    rotation convention can be told from another), or fewer than 3 views leave
//                    more than one reading to choose from: both figures are reported;
//   - kInconsistent: even the best leaves more than max_mask_rms_m;
//   - kContradicted: a convention the format states is beaten by min_margin by one it excludes
//                    (eye-to-hand samples read as eye-in-hand, a mislabelled direction).
// Only Eigen here; the decision is a type, the figures are numbers.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "handeye/core/pose.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/core/setup.hpp"

namespace handeye::cli::importer {

enum class RotationForm {
  kMatrix,            ///< 9 numbers, row by row
  kMatrixTransposed,  ///< 9 numbers column by column (Eigen, MATLAB order)
  kRotationVector,    ///< axis times angle (OpenCV rvec, UR, ViSP theta-u)
  kEuler,             ///< three angles of Convention::euler
  kQuaternionXyzw,    ///< x y z w (ROS, Eigen's coeffs())
  kQuaternionWxyz,    ///< w x y z (ABB, transforms3d, scipy's scalar-first)
};
enum class AngleUnit { kRadians, kDegrees };
enum class LengthUnit { kMetres, kMillimetres };
/// Whether the numbers are base_T_flange or its inverse flange_T_base.
enum class PoseDirection { kBaseTFlange, kFlangeTBase };

struct Convention {
  RotationForm rotation = RotationForm::kMatrix;
  core::EulerConvention euler = core::kIntrinsicZYX;  ///< kEuler only
  AngleUnit angle = AngleUnit::kRadians;              ///< kRotationVector and kEuler only
  LengthUnit length = LengthUnit::kMetres;
  PoseDirection direction = PoseDirection::kBaseTFlange;

  /// E.g. "Euler Z'Y'X' (intrinsic) in degrees, mm, base_T_flange".
  [[nodiscard]] std::string describe() const;
  bool operator==(const Convention& other) const;
};

/// Where a value came from: the file and the key (JSON path, column, line) in it, kept apart so
/// that an error can name both (io::InputError) without parsing a message.
struct Origin {
  std::string file;
  std::string key;  ///< "" for the file as a whole
  /// "FILE: KEY", for messages.
  [[nodiscard]] std::string text() const { return file + ": " + (key.empty() ? std::string("(top level)") : key); }
};

/// A robot pose as the file wrote it.
struct RawPose {
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  /// 3 (rotation vector or Euler angles), 4 (quaternion) or 9 (a 3 x 3 matrix) numbers in file order.
  std::vector<double> rotation;
  /// For 9 numbers: whether the file showed the rows (nested lists, a 4 x 4 text block, an OpenCV
  /// matrix), so that only kMatrix applies.
  bool rows_known = false;
  Origin origin;
};

/// Checks what every convention needs: finite numbers; 9 numbers a rotation matrix (orthonormal
/// to 1e-3, det +1) in either order; 4 numbers of norm 1 +- 1e-2. Throws io::InputError naming the
/// origin and the rule.
void check_raw_pose(const RawPose& pose);

/// The pose under a convention (base_T_flange). Precondition: check_raw_pose passed.
core::Pose apply_convention(const RawPose& pose, const Convention& convention);

/// What a file or the command line fixes; what is unset is detected.
struct ConventionConstraints {
  std::optional<RotationForm> rotation;  ///< kQuaternion*: fixes the order; kMatrix*: the layout
  std::optional<core::EulerConvention> euler;  ///< with rotation = kEuler
  std::optional<AngleUnit> angle;
  std::optional<LengthUnit> length;
  std::optional<PoseDirection> direction;
};

/// Every convention that can read rotations of `arity` numbers (3, 4, 9), with `rows_known` for
/// 9, whatever the constraints say: detect_convention() reports the excluded ones too.
std::vector<Convention> candidate_conventions(int arity, bool rows_known);
/// Whether `c` obeys every constraint that is set.
bool satisfies(const Convention& c, const ConventionConstraints& constraints);

/// How well one reading of the robot poses fits the camera poses.
struct Consistency {
  /// RMS over views and over the mask's corners and centre of the distance between the point
  /// carried into the camera by base_T_flange_k X and Z, and by mask_T_camera_k (metres).
  double mask_rms_m = std::numeric_limits<double>::infinity();
  /// RMS over views of the angle and of the distance between base_T_flange_k X and Z B_k.
  double rotation_rms_deg = std::numeric_limits<double>::infinity();
  double translation_rms_m = std::numeric_limits<double>::infinity();
  core::Pose flange_T_camera = core::Pose::Identity();
  core::Pose base_T_mask = core::Pose::Identity();
  /// The camera rotates about at least two axes between views (else the camera's position on
  /// the flange is not observable and flange_T_camera's translation is arbitrary).
  bool two_rotation_axes = false;
  int views = 0;
};

/// Solves A_k X = Z B_k in least squares (started from the closed form and from a fit of the
/// translations) and reports what is left. mask_points_m: a few points of the mask (mask frame).
/// Needs >= 1 view; with fewer than 3 every candidate fits exactly.
Consistency evaluate_consistency(const std::vector<core::Pose>& base_T_flange,
                                 const std::vector<core::Pose>& mask_T_camera,
                                 const std::vector<Eigen::Vector3d>& mask_points_m);

enum class DetectionVerdict { kChosen, kAmbiguous, kInconsistent, kContradicted };
std::string to_string(DetectionVerdict verdict);

struct DetectionOptions {
  double min_margin = 3.0;         ///< next distinct candidate / best, at least
  double max_mask_rms_m = 0.020;   ///< the best may leave at most this at the mask
  double floor_m = 1e-6;           ///< added to both figures before the ratio (exact data)
};

/// Candidates that read these data the same way, and what they leave.
struct RankedReading {
  std::vector<Convention> conventions;  ///< equivalent on these data (same poses to 1e-9)
  Consistency figures;
  bool allowed = true;                  ///< obeys the constraints
};

struct ConventionDecision {
  DetectionVerdict verdict = DetectionVerdict::kInconsistent;
  /// Every distinct reading, best first (allowed and excluded).
  std::vector<RankedReading> ranked;
  int chosen = -1;         ///< index into ranked: the best allowed reading
  int runner_up = -1;      ///< the next distinct allowed reading, -1 when there is none
  int contradicting = -1;  ///< kContradicted: the excluded reading that beats the chosen one
  /// runner_up's figure / chosen's (with floor_m added to both); +inf without a runner-up.
  double margin = std::numeric_limits<double>::infinity();

  [[nodiscard]] const RankedReading& best() const { return ranked.at(static_cast<std::size_t>(chosen)); }
};

/// Ranks every candidate on these data. robot[k] and mask_T_camera[k] belong to the same view.
/// In eye_to_hand each candidate's base_T_flange enters in the eye-in-hand form of the equation
/// (core::eye_in_hand_form: its inverse), so that A X = Z B is base_T_camera * camera_T_mask =
/// base_T_flange * flange_T_mask: the figures' flange_T_camera / base_T_mask then hold
/// base_T_camera / flange_T_mask (setup.hpp) and two_rotation_axes is the mask's.
ConventionDecision detect_convention(const std::vector<RawPose>& robot, const std::vector<core::Pose>& mask_T_camera,
                                     const std::vector<Eigen::Vector3d>& mask_points_m,
                                     const std::vector<Convention>& candidates,
                                     const ConventionConstraints& constraints, const DetectionOptions& options = {},
                                     core::Setup setup = core::Setup::kEyeInHand);

/// "Z'Y'X'" style names of every Tait-Bryan convention, intrinsic and extrinsic (12).
std::vector<core::EulerConvention> all_euler_conventions();

}  // namespace handeye::cli::importer
