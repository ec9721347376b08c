// The pose JSON codec (io/pose_json.hpp): the layout written by hand, round trips over random
// poses (and the singular rotations: identity, 180 degrees), and every malformed member named.
#include "handeye/io/pose_json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "handeye/core/rotation.hpp"

namespace {

using namespace handeye;
using nlohmann::json;
using nlohmann::ordered_json;

core::Pose random_pose(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  const Eigen::Vector3d t(n(rng), n(rng), n(rng));
  const Eigen::Vector3d w = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized() *
                            std::uniform_real_distribution<double>(0.0, M_PI)(rng);
  return core::pose_from_translation_rotvec(t, w);
}

TEST(PoseJson, WritesTranslationAndQuaternionInThatOrder) {
  // 90 degrees about z, at (0.1, -0.2, 0.3) m: q = (0, 0, sin 45, cos 45).
  const core::Pose p = core::pose_from_translation_rotvec({0.1, -0.2, 0.3}, {0, 0, M_PI / 2});
  const ordered_json j = io::pose_to_json(p);
  ASSERT_EQ(j.size(), 2u);
  EXPECT_EQ(j.begin().key(), "translation_m");
  EXPECT_EQ((std::next(j.begin())).key(), "quaternion_xyzw");
  const std::vector<double> t = j["translation_m"], q = j["quaternion_xyzw"];
  ASSERT_EQ(t.size(), 3u);
  ASSERT_EQ(q.size(), 4u);
  EXPECT_NEAR(t[0], 0.1, 1e-15);
  EXPECT_NEAR(t[1], -0.2, 1e-15);
  EXPECT_NEAR(t[2], 0.3, 1e-15);
  const double h = std::sqrt(0.5);
  // A quaternion and its negative are the same rotation: compare up to sign.
  const double sign = q[3] < 0 ? -1.0 : 1.0;
  EXPECT_NEAR(sign * q[0], 0.0, 1e-12);
  EXPECT_NEAR(sign * q[1], 0.0, 1e-12);
  EXPECT_NEAR(sign * q[2], h, 1e-12);
  EXPECT_NEAR(sign * q[3], h, 1e-12);
}

TEST(PoseJson, MatrixIsTheHomogeneousMatrixRowByRow) {
  const core::Pose p = core::pose_from_translation_rotvec({1, 2, 3}, {0, 0, M_PI / 2});
  const ordered_json j = io::pose_to_json(p, true);
  const std::vector<double> m = j.at("matrix");
  ASSERT_EQ(m.size(), 16u);
  // Row 0 of a 90-degree turn about z is (0, -1, 0 | tx).
  EXPECT_NEAR(m[0], 0.0, 1e-12);
  EXPECT_NEAR(m[1], -1.0, 1e-12);
  EXPECT_NEAR(m[2], 0.0, 1e-12);
  EXPECT_NEAR(m[3], 1.0, 1e-15);
  EXPECT_NEAR(m[7], 2.0, 1e-15);
  EXPECT_NEAR(m[11], 3.0, 1e-15);
  EXPECT_EQ(m[12], 0.0);
  EXPECT_EQ(m[15], 1.0);
}

TEST(PoseJson, ReadsBackWhatItWritesInBothJsonTypes) {
  std::mt19937 rng(20261215);  // fixed seed
  std::vector<core::Pose> poses{core::Pose::Identity(),
                                core::pose_from_translation_rotvec({0, 0, 0}, {M_PI, 0, 0}),
                                core::pose_from_translation_rotvec({0.5, 0, 0}, {0, M_PI, 0})};
  for (int k = 0; k < 200; ++k) poses.push_back(random_pose(rng));
  for (const core::Pose& p : poses) {
    const ordered_json o = io::pose_to_json(p, true);
    const json u = o;  // the service's answers are nlohmann::json
    for (const core::Pose& back : {io::pose_from_json(o), io::pose_from_json(u)}) {
      EXPECT_LT((back.translation() - p.translation()).norm(), 1e-12);
      EXPECT_LT(core::rotation_error_deg(back, p), 1e-9);
    }
  }
}

TEST(PoseJson, NamesTheMemberThatIsWrong) {
  struct Case {
    json j;
    std::string key;
    std::string says;
  };
  const std::vector<Case> cases{
      {json::array(), "", "expected a pose object"},
      {json{{"quaternion_xyzw", {0, 0, 0, 1}}}, "translation_m", "missing"},
      {json{{"translation_m", {0, 0, 0}}}, "quaternion_xyzw", "missing"},
      {json{{"translation_m", {0, 0}}, {"quaternion_xyzw", {0, 0, 0, 1}}}, "translation_m", "array of 3 numbers"},
      {json{{"translation_m", {0, "x", 0}}, {"quaternion_xyzw", {0, 0, 0, 1}}}, "translation_m", "element 1"},
      {json{{"translation_m", {0, 0, 0}}, {"quaternion_xyzw", {0, 0, 1}}}, "quaternion_xyzw", "array of 4 numbers"},
      {json{{"translation_m", {0, 0, 0}}, {"quaternion_xyzw", {0, 0, 0, 2}}}, "quaternion_xyzw", "unit norm (got norm 2"},
      {json{{"translation_m", {0, 0, 0}}, {"quaternion_xyzw", {0, 0, 0, 0}}}, "quaternion_xyzw", "unit norm (got norm 0"},
  };
  for (const Case& c : cases) {
    try {
      (void)io::pose_from_json(c.j);
      ADD_FAILURE() << "accepted " << c.j.dump();
    } catch (const io::PoseJsonError& e) {
      EXPECT_EQ(e.key(), c.key) << c.j.dump();
      EXPECT_NE(e.problem().find(c.says), std::string::npos) << e.problem();
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
    }
  }
  // A NaN cannot be written as JSON text, but a JSON value built in code can hold one.
  const json nan{{"translation_m", {0.0, std::nan(""), 0.0}}, {"quaternion_xyzw", {0, 0, 0, 1}}};
  EXPECT_THROW((void)io::pose_from_json(nan), io::PoseJsonError);
}

}  // namespace
