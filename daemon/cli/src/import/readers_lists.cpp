// Readers of the layouts people build around cv::calibrateHandEye: one YAML / FileStorage / JSON
// file of lists or of per-view records (opencv), a directory of 4 x 4 matrix text files next to
// numbered images (matrices), a text table of one pose per line (csv); and OpenCV camera files.
#include <algorithm>
#include <array>
#include <cctype>
#include <fstream>
#include <map>
#include <sstream>

#include "handeye/io/files.hpp"
#include "reader_util.hpp"

namespace handeye::cli::importer {

namespace {

struct RtKeys {
  const char* rotation;
  const char* translation;
  std::optional<PoseDirection> direction;  // what the name says
};
const std::vector<RtKeys> kRobotRt = {
    {"R_gripper2base", "t_gripper2base", PoseDirection::kBaseTFlange},
    {"rvec_gripper2base", "t_gripper2base", PoseDirection::kBaseTFlange},
    {"R_base2gripper", "t_base2gripper", PoseDirection::kFlangeTBase},
    {"rvec_base2gripper", "t_base2gripper", PoseDirection::kFlangeTBase},
    {"robot_rotation", "robot_translation", std::nullopt},
};
struct MatrixKey {
  const char* key;
  std::optional<PoseDirection> direction;
};
const std::vector<MatrixKey> kRobotMatrix = {{"T_gripper2base", PoseDirection::kBaseTFlange},
                                             {"base_T_flange", PoseDirection::kBaseTFlange},
                                             {"T_base2gripper", PoseDirection::kFlangeTBase},
                                             {"robot_pose", std::nullopt},
                                             {"robot_poses", std::nullopt}};
const std::vector<std::array<const char*, 2>> kCameraRt = {
    {"R_target2cam", "t_target2cam"}, {"rvec_target2cam", "t_target2cam"}, {"rvecs", "tvecs"}};
const std::vector<std::string> kPointKeys = {"image_points", "imagePoints", "corners", "points"};
const std::vector<std::string> kImageKeys = {"images", "image_files", "image"};

std::string key_list() {
  std::string s;
  for (const auto& k : kRobotRt) s += std::string(s.empty() ? "" : ", ") + k.rotation + " + " + k.translation;
  for (const auto& k : kRobotMatrix) s += std::string(", ") + k.key;
  return s;
}

// One view's robot pose and observation out of a map; `pick(node)` selects the view's element
// (the node itself for a per-view record, item k for a map of lists).
template <typename Pick>
SampleView view_from(const DocNode& m, Pick pick, const std::filesystem::path& dir, const ReaderOptions& o,
                     Samples& s) {
  SampleView v;
  bool found = false;
  for (const RtKeys& k : kRobotRt) {
    const DocNode *r = m.find(k.rotation), *t = m.find(k.translation);
    if (r && !t) (void)m.at(k.translation);  // fails naming the missing key
    if (!r || !t) continue;
    v.robot = raw_pose_from_rt(pick(*r), pick(*t));
    s.named_direction = k.direction;
    found = true;
    break;
  }
  for (std::size_t i = 0; i < kRobotMatrix.size() && !found; ++i) {
    if (const DocNode* n = m.find(kRobotMatrix[i].key)) {
      v.robot = raw_pose_from_node(pick(*n));
      s.named_direction = kRobotMatrix[i].direction;
      found = true;
    }
  }
  if (!found) m.fail("no robot pose: expected one of " + key_list());
  if (const DocNode* p = m.find_any(kPointKeys)) v.seen.points = points_from_node(pick(*p), o.mask);
  if (const DocNode* im = m.find_any(kImageKeys)) v.seen.image = image_path(pick(*im), dir);
  for (const auto& [rk, tk] : kCameraRt) {
    const DocNode *r = m.find(rk), *t = m.find(tk);
    if (r && t) v.seen.camera_T_target = camera_pose_from_rt(pick(*r), pick(*t));
  }
  if (const DocNode* T = m.find("T_target2cam")) v.seen.camera_T_target = camera_pose_from_matrix(pick(*T));
  if (!v.seen.points && !v.seen.image && !v.seen.camera_T_target) {
    m.fail("no observation: expected image points (" + kPointKeys.front() + "), images (" + kImageKeys.front() +
           ") or the target's pose (R_target2cam + t_target2cam)");
  }
  return v;
}

void read_camera_hints(const DocNode& root, CameraHints& c) {
  if (!root.is_map()) return;
  if (const DocNode* K = root.find_any({"camera_matrix", "cameraMatrix", "K"})) {
    const std::vector<double> k = K->numbers();
    if (k.size() != 9) K->fail("expected a 3 x 3 camera matrix");
    c.fx_px = k[0];
    c.fy_px = k[4];
    c.principal_point_px = Eigen::Vector2d(k[2], k[5]);
    if (!(k[0] > 0 && k[4] > 0)) K->fail("focal lengths must be positive");
    c.source = origin_of(*K).text();
  }
  if (const DocNode* D = root.find_any({"distortion_coefficients", "dist_coeffs", "distCoeffs", "D"})) {
    const std::vector<double> d = D->numbers();
    if (d.size() >= 2 && (d[0] != 0 || d[1] != 0)) c.distortion_k1_k2 = Eigen::Vector2d(d[0], d[1]);
  }
  const DocNode *w = root.find("image_width"), *h = root.find("image_height");
  if (w && h) c.image_size_px = std::make_pair(w->integer(1, 100000), h->integer(1, 100000));
  if (const DocNode* sz = root.find("image_size")) {
    if (!sz->is_sequence() || sz->items.size() != 2) sz->fail("expected [width, height]");
    c.image_size_px = std::make_pair(sz->items[0].integer(1, 100000), sz->items[1].integer(1, 100000));
  }
}

std::size_t list_length(const DocNode& m) {
  for (const RtKeys& k : kRobotRt) {
    if (const DocNode* r = m.find(k.rotation)) return r->sequence().size();
  }
  for (const MatrixKey& k : kRobotMatrix) {
    if (const DocNode* r = m.find(k.key)) return r->sequence().size();
  }
  m.fail("no robot poses: expected lists under one of " + key_list() +
         ", or a list of per-view records (under \"samples\" or at the top level)");
}

// Every per-view list of a map of lists must have one entry per robot pose.
void check_lengths(const DocNode& m, std::size_t n) {
  std::vector<std::string> per_view(kPointKeys.begin(), kPointKeys.end());
  per_view.insert(per_view.end(), kImageKeys.begin(), kImageKeys.end());
  for (const auto& k : kRobotRt) per_view.insert(per_view.end(), {k.rotation, k.translation});
  for (const auto& k : kRobotMatrix) per_view.emplace_back(k.key);
  for (const auto& [r, t] : kCameraRt) per_view.insert(per_view.end(), {r, t});
  per_view.emplace_back("T_target2cam");
  for (const auto& [k, v] : m.members) {
    if (std::find(per_view.begin(), per_view.end(), k) == per_view.end()) continue;
    if (!v.is_sequence()) v.fail("expected a list with one entry per view");
    if (v.items.size() != n) v.fail("has " + std::to_string(v.items.size()) + " entries, the robot poses " + std::to_string(n));
  }
}

}  // namespace

Samples read_opencv(const std::filesystem::path& file, const ReaderOptions& o) {
  const DocNode root = load_document(file);
  const std::filesystem::path dir = file.parent_path();
  Samples s;
  read_camera_hints(root, s.camera);
  const DocNode* records = root.is_sequence() ? &root : root.find_any({"samples", "views"});
  if (records) {
    for (const DocNode& r : records->sequence()) {
      if (!r.is_map()) r.fail("expected a per-view record (a map)");
      s.views.push_back(view_from(r, [](const DocNode& n) -> const DocNode& { return n; }, dir, o, s));
      s.views.back().label = r.path;
    }
  } else {
    if (!root.is_map()) root.fail("expected a map of per-view lists or a list of per-view records");
    const std::size_t n = list_length(root);
    check_lengths(root, n);
    for (std::size_t k = 0; k < n; ++k) {
      auto pick = [k](const DocNode& list) -> const DocNode& { return list.sequence().at(k); };
      s.views.push_back(view_from(root, pick, dir, o, s));
      s.views.back().label = "view " + std::to_string(k);
    }
  }
  if (s.views.empty()) root.fail("no views");
  scale_camera_poses_to_metres(s, "target2cam translations");
  return s;
}

CameraHints read_camera_file(const std::filesystem::path& file) {
  const DocNode root = load_document(file);
  CameraHints c;
  read_camera_hints(root, c);
  if (!c.fx_px) root.fail("no camera matrix (camera_matrix: 3 x 3)");
  c.source = file.string();
  return c;
}

// ---- matrices: one 4 x 4 text file per view next to numbered images --------------------------

namespace {

struct TextNumbers {
  std::vector<double> values;
  std::vector<int> per_line;  // how many numbers each non-empty line held
};

TextNumbers text_numbers(const std::filesystem::path& file) {
  std::string text;
  try {
    text = io::read_file(file);
  } catch (const std::exception& e) {
    throw UnreadableInput(e.what());
  }
  TextNumbers t;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    std::replace_if(line.begin(), line.end(), [](char c) { return c == ',' || c == ';' || c == '[' || c == ']'; }, ' ');
    std::istringstream ls(line);
    std::string tok;
    int count = 0;
    while (ls >> tok) {
      DocNode n;
      n.kind = DocNode::Kind::kScalar;
      n.scalar = tok;
      n.file = file.string();
      n.path = "line " + std::to_string(line_no);
      t.values.push_back(n.number());
      ++count;
    }
    if (count > 0) t.per_line.push_back(count);
  }
  return t;
}

}  // namespace

Samples read_matrices(const std::filesystem::path& dir, const ReaderOptions&) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) throw UnreadableInput(dir.string() + ": not a directory");
  std::map<long, std::filesystem::path> images, poses;
  Samples s;
  for (const auto& f : image_files(dir)) {
    if (trailing_number(f) >= 0) images[trailing_number(f)] = f;
  }
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const auto& p = e.path();
    if (!e.is_regular_file(ec) || (p.extension() != ".txt" && p.extension() != ".dat")) continue;
    const long n = trailing_number(p);
    if (n < 0 || !images.count(n)) {
      s.notes.push_back("ignored " + p.filename().string() + " (no image with its number)");
      continue;
    }
    if (poses.count(n)) throw io::InputError(p.string(), "", "a second pose file numbered " + std::to_string(n) + " (" + poses[n].filename().string() + ")");
    poses[n] = p;
  }
  if (poses.empty()) throw io::InputError(dir.string(), "", "no pose file (*.txt) with an image of the same number");
  for (const auto& [n, p] : poses) {
    const TextNumbers t = text_numbers(p);
    const bool rows = t.per_line.size() >= 3 && t.per_line[0] == 4 && t.per_line[1] == 4 && t.per_line[2] == 4;
    if (t.values.size() != 16 && t.values.size() != 12) {
      throw io::InputError(p.string(), "", "expected a 4 x 4 matrix (16 numbers), got " + std::to_string(t.values.size()));
    }
    SampleView v;
    v.robot = raw_pose_from_numbers(t.values, rows, {p.string(), "(matrix)"});
    v.seen.image = images[n];
    v.label = p.filename().string();
    s.views.push_back(std::move(v));
  }
  return s;
}

// ---- csv: x y z + rotation [+ image] per line -----------------------------------------------

namespace {

std::vector<std::string> split_fields(const std::string& line) {
  std::vector<std::string> out;
  const char delim = line.find(',') != std::string::npos ? ',' : line.find(';') != std::string::npos ? ';' : ' ';
  std::string cur;
  auto flush = [&]() {
    std::size_t a = cur.find_first_not_of(" \t\r"), b = cur.find_last_not_of(" \t\r");
    if (a != std::string::npos) out.push_back(cur.substr(a, b - a + 1));
    else if (delim != ' ') out.push_back("");
    cur.clear();
  };
  for (char c : line) {
    if (c == delim || (delim == ' ' && c == '\t')) {
      flush();
    } else {
      cur += c;
    }
  }
  flush();
  return out;
}

bool is_number(const std::string& s) {
  DocNode n;
  n.kind = DocNode::Kind::kScalar;
  n.scalar = s;
  try {
    (void)n.number();
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

// A header naming quaternion columns fixes their order (qx qy qz qw or qw qx qy qz).
void quaternion_order_from_header(const std::vector<std::string>& header, Samples& s) {
  if (header.size() < 7) return;
  auto lower = [](std::string x) {
    std::transform(x.begin(), x.end(), x.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return x;
  };
  const std::string q0 = lower(header[3]);
  if (q0 == "qx" || q0 == "quat_x" || q0 == "ox") {
    s.stated.rotation = RotationForm::kQuaternionXyzw;
  } else if (q0 == "qw" || q0 == "quat_w" || q0 == "ow") {
    s.stated.rotation = RotationForm::kQuaternionWxyz;
  }
  if (s.stated.rotation) s.stated_why.push_back("the header names the quaternion columns (" + header[3] + " first)");
}

}  // namespace

namespace {

// One pose line: x y z + 3, 4 or 9 rotation numbers [+ image].
SampleView csv_view(const std::vector<std::string>& f, const std::filesystem::path& file, const std::string& where) {
  auto scalar = [&](const std::string& text, const std::string& what) {
    DocNode n;
    n.kind = DocNode::Kind::kScalar;
    n.scalar = text;
    n.file = file.string();
    n.path = where + ", " + what;
    return n;
  };
  const bool has_image = !f.empty() && !is_number(f.back());
  const std::size_t numeric = f.size() - (has_image ? 1 : 0);
  if (numeric != 6 && numeric != 7 && numeric != 12) {
    throw io::InputError(file.string(), where, "expected x y z and 3, 4 or 9 rotation numbers (6, 7 or 12 columns), got " + std::to_string(numeric));
  }
  std::vector<double> v;
  for (std::size_t i = 0; i < numeric; ++i) v.push_back(scalar(f[i], "column " + std::to_string(i + 1)).number());
  SampleView view;
  // x y z + 9 is a matrix after the translation (row or column order unknown), not a 3 x 4 block.
  view.robot.origin = {file.string(), where};
  view.robot.translation = Eigen::Vector3d(v[0], v[1], v[2]);
  view.robot.rotation.assign(v.begin() + 3, v.end());
  check_raw_pose(view.robot);
  if (has_image) view.seen.image = image_path(scalar(f.back(), "image column"), file.parent_path());
  view.label = where;
  return view;
}

void pair_images(Samples& s, const std::filesystem::path& file, const ReaderOptions& o) {
  if (!o.images_dir) throw io::InputError(file.string(), "", "no image column: name the images' directory with --images DIR");
  const auto imgs = image_files(*o.images_dir);
  if (imgs.size() != s.views.size()) {
    throw io::InputError(o.images_dir->string(), "",
                         std::to_string(imgs.size()) + " images for " + std::to_string(s.views.size()) + " pose lines of " + file.string());
  }
  for (std::size_t k = 0; k < imgs.size(); ++k) s.views[k].seen.image = imgs[k];
  s.notes.push_back("images paired with the lines in name order from " + o.images_dir->string());
}

}  // namespace

Samples read_csv(const std::filesystem::path& file, const ReaderOptions& o) {
  std::string text;
  try {
    text = io::read_file(file);
  } catch (const std::exception& e) {
    throw UnreadableInput(e.what());
  }
  Samples s;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  std::size_t width = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    const std::vector<std::string> f = split_fields(line);
    const std::string where = "line " + std::to_string(line_no);
    if (s.views.empty() && !f.empty() && !is_number(f[0])) {
      quaternion_order_from_header(f, s);
      continue;
    }
    if (width != 0 && f.size() != width) {
      throw io::InputError(file.string(), where, std::to_string(f.size()) + " columns, the lines before have " + std::to_string(width));
    }
    width = f.size();
    s.views.push_back(csv_view(f, file, where));
  }
  if (s.views.empty()) throw io::InputError(file.string(), "", "no pose lines");
  if (!s.views.front().seen.image) pair_images(s, file, o);
  return s;
}

}  // namespace handeye::cli::importer
