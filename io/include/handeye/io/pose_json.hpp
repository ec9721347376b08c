// The pose JSON codec: the one way a pose is written to JSON and read back, by the session,
// result and truth files, the service's answers and progress events, and handeyectl.
//
//   {"translation_m": [x, y, z], "quaternion_xyzw": [x, y, z, w]}
//
// translation in metres, the rotation as a unit quaternion (x, y, z, w); optionally also
// "matrix": the 4 x 4 homogeneous matrix, 16 numbers row by row (written for readers without
// quaternions; never read back: the quaternion is the pose).
//
// This is io's one header with a JSON type in it (target handeye::io_json, which brings
// nlohmann_json), for code that speaks JSON already: the control protocol, the client, the
// simulator's truth files. session.hpp, export.hpp and files.hpp stay free of JSON types.
#pragma once

#include <nlohmann/json.hpp>

#include <stdexcept>
#include <string>

#include "handeye/core/pose.hpp"

namespace handeye::io {

/// The pose as JSON (key order: translation_m, quaternion_xyzw, matrix). A nlohmann::json
/// built from it keeps the same members (in that type's key order).
nlohmann::ordered_json pose_to_json(const core::Pose& pose, bool with_matrix = false);

/// A pose JSON that cannot be read. key() names the member that is wrong ("translation_m",
/// "quaternion_xyzw"), or is empty when the value is no object at all; problem() says what.
class PoseJsonError : public std::invalid_argument {
 public:
  PoseJsonError(std::string key, const std::string& problem);
  [[nodiscard]] const std::string& key() const { return key_; }
  [[nodiscard]] const std::string& problem() const { return problem_; }

 private:
  std::string key_;
  std::string problem_;
};

/// Reads what pose_to_json writes; other members are ignored. Throws PoseJsonError when it is no
/// object, a member is missing or is not 3 (translation) or 4 (quaternion) finite numbers, or the
/// quaternion's norm is off 1 by more than 1e-3. Never throws anything else.
core::Pose pose_from_json(const nlohmann::ordered_json& j);
core::Pose pose_from_json(const nlohmann::json& j);

}  // namespace handeye::io
