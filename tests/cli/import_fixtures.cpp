#include "import_fixtures.hpp"

#include <opencv2/core.hpp>
#include <unistd.h>

#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>

#include "handeye/core/calibrate.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/image.hpp"

namespace fixtures {

using namespace handeye;
using cli::importer::AngleUnit;
using cli::importer::LengthUnit;
using cli::importer::PoseDirection;
using cli::importer::RotationForm;

namespace {

void write_text(const fs::path& file, const std::string& text) {
  std::ofstream out(file, std::ios::binary);
  out << text;
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

std::string num(double v) {
  std::ostringstream s;
  s << std::setprecision(17) << v;
  return s.str();
}

std::string list(const std::vector<double>& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + num(v[i]);
  return s + "]";
}

std::string list3(const Eigen::Vector3d& v) { return list({v.x(), v.y(), v.z()}); }

std::vector<double> rows_of(const Eigen::Matrix4d& M) {
  std::vector<double> v;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) v.push_back(M(r, c));
  return v;
}

}  // namespace

namespace {
// Every directory fresh_dir made, removed when the test program ends.
struct Made {
  std::vector<fs::path> dirs;
  ~Made() {
    std::error_code ec;
    for (const auto& d : dirs) fs::remove_all(d, ec);
  }
};
Made& made() {
  static Made m;
  return m;
}
}  // namespace

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_import_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  made().dirs.push_back(d);
  return d;
}

Encoded encode(const Pose& base_T_flange, const Convention& c) {
  const Pose P = c.direction == PoseDirection::kBaseTFlange ? base_T_flange : Pose(base_T_flange.inverse());
  Encoded e;
  e.translation = P.translation() / (c.length == LengthUnit::kMillimetres ? 1e-3 : 1.0);
  const Eigen::Matrix3d R = P.linear();
  const double unit = c.angle == AngleUnit::kDegrees ? 180.0 / M_PI : 1.0;
  switch (c.rotation) {
    case RotationForm::kMatrix:
      e.rotation = {R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2)};
      break;
    case RotationForm::kMatrixTransposed:
      e.rotation = {R(0, 0), R(1, 0), R(2, 0), R(0, 1), R(1, 1), R(2, 1), R(0, 2), R(1, 2), R(2, 2)};
      break;
    case RotationForm::kRotationVector: {
      const Eigen::Vector3d w = core::matrix_to_rotation_vector(R) * unit;
      e.rotation = {w.x(), w.y(), w.z()};
      break;
    }
    case RotationForm::kEuler: {
      const Eigen::Vector3d a = core::matrix_to_euler(R, c.euler) * unit;
      e.rotation = {a.x(), a.y(), a.z()};
      break;
    }
    case RotationForm::kQuaternionXyzw: {
      const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(R);
      e.rotation = {q[0], q[1], q[2], q[3]};
      break;
    }
    case RotationForm::kQuaternionWxyz: {
      const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(R);
      e.rotation = {q[3], q[0], q[1], q[2]};
      break;
    }
  }
  return e;
}

core::SyntheticSceneOptions realistic_options(core::SyntheticSceneOptions::Plan plan, int views, std::uint64_t seed) {
  core::SyntheticSceneOptions o;
  o.plan = plan;
  o.num_views = views;
  o.seed = seed;
  o.mask_pose_taught = false;
  o.pixel_noise_px = 0.3;
  o.flange_translation_noise_m = 0.05e-3;
  o.flange_rotation_noise_deg = 0.005;
  o.camera.principal_point_px = {(o.image_width_px - 1) / 2.0 + 5.0, (o.image_height_px - 1) / 2.0 - 3.0};
  o.camera.k1 = -0.03;
  return o;
}

Pose estimated_camera_T_mask(const core::SyntheticScene& s, std::size_t k) {
  return core::single_view_pose(s.problem.views.at(k), s.problem.mask, s.true_camera, true).mask_T_camera.inverse();
}

std::string points_json(const core::View& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.points.size(); ++i) {
    const auto& p = v.points[i];
    s += (i ? ", " : "") + std::string("{\"row\": ") + std::to_string(p.row) + ", \"col\": " + std::to_string(p.col) +
         ", \"px\": [" + num(p.px.x()) + ", " + num(p.px.y()) + "]}";
  }
  return s + "]";
}

void write_opencv_json(const fs::path& file, const core::SyntheticScene& s, const Convention& c, int w, int h) {
  std::string R = "[", t = "[", pts = "[";
  for (std::size_t k = 0; k < s.problem.views.size(); ++k) {
    const Encoded e = encode(s.problem.views[k].base_T_flange, c);
    R += (k ? ",\n  " : "") + list(e.rotation);
    t += (k ? ",\n  " : "") + list3(e.translation);
    pts += (k ? ",\n  " : "") + points_json(s.problem.views[k]);
  }
  write_text(file, "{\n \"image_width\": " + std::to_string(w) + ", \"image_height\": " + std::to_string(h) +
                       ",\n \"R_gripper2base\": " + R + "],\n \"t_gripper2base\": " + t + "],\n \"image_points\": " + pts +
                       "]\n}\n");
}

void write_opencv_storage(const fs::path& file, const core::SyntheticScene& s, const Convention& c, int w, int h) {
  cv::FileStorage fs(file.string(), cv::FileStorage::WRITE);
  fs << "image_width" << w << "image_height" << h;
  const auto& cam = s.true_camera;
  const cv::Mat K = (cv::Mat_<double>(3, 3) << cam.focal_length_px, 0, cam.principal_point_px.x(), 0, cam.focal_length_px,
                     cam.principal_point_px.y(), 0, 0, 1);
  fs << "camera_matrix" << K;
  fs << "R_gripper2base" << "[";
  for (const auto& v : s.problem.views) {
    const Encoded e = encode(v.base_T_flange, c);
    const int rows = e.rotation.size() == 9 ? 3 : static_cast<int>(e.rotation.size());
    const int cols = e.rotation.size() == 9 ? 3 : 1;
    fs << cv::Mat(rows, cols, CV_64F, const_cast<double*>(e.rotation.data())).clone();
  }
  fs << "]" << "t_gripper2base" << "[";
  for (const auto& v : s.problem.views) {
    Encoded e = encode(v.base_T_flange, c);
    fs << cv::Mat(3, 1, CV_64F, e.translation.data()).clone();
  }
  fs << "]" << "image_points" << "[";
  for (const auto& v : s.problem.views) {
    cv::Mat m(static_cast<int>(v.points.size()), 1, CV_64FC2);
    for (std::size_t i = 0; i < v.points.size(); ++i) {
      if (v.points[i].row * s.problem.mask.cols + v.points[i].col != static_cast<int>(i)) {
        throw std::runtime_error("write_opencv_storage needs every point of every view");
      }
      m.at<cv::Vec2d>(static_cast<int>(i)) = cv::Vec2d(v.points[i].px.x(), v.points[i].px.y());
    }
    fs << m;
  }
  fs << "]";
}

void write_opencv_yaml_records(const fs::path& file, const core::SyntheticScene& s, const Convention& c) {
  std::string y = "# per-view records\nsamples:\n";
  for (const auto& v : s.problem.views) {
    const Encoded e = encode(v.base_T_flange, c);
    std::vector<double> pose = {e.translation.x(), e.translation.y(), e.translation.z()};
    pose.insert(pose.end(), e.rotation.begin(), e.rotation.end());
    y += "  - robot_pose: " + list(pose) + "\n    points: " + points_json(v) + "\n";
  }
  write_text(file, y);
}

void write_opencv_target_poses(const fs::path& file, const core::SyntheticScene& s, const Convention& c, double scale) {
  std::string R = "[", t = "[", Rc = "[", tc = "[";
  for (std::size_t k = 0; k < s.problem.views.size(); ++k) {
    const Encoded e = encode(s.problem.views[k].base_T_flange, c);
    const Pose cTm = estimated_camera_T_mask(s, k);
    const Eigen::Vector3d w = core::matrix_to_rotation_vector(cTm.linear());
    R += (k ? ",\n  " : "") + list(e.rotation);
    t += (k ? ",\n  " : "") + list3(e.translation);
    Rc += (k ? ",\n  " : "") + list3(w);
    tc += (k ? ",\n  " : "") + list3(cTm.translation() * scale);
  }
  write_text(file, "{\"R_gripper2base\": " + R + "],\n \"t_gripper2base\": " + t + "],\n \"R_target2cam\": " + Rc +
                       "],\n \"t_target2cam\": " + tc + "]}\n");
}

void write_easy_handeye2(const fs::path& file, const core::SyntheticScene& s, const std::string& type) {
  auto transform = [](const Pose& P, const std::string& indent) {
    const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(P.linear());
    const Eigen::Vector3d t = P.translation();
    return indent + "translation:\n" + indent + "  x: " + num(t.x()) + "\n" + indent + "  y: " + num(t.y()) + "\n" + indent +
           "  z: " + num(t.z()) + "\n" + indent + "rotation:\n" + indent + "  x: " + num(q[0]) + "\n" + indent + "  y: " +
           num(q[1]) + "\n" + indent + "  z: " + num(q[2]) + "\n" + indent + "  w: " + num(q[3]) + "\n";
  };
  std::string y = "parameters:\n  name: cell\n  calibration_type: " + (type.empty() ? std::string("''") : type) +
                  "\n  robot_base_frame: base_link\n  robot_effector_frame: tool0\n  tracking_base_frame: camera_color_optical_frame\n"
                  "  tracking_marker_frame: board\n  freehand_robot_movement: true\n  move_group_namespace: /\n  move_group: manipulator\nsamples:\n";
  for (std::size_t k = 0; k < s.problem.views.size(); ++k) {
    const Pose robot = type == "eye_on_base" ? Pose(s.problem.views[k].base_T_flange.inverse()) : s.problem.views[k].base_T_flange;
    y += "- robot:\n" + transform(robot, "    ") + "  tracking:\n" + transform(estimated_camera_T_mask(s, k), "    ");
  }
  write_text(file, y);
}

void write_moveit(const fs::path& file, const std::vector<Pose>& eff, const std::vector<Pose>& obj) {
  std::string y;
  for (std::size_t k = 0; k < eff.size(); ++k) {
    y += "- effector_wrt_world:\n";
    for (double v : rows_of(eff[k].matrix())) y += "    - " + num(v) + "\n";
    y += "  object_wrt_sensor:\n";
    for (double v : rows_of(obj[k].matrix())) y += "    - " + num(v) + "\n";
  }
  write_text(file, y);
}

void write_visp_pose(const fs::path& file, const Pose& p) {
  const Eigen::Vector3d t = p.translation(), w = core::matrix_to_rotation_vector(p.linear());
  std::string y = "rows: 6\ncols: 1\ndata: \n";
  for (double v : {t.x(), t.y(), t.z(), w.x(), w.y(), w.z()}) y += "  - [" + num(v) + "]\n";
  write_text(file, y);
}

core::SyntheticSceneOptions image_scene_options(int views, std::uint64_t seed) {
  core::SyntheticSceneOptions o;
  o.plan = core::SyntheticSceneOptions::Plan::kTiltedViews;
  o.num_views = views;
  o.seed = seed;
  o.mask = {core::MaskType::kDotGrid, 7, 9, 0.02};
  o.image_width_px = 800;
  o.image_height_px = 600;
  o.camera.focal_length_px = 900.0;
  o.camera.principal_point_px = {399.5 + 4.0, 299.5 - 3.0};
  o.camera.k1 = -0.03;
  o.standoff_m = 0.40;
  o.max_tilt_deg = 30.0;
  o.min_visible_fraction = 1.0;
  o.mask_pose_taught = false;
  o.pixel_noise_px = 0.0;  // the renderer's noise and the detector make the pixel error
  o.flange_translation_noise_m = 0.05e-3;
  o.flange_rotation_noise_deg = 0.005;
  return o;
}

std::vector<fs::path> render_views(const core::SyntheticScene& s, int w, int h, const fs::path& dir,
                                   const std::function<std::string(std::size_t)>& name) {
  sim::RenderSettings r;
  r.width_px = w;
  r.height_px = h;
  const auto& cam = s.true_camera;
  r.intrinsics = {cam.focal_length_px, cam.focal_length_px, cam.principal_point_px.x(), cam.principal_point_px.y(), cam.k1, cam.k2};
  r.mask = vision::MaskSpec{vision::MaskType::kModifiedCircleGrid, s.problem.mask.rows, s.problem.mask.cols,
                            s.problem.mask.pitch_m, 0.008, 0.013, vision::Polarity::kAuto};
  r.noise_sigma_grey = 2.0;
  r.blur_sigma_px = 0.6;
  r.supersampling = 4;
  std::vector<fs::path> out;
  for (std::size_t k = 0; k < s.true_base_T_flange.size(); ++k) {
    const Pose camera_T_mask = (s.true_base_T_flange[k] * s.true_flange_T_camera).inverse() * s.true_base_T_mask;
    r.seed = 100 + k;
    const sim::RenderResult img = sim::render_mask(r, camera_T_mask);
    out.push_back(dir / name(k));
    vision::save_png(img.image, out.back());
  }
  return out;
}

}  // namespace fixtures
