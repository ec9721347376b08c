#include "handeye/io/export.hpp"

#include <tinyxml2.h>
#include <yaml-cpp/yaml.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "handeye/core/rotation.hpp"

namespace handeye::io {

namespace {

constexpr double kDeg = M_PI / 180.0;

// Shortest text that reads back as the same double.
std::string num(double v) {
  char b[32];
  const auto r = std::to_chars(b, b + sizeof b, v);
  return std::string(b, r.ptr);
}

std::string fixed(double v, int decimals) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

// The covariance the exports carry, and whether it is the full one or only its diagonal.
struct Covariance {
  Eigen::Matrix<double, 6, 6> m = Eigen::Matrix<double, 6, 6>::Zero();
  bool full = false;
};

Covariance covariance_of(const StoredResult& r) {
  Covariance c;
  if (r.flange_T_camera_covariance) {
    c.m = *r.flange_T_camera_covariance;
    c.full = true;
    return c;
  }
  for (int a = 0; a < 3; ++a) {
    c.m(a, a) = r.stddev.translation_m[a] * r.stddev.translation_m[a];
    c.m(a + 3, a + 3) = std::pow(r.stddev.rotation_deg[a] * kDeg, 2);
  }
  return c;
}

std::string covariance_note(const Covariance& c) {
  return c.full ? "the full covariance of the refinement"
                : "diagonal only, from the standard deviations (this result does not record their correlations)";
}

// What the exports carry: the camera's mount, flange_T_camera (eye_in_hand) or base_T_camera
// (eye_to_hand), with its parent frame.
struct Mount {
  std::string name;    ///< setup.hpp's camera_mount_name
  std::string parent;  ///< the configured frame the camera hangs from (flange or base)
  std::string parent_kind;  ///< "flange" or "base", for the words
};

Mount camera_mount(const StoredResult& r, const ExportFrames& f) {
  const bool on_hand = r.setup == core::Setup::kEyeInHand;
  return {core::camera_mount_name(r.setup), on_hand ? f.flange : f.base, on_hand ? "flange" : "base"};
}

// One line: translation and rotation stddevs in mm and deg.
std::string stddev_line(const StoredResult& r, const Mount& m) {
  const Eigen::Vector3d t = r.stddev.translation_m * 1e3;
  const Eigen::Vector3d w = r.stddev.rotation_deg;
  return "standard deviations: translation x y z " + fixed(t.x(), 4) + " " + fixed(t.y(), 4) + " " + fixed(t.z(), 4) +
         " mm, rotation about " + m.parent_kind + " x y z " + fixed(w.x(), 5) + " " + fixed(w.y(), 5) + " " + fixed(w.z(), 5) + " deg";
}

void emit_seq(YAML::Emitter& e, const double* v, int n) {
  e << YAML::Flow << YAML::BeginSeq;
  for (int i = 0; i < n; ++i) e << v[i];
  e << YAML::EndSeq;
}

// An OpenCV matrix (!!opencv-matrix, rows, cols, dt d, data row-major).
template <typename M>
void emit_cv_matrix(YAML::Emitter& e, const std::string& key, const M& m) {
  std::vector<double> data;
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) data.push_back(m(r, c));
  e << YAML::Key << key << YAML::Value << YAML::SecondaryTag("opencv-matrix") << YAML::BeginMap;
  e << YAML::Key << "rows" << YAML::Value << static_cast<int>(m.rows());
  e << YAML::Key << "cols" << YAML::Value << static_cast<int>(m.cols());
  e << YAML::Key << "dt" << YAML::Value << "d";
  e << YAML::Key << "data" << YAML::Value;
  emit_seq(e, data.data(), static_cast<int>(data.size()));
  e << YAML::EndMap;
}

std::string emitted(const YAML::Emitter& e) {
  if (!e.good()) throw std::logic_error(std::string("export: YAML emitter: ") + e.GetLastError());
  return std::string(e.c_str()) + "\n";
}

}  // namespace

ExportFormat parse_export_format(const std::string& name) {
  if (name == "json") return ExportFormat::kJson;
  if (name == "ros") return ExportFormat::kRos;
  if (name == "urdf") return ExportFormat::kUrdf;
  if (name == "opencv") return ExportFormat::kOpenCv;
  throw std::invalid_argument("format \"" + name + "\": must be json, ros, urdf or opencv");
}

std::string default_export_name(ExportFormat format, core::Setup setup) {
  const std::string stem = core::camera_mount_name(setup);
  switch (format) {
    case ExportFormat::kJson: return stem + ".json";
    case ExportFormat::kRos: return stem + ".yaml";
    case ExportFormat::kUrdf: return stem + ".urdf";
    case ExportFormat::kOpenCv: return stem + "_opencv.yaml";
  }
  return stem;
}

std::string frame_name_problem(const std::string& name) {
  if (name.empty()) return "must not be empty";
  if (name.size() > 100) return "must be at most 100 characters";
  if (name[0] == '/') return "must not start with '/'";
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
                    c == '.' || c == '/';
    if (!ok) return "may hold only letters, digits, '_', '-', '.' and '/'";
  }
  return {};
}

std::string to_ros_yaml(const StoredResult& r, const ExportFrames& f) {
  const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(r.flange_T_camera.linear());
  const Eigen::Vector3d t = r.flange_T_camera.translation();
  const Covariance cov = covariance_of(r);
  const Mount m = camera_mount(r, f);
  YAML::Emitter e;
  e.SetDoublePrecision(15);
  // easy_handeye's transformation goes from robot_effector_frame (eye on hand) or robot_base_frame
  // (eye on base) to tracking_base_frame, the camera.
  e << YAML::Comment(m.name + " from handeye (" + r.file + "): the camera frame \"" + f.camera + "\" in the " + m.parent_kind +
                     " frame \"" + m.parent + "\"");
  e << YAML::BeginMap;
  e << YAML::Key << "parameters" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "eye_on_hand" << YAML::Value << (r.setup == core::Setup::kEyeInHand);
  e << YAML::Key << "robot_base_frame" << YAML::Value << f.base;
  e << YAML::Key << "robot_effector_frame" << YAML::Value << f.flange;
  e << YAML::Key << "tracking_base_frame" << YAML::Value << f.camera;
  e << YAML::Key << "tracking_marker_frame" << YAML::Value << f.mask;
  e << YAML::EndMap;
  e << YAML::Key << "transformation" << YAML::Value << YAML::BeginMap;
  const char* keys[7] = {"x", "y", "z", "qx", "qy", "qz", "qw"};
  const double values[7] = {t.x(), t.y(), t.z(), q[0], q[1], q[2], q[3]};
  for (int i = 0; i < 7; ++i) e << YAML::Key << keys[i] << YAML::Value << values[i];
  e << YAML::EndMap;
  e << YAML::Newline << YAML::Comment("Row-major 6 x 6 over x, y, z (m) and rotation about the " + m.parent_kind +
                                      " x, y, z axes (rad), as geometry_msgs/PoseWithCovariance: " + covariance_note(cov));
  e << YAML::Key << "covariance" << YAML::Value;
  emit_seq(e, cov.m.data(), 36);  // symmetric: column-major storage reads the same row-major
  e << YAML::Key << "stddev" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "translation_m" << YAML::Value;
  emit_seq(e, r.stddev.translation_m.data(), 3);
  e << YAML::Key << "rotation_deg" << YAML::Value;
  emit_seq(e, r.stddev.rotation_deg.data(), 3);
  e << YAML::EndMap;
  e << YAML::EndMap;
  return emitted(e);
}

std::string to_urdf(const StoredResult& r, const ExportFrames& f) {
  const Eigen::Vector3d rpy = core::matrix_to_euler(r.flange_T_camera.linear(), core::kFixedXYZ);
  const Eigen::Vector3d t = r.flange_T_camera.translation();
  const Mount m = camera_mount(r, f);
  tinyxml2::XMLDocument doc;
  doc.InsertEndChild(doc.NewDeclaration());
  const std::string where = r.setup == core::Setup::kEyeInHand ? "the robot's description" : "the cell's description (the camera is fixed to the robot's base frame)";
  const std::string note = " " + m.name + " from handeye (" + r.file + "). Copy the camera link and the joint into " + where + ". " +
                           stddev_line(r, m) + " (1 sigma; URDF has no place for them). ";
  std::string comment = note;  // "--" may not appear in an XML comment
  for (std::size_t i = comment.find("--"); i != std::string::npos; i = comment.find("--", i)) comment.replace(i, 2, "- ");
  doc.InsertEndChild(doc.NewComment(comment.c_str()));
  tinyxml2::XMLElement* robot = doc.NewElement("robot");
  robot->SetAttribute("name", ("handeye_" + m.parent + "_T_" + f.camera).c_str());
  doc.InsertEndChild(robot);
  for (const std::string* link : {&m.parent, &f.camera}) {
    tinyxml2::XMLElement* l = doc.NewElement("link");
    l->SetAttribute("name", link->c_str());
    robot->InsertEndChild(l);
  }
  tinyxml2::XMLElement* joint = doc.NewElement("joint");
  joint->SetAttribute("name", (m.parent + "_to_" + f.camera).c_str());
  joint->SetAttribute("type", "fixed");
  robot->InsertEndChild(joint);
  tinyxml2::XMLElement* parent = doc.NewElement("parent");
  parent->SetAttribute("link", m.parent.c_str());
  joint->InsertEndChild(parent);
  tinyxml2::XMLElement* child = doc.NewElement("child");
  child->SetAttribute("link", f.camera.c_str());
  joint->InsertEndChild(child);
  tinyxml2::XMLElement* origin = doc.NewElement("origin");
  origin->SetAttribute("xyz", (num(t.x()) + " " + num(t.y()) + " " + num(t.z())).c_str());
  origin->SetAttribute("rpy", (num(rpy[0]) + " " + num(rpy[1]) + " " + num(rpy[2])).c_str());
  joint->InsertEndChild(origin);
  tinyxml2::XMLPrinter printer;
  doc.Print(&printer);
  return printer.CStr();
}

std::string to_opencv_yaml(const StoredResult& r, const ExportFrames& f) {
  const Covariance cov = covariance_of(r);
  const Mount m = camera_mount(r, f);
  const core::CameraModel& cam = r.camera;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = cam.focal_length_px * cam.aspect();
  K(1, 1) = cam.focal_length_px;
  K(0, 2) = cam.principal_point_px.x();
  K(1, 2) = cam.principal_point_px.y();
  Eigen::Matrix<double, 1, 5> dist;
  dist << cam.k1, cam.k2, 0.0, 0.0, 0.0;
  YAML::Emitter e;
  e.SetDoublePrecision(15);
  e << YAML::BeginDoc;
  e << YAML::Comment(m.name + " from handeye (" + r.file + "): the camera frame \"" + f.camera + "\" in the " + m.parent_kind +
                     " frame \"" + m.parent + "\"; the intrinsics it was solved with");
  e << YAML::BeginMap;
  e << YAML::Key << "setup" << YAML::Value << core::to_string(r.setup);
  e << YAML::Key << m.parent_kind + "_frame" << YAML::Value << m.parent;
  e << YAML::Key << "camera_frame" << YAML::Value << f.camera;
  emit_cv_matrix(e, m.name, r.flange_T_camera.matrix());
  emit_cv_matrix(e, "camera_matrix", K);
  emit_cv_matrix(e, "dist_coeffs", dist);
  if (r.image_width_px > 0 && r.image_height_px > 0) {
    e << YAML::Key << "image_width" << YAML::Value << r.image_width_px;
    e << YAML::Key << "image_height" << YAML::Value << r.image_height_px;
  } else {
    e << YAML::Newline << YAML::Comment("image size: not recorded in this result");
  }
  e << YAML::Newline << YAML::Comment("Covariance of " + m.name + ", row-major 6 x 6 over x, y, z (m) and rotation about the " +
                                      m.parent_kind + " x, y, z axes (rad): " + covariance_note(cov));
  emit_cv_matrix(e, m.name + "_covariance", cov.m);
  emit_cv_matrix(e, "stddev_translation_m", Eigen::Matrix<double, 3, 1>(r.stddev.translation_m));
  emit_cv_matrix(e, "stddev_rotation_deg", Eigen::Matrix<double, 3, 1>(r.stddev.rotation_deg));
  e << YAML::Key << "stddev_focal_length_px" << YAML::Value << r.stddev.focal_length_px;
  e << YAML::EndMap;
  // FileStorage recognises YAML by its first line: the directive it writes itself.
  return "%YAML:1.0\n" + emitted(e);
}

std::string export_result(const std::string& result_json, const std::string& file, ExportFormat format,
                          const ExportFrames& frames) {
  const StoredResult r = parse_result(result_json, file);  // every format: a file that is not a result is refused
  switch (format) {
    case ExportFormat::kRos: return to_ros_yaml(r, frames);
    case ExportFormat::kUrdf: return to_urdf(r, frames);
    case ExportFormat::kOpenCv: return to_opencv_yaml(r, frames);
    case ExportFormat::kJson: break;
  }
  return result_json;
}

}  // namespace handeye::io
