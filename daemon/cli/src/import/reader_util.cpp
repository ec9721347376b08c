#include "reader_util.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>

#include "handeye/core/rotation.hpp"

namespace handeye::cli::importer {

namespace {

bool near(double a, double b) { return std::abs(a - b) < 1e-4; }

std::string count_text(std::size_t n) { return std::to_string(n) + (n == 1 ? " number" : " numbers"); }

// Natural order: digit runs compare as numbers.
bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) && std::isdigit(static_cast<unsigned char>(b[j]))) {
      std::size_t i2 = i, j2 = j;
      while (i2 < a.size() && std::isdigit(static_cast<unsigned char>(a[i2]))) ++i2;
      while (j2 < b.size() && std::isdigit(static_cast<unsigned char>(b[j2]))) ++j2;
      const std::string na = a.substr(i, i2 - i), nb = b.substr(j, j2 - j);
      const std::string ta = na.substr(std::min(na.find_first_not_of('0'), na.size()));
      const std::string tb = nb.substr(std::min(nb.find_first_not_of('0'), nb.size()));
      if (ta.size() != tb.size()) return ta.size() < tb.size();
      if (ta != tb) return ta < tb;
      i = i2;
      j = j2;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

}  // namespace

Origin origin_of(const DocNode& n) { return {n.file, n.where()}; }

RawPose raw_pose_from_rt(const DocNode& rotation, const DocNode& translation) {
  RawPose p;
  p.origin = origin_of(rotation);
  const std::vector<double> t = translation.numbers();
  if (t.size() != 3) translation.fail("expected a translation of 3 numbers, got " + count_text(t.size()));
  p.translation = Eigen::Vector3d(t[0], t[1], t[2]);
  p.rotation = rotation.numbers();
  if (p.rotation.size() != 3 && p.rotation.size() != 4 && p.rotation.size() != 9) {
    rotation.fail("expected a rotation: a 3 x 3 matrix, 3 numbers (rotation vector or Euler angles) or a quaternion (4), got " +
                  count_text(p.rotation.size()));
  }
  const auto shape = rotation.matrix_shape();
  p.rows_known = p.rotation.size() == 9 && shape && shape->first == 3 && shape->second == 3;
  check_raw_pose(p);
  return p;
}

RawPose raw_pose_from_numbers(const std::vector<double>& v, bool rows_known, const Origin& origin) {
  RawPose p;
  p.origin = origin;
  auto fail = [&](const std::string& problem) {
    throw io::InputError(origin.file, origin.key, problem);
  };
  if (v.size() == 16) {
    const bool row_ok = near(v[12], 0) && near(v[13], 0) && near(v[14], 0) && near(v[15], 1);
    const bool col_ok = near(v[3], 0) && near(v[7], 0) && near(v[11], 0) && near(v[15], 1);
    if (!row_ok && (rows_known || !col_ok)) fail("not a homogeneous transform: its last row must be 0 0 0 1");
    if (row_ok) {
      p.translation = Eigen::Vector3d(v[3], v[7], v[11]);
      p.rotation = {v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]};
      p.rows_known = rows_known || !col_ok;
    } else {  // written column by column
      p.translation = Eigen::Vector3d(v[12], v[13], v[14]);
      p.rotation = {v[0], v[4], v[8], v[1], v[5], v[9], v[2], v[6], v[10]};
      p.rows_known = true;
    }
  } else if (v.size() == 12) {  // [R | t] row by row
    p.translation = Eigen::Vector3d(v[3], v[7], v[11]);
    p.rotation = {v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]};
    p.rows_known = true;
  } else if (v.size() == 6 || v.size() == 7) {
    p.translation = Eigen::Vector3d(v[0], v[1], v[2]);
    p.rotation.assign(v.begin() + 3, v.end());
  } else {
    fail("expected a 4 x 4 matrix (16 numbers), a 3 x 4 [R | t] (12), or x y z followed by 3 or 4 rotation numbers, got " +
         count_text(v.size()));
  }
  check_raw_pose(p);
  return p;
}

RawPose raw_pose_from_node(const DocNode& node) {
  const auto shape = node.matrix_shape();
  const bool rows_known = shape && shape->first >= 3 && shape->second == 4;
  return raw_pose_from_numbers(node.numbers(), rows_known, origin_of(node));
}

core::Pose camera_pose_from_rt(const DocNode& rotation, const DocNode& translation) {
  RawPose p = raw_pose_from_rt(rotation, translation);
  Convention c;
  switch (p.rotation.size()) {
    case 3: c.rotation = RotationForm::kRotationVector; break;
    case 4: c.rotation = RotationForm::kQuaternionXyzw; break;
    default: c.rotation = RotationForm::kMatrix;
  }
  return apply_convention(p, c);
}

core::Pose camera_pose_from_matrix(const DocNode& node) {
  const RawPose p = raw_pose_from_node(node);
  Convention c;
  c.rotation = p.rotation.size() == 9 ? RotationForm::kMatrix
               : p.rotation.size() == 4 ? RotationForm::kQuaternionXyzw
                                        : RotationForm::kRotationVector;
  return apply_convention(p, c);
}

std::vector<core::PointObservation> points_from_node(const DocNode& node, const core::MaskSpec& mask) {
  std::vector<core::PointObservation> out;
  if (node.is_sequence() && !node.items.empty() && node.items.front().is_map()) {
    for (const DocNode& item : node.items) {
      core::PointObservation o;
      o.row = item.at("row").integer(0, 1000000);
      o.col = item.at("col").integer(0, 1000000);
      if (o.row < 0 || o.row >= mask.rows || o.col < 0 || o.col >= mask.cols) {
        item.fail("point (" + std::to_string(o.row) + ", " + std::to_string(o.col) + ") is outside the " +
                  std::to_string(mask.rows) + " x " + std::to_string(mask.cols) + " mask");
      }
      const std::vector<double> px = item.at("px").numbers();
      if (px.size() != 2) item.at("px").fail("expected [u, v]");
      o.px = Eigen::Vector2d(px[0], px[1]);
      out.push_back(o);
    }
    return out;
  }
  const std::vector<double> v = node.numbers();
  const std::size_t n = static_cast<std::size_t>(mask.rows) * static_cast<std::size_t>(mask.cols);
  if (v.size() != 2 * n) {
    node.fail("expected the " + std::to_string(mask.rows) + " x " + std::to_string(mask.cols) + " = " + std::to_string(n) +
              " points of the mask as u v pairs in grid order, got " + count_text(v.size()));
  }
  for (std::size_t i = 0; i < n; ++i) {
    out.push_back({static_cast<int>(i) / mask.cols, static_cast<int>(i) % mask.cols, {v[2 * i], v[2 * i + 1]}});
  }
  return out;
}

std::filesystem::path image_path(const DocNode& node, const std::filesystem::path& base_dir) {
  const std::filesystem::path rel = node.text();
  if (rel.empty()) node.fail("empty image file name");
  const std::filesystem::path p = rel.is_absolute() ? rel : base_dir / rel;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(p, ec)) node.fail("image file " + p.string() + " does not exist");
  return p;
}

void scale_camera_poses_to_metres(Samples& s, const std::string& what) {
  std::vector<double> d;
  for (const SampleView& v : s.views) {
    if (v.seen.camera_T_target) d.push_back(v.seen.camera_T_target->translation().norm());
  }
  if (d.empty()) return;
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
  const double median = d[d.size() / 2];
  if (median <= 20.0) {
    s.notes.push_back(what + ": read as metres (median camera-to-target distance " + std::to_string(median) + ")");
    return;
  }
  for (SampleView& v : s.views) {
    if (v.seen.camera_T_target) v.seen.camera_T_target->translation() *= 1e-3;
  }
  s.notes.push_back(what + ": read as millimetres (median camera-to-target distance " + std::to_string(median) + ")");
}

bool is_image_file(const std::filesystem::path& file) {
  std::string ext = file.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (const char* e : {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}) {
    if (ext == e) return true;
  }
  return false;
}

std::vector<std::filesystem::path> image_files(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    if (e.is_regular_file(ec) && is_image_file(e.path())) out.push_back(e.path());
  }
  if (ec) throw UnreadableInput(dir.string() + ": cannot be listed (" + ec.message() + ")");
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return natural_less(a.filename().string(), b.filename().string());
  });
  return out;
}

long trailing_number(const std::filesystem::path& file) {
  const std::string stem = file.stem().string();
  std::size_t end = stem.size();
  while (end > 0 && !std::isdigit(static_cast<unsigned char>(stem[end - 1]))) --end;
  std::size_t begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
  if (begin == end || end - begin > 9) return -1;
  return std::stol(stem.substr(begin, end - begin));
}

}  // namespace handeye::cli::importer
