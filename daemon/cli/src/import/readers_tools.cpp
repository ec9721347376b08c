// Readers of the sample files hand-eye tools save: easy_handeye2's .samples YAML, MoveIt
// Calibration's samples YAML, ViSP's pose_fPe_N.yaml / pose_cPo_N.yaml / image-N.png directory;
// and read_samples, which picks the reader.
#include <map>

#include "reader_util.hpp"

namespace handeye::cli::importer {

namespace {

// geometry_msgs/Transform: translation {x, y, z} (m), rotation {x, y, z, w}.
RawPose ros_transform(const DocNode& t) {
  RawPose p;
  p.origin = origin_of(t);
  const DocNode& tr = t.at("translation");
  const DocNode& rot = t.at("rotation");
  p.translation = Eigen::Vector3d(tr.at("x").number(), tr.at("y").number(), tr.at("z").number());
  p.rotation = {rot.at("x").number(), rot.at("y").number(), rot.at("z").number(), rot.at("w").number()};
  check_raw_pose(p);
  return p;
}

core::Pose ros_camera_pose(const DocNode& t) {
  Convention c;
  c.rotation = RotationForm::kQuaternionXyzw;
  return apply_convention(ros_transform(t), c);
}

void easy_handeye2_setup(const DocNode& root, Samples& s) {
  const DocNode* params = root.find("parameters");
  const DocNode* type = params ? params->find("calibration_type") : nullptr;
  const DocNode* on_hand = params ? params->find("eye_on_hand") : nullptr;
  std::string setup = type && type->is_scalar() ? type->scalar : "";
  if (setup.empty() && on_hand && on_hand->is_scalar()) setup = on_hand->scalar == "true" ? "eye_in_hand" : "eye_on_base";
  if (setup == "eye_on_base") {
    // The camera fixed in the cell: its sampler looks the robot up the other way round
    // (robot_effector_frame -> robot_base_frame), the inverse of the flange pose.
    s.setup = core::Setup::kEyeToHand;
    s.stated.direction = PoseDirection::kFlangeTBase;
    s.stated_why.push_back("easy_handeye2 eye_on_base: the camera is fixed in the cell (setup eye_to_hand); robot is "
                           "robot_effector_frame -> robot_base_frame (flange_T_base)");
  } else if (setup == "eye_in_hand") {
    s.setup = core::Setup::kEyeInHand;
    s.stated.direction = PoseDirection::kBaseTFlange;
    s.stated_why.push_back("easy_handeye2 eye_in_hand: robot is robot_base_frame -> robot_effector_frame (base_T_flange)");
  } else if (!setup.empty()) {
    type->fail("unknown calibration_type \"" + setup + "\" (eye_in_hand or eye_on_base)");
  } else {
    s.notes.push_back("parameters.calibration_type is empty: the robot poses' direction is detected");
  }
}

std::map<long, std::filesystem::path> numbered(const std::filesystem::path& dir, const std::string& prefix,
                                               bool images) {
  std::map<long, std::filesystem::path> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (!e.is_regular_file(ec) || name.rfind(prefix, 0) != 0) continue;
    if (images ? !is_image_file(e.path()) : e.path().extension() != ".yaml") continue;
    const std::string rest = e.path().stem().string().substr(prefix.size());
    if (rest.empty() || rest.find_first_not_of("0123456789") != std::string::npos || rest.size() > 9) continue;
    out[std::stol(rest)] = e.path();
  }
  if (ec) throw UnreadableInput(dir.string() + ": cannot be listed (" + ec.message() + ")");
  return out;
}

// vpPoseVector YAML: rows 6, cols 1, data: tx ty tz (m), theta-u (rad).
std::vector<double> visp_pose_vector(const std::filesystem::path& file) {
  const DocNode root = load_document(file);
  const auto shape = root.matrix_shape();
  const std::vector<double> v = root.numbers();
  if (!shape || shape->first * shape->second != 6 || v.size() != 6) {
    root.fail("expected a vpPoseVector (rows: 6, cols: 1, data: tx ty tz tux tuy tuz)");
  }
  return v;
}

}  // namespace

Samples read_easy_handeye2(const std::filesystem::path& file, const ReaderOptions&) {
  const DocNode root = load_document(file);
  Samples s;
  easy_handeye2_setup(root, s);
  s.stated.rotation = RotationForm::kQuaternionXyzw;
  s.stated.length = LengthUnit::kMetres;
  s.stated_why.push_back("geometry_msgs/Transform: quaternion x y z w, metres");
  for (const DocNode& sample : root.at("samples").sequence()) {
    SampleView v;
    v.robot = ros_transform(sample.at("robot"));
    v.seen.camera_T_target = ros_camera_pose(sample.at("tracking"));
    v.label = sample.path;
    s.views.push_back(std::move(v));
  }
  if (s.views.empty()) root.at("samples").fail("no samples");
  return s;
}

Samples read_moveit(const std::filesystem::path& file, const ReaderOptions&) {
  const DocNode root = load_document(file);
  Samples s;
  s.stated.rotation = RotationForm::kMatrix;
  s.stated.length = LengthUnit::kMetres;
  s.stated.direction = PoseDirection::kBaseTFlange;
  s.stated_why.push_back("MoveIt Calibration: 4 x 4 row by row, metres, effector_wrt_world = base_T_eef, "
                         "object_wrt_sensor = sensor_T_object");
  for (const DocNode& sample : root.sequence()) {
    const DocNode& eff = sample.at("effector_wrt_world");
    const DocNode& obj = sample.at("object_wrt_sensor");
    if (eff.numbers().size() != 16) eff.fail("expected 16 numbers (a 4 x 4 matrix row by row)");
    if (obj.numbers().size() != 16) obj.fail("expected 16 numbers (a 4 x 4 matrix row by row)");
    SampleView v;
    v.robot = raw_pose_from_numbers(eff.numbers(), true, origin_of(eff));
    v.seen.camera_T_target = camera_pose_from_matrix(obj);
    v.label = sample.path;
    s.views.push_back(std::move(v));
  }
  if (s.views.empty()) root.fail("no samples");
  return s;
}

Samples read_visp(const std::filesystem::path& dir, const ReaderOptions&) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) throw UnreadableInput(dir.string() + ": not a directory");
  const auto fPe = numbered(dir, "pose_fPe_", false);
  const auto cPo = numbered(dir, "pose_cPo_", false);
  const auto images = numbered(dir, "image-", true);
  if (fPe.empty()) throw io::InputError(dir.string(), "", "no pose_fPe_N.yaml files");
  Samples s;
  s.stated.rotation = RotationForm::kRotationVector;
  s.stated.angle = AngleUnit::kRadians;
  s.stated.length = LengthUnit::kMetres;
  s.stated.direction = PoseDirection::kBaseTFlange;
  s.stated_why.push_back("ViSP vpPoseVector fPe: translation in m, theta-u in rad, the end-effector in the robot frame");
  for (const auto& [n, file] : fPe) {
    SampleView v;
    const std::vector<double> p = visp_pose_vector(file);
    v.robot.origin = {file.string(), "data"};
    v.robot.translation = Eigen::Vector3d(p[0], p[1], p[2]);
    v.robot.rotation = {p[3], p[4], p[5]};
    check_raw_pose(v.robot);
    if (images.count(n)) {
      v.seen.image = images.at(n);
    } else if (cPo.count(n)) {
      const std::vector<double> c = visp_pose_vector(cPo.at(n));
      v.seen.camera_T_target = core::pose_from_translation_rotvec(Eigen::Vector3d(c[0], c[1], c[2]), Eigen::Vector3d(c[3], c[4], c[5]));
    } else {
      s.notes.push_back(file.filename().string() + ": skipped (neither image-" + std::to_string(n) + ".png nor pose_cPo_" +
                        std::to_string(n) + ".yaml)");
      continue;
    }
    v.label = file.filename().string();
    s.views.push_back(std::move(v));
  }
  if (s.views.empty()) throw io::InputError(dir.string(), "", "no pose_fPe_N.yaml with an image-N image or a pose_cPo_N.yaml");
  return s;
}

Samples read_samples(SampleFormat format, const std::filesystem::path& source, const ReaderOptions& o) {
  switch (format) {
    case SampleFormat::kOpenCv: return read_opencv(source, o);
    case SampleFormat::kMatrices: return read_matrices(source, o);
    case SampleFormat::kCsv: return read_csv(source, o);
    case SampleFormat::kEasyHandeye2: return read_easy_handeye2(source, o);
    case SampleFormat::kMoveIt: return read_moveit(source, o);
    case SampleFormat::kVisp: return read_visp(source, o);
  }
  return {};
}

}  // namespace handeye::cli::importer
