#include "handeye/io/pose_json.hpp"

#include <cmath>

#include "handeye/core/rotation.hpp"

namespace handeye::io {

namespace {

template <int N, class Json>
Eigen::Matrix<double, N, 1> numbers(const Json& j, const char* key) {
  if (!j.contains(key)) throw PoseJsonError(key, "missing (required)");
  const Json& a = j.at(key);
  if (!a.is_array() || a.size() != N) {
    throw PoseJsonError(key, "expected an array of " + std::to_string(N) + " numbers");
  }
  Eigen::Matrix<double, N, 1> v;
  for (int i = 0; i < N; ++i) {
    const Json& x = a.at(static_cast<std::size_t>(i));
    if (!x.is_number() || !std::isfinite(x.template get<double>())) {
      throw PoseJsonError(key, "expected finite numbers (element " + std::to_string(i) + " is not)");
    }
    v[i] = x.template get<double>();
  }
  return v;
}

template <class Json>
core::Pose decode(const Json& j) {
  if (!j.is_object()) throw PoseJsonError("", "expected a pose object {translation_m, quaternion_xyzw}");
  const Eigen::Vector3d t = numbers<3>(j, "translation_m");
  const Eigen::Vector4d q = numbers<4>(j, "quaternion_xyzw");
  if (std::abs(q.norm() - 1.0) > 1e-3) {
    throw PoseJsonError("quaternion_xyzw", "quaternion must have unit norm (got norm " + std::to_string(q.norm()) + ")");
  }
  return core::pose_from_translation_quaternion(t, q);
}

}  // namespace

PoseJsonError::PoseJsonError(std::string key, const std::string& problem)
    : std::invalid_argument((key.empty() ? std::string("pose") : key) + ": " + problem),
      key_(std::move(key)),
      problem_(problem) {}

nlohmann::ordered_json pose_to_json(const core::Pose& pose, bool with_matrix) {
  const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(pose.linear());
  nlohmann::ordered_json j;
  j["translation_m"] = {pose.translation().x(), pose.translation().y(), pose.translation().z()};
  j["quaternion_xyzw"] = {q[0], q[1], q[2], q[3]};
  if (with_matrix) {
    nlohmann::ordered_json m = nlohmann::ordered_json::array();
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) m.push_back(pose.matrix()(r, c));
    }
    j["matrix"] = m;
  }
  return j;
}

core::Pose pose_from_json(const nlohmann::ordered_json& j) { return decode(j); }
core::Pose pose_from_json(const nlohmann::json& j) { return decode(j); }

}  // namespace handeye::io
