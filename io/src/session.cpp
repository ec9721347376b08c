#include "handeye/io/session.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <algorithm>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "handeye/core/rotation.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/io/result_json.hpp"

namespace handeye::io {

using json = nlohmann::ordered_json;

InputError::InputError(std::string file, std::string json_path, const std::string& problem, Kind kind)
    : std::runtime_error(file + ": " + (json_path.empty() ? std::string("(top level)") : json_path) + ": " + problem),
      file_(std::move(file)),
      json_path_(std::move(json_path)),
      kind_(kind) {}

namespace {

// The ranges the reader holds every number of a session to (docs/formats.md): wide enough for any
// real camera, mask and cell, narrow enough that a unit slip (millimetres for metres), an overflow
// or a stray value is refused here, by name, instead of deep inside the solver.
constexpr int kMinImageSidePx = 16;
constexpr int kMaxImageSidePx = 100000;
constexpr double kMinFocalPerSide = 0.1;    // focal length in px, times the longer image side
constexpr double kMaxFocalPerSide = 100.0;
constexpr double kMinPixelSizeM = 1e-7;
constexpr double kMaxPixelSizeM = 1e-3;
constexpr double kMinScaleFactorX = 0.5;
constexpr double kMaxScaleFactorX = 2.0;
constexpr double kMinPitchM = 1e-4;
constexpr double kMaxPitchM = 10.0;
constexpr int kMaxMaskSide = 1000;
constexpr double kMaxTranslationM = 100.0;  // any translation of a pose, from its frame's origin
constexpr double kMaxSigmaTranslationM = 0.1;
constexpr double kMaxSigmaRotationDeg = 10.0;
constexpr double kMaxGivenTranslationM = 2.0;  // as the daemon's procedure.flange_t_*_m keys
constexpr double kPointMarginPx = 1.0;      // how far beyond the image's edge a point may lie
constexpr std::size_t kMaxSessionBytes = std::size_t{256} << 20;

std::string num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

std::string pair_text(const Eigen::Vector2d& v) { return "[" + num(v.x()) + ", " + num(v.y()) + "]"; }

// A JSON value with the path that led to it, for messages.
class Node {
 public:
  Node(const json& j, std::string path, const std::string& file) : j_(j), path_(std::move(path)), file_(file) {}

  [[noreturn]] void fail(const std::string& problem) const { throw InputError(file_, path_, problem); }

  bool has(const char* key) const { return j_.is_object() && j_.contains(key); }

  Node operator[](const char* key) const {
    if (!j_.is_object()) fail("expected an object");
    if (!j_.contains(key)) throw InputError(file_, child_path(key), "missing (required)");
    return Node(j_.at(key), child_path(key), file_);
  }
  Node at(std::size_t i) const { return Node(j_.at(i), path_ + "[" + std::to_string(i) + "]", file_); }
  std::size_t size() const { return j_.size(); }

  void only_keys(std::initializer_list<const char*> allowed) const {
    if (!j_.is_object()) fail("expected an object");
    std::set<std::string> ok(allowed.begin(), allowed.end());
    for (const auto& [k, v] : j_.items()) {
      (void)v;
      if (!ok.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        throw InputError(file_, child_path(k.c_str()), "unknown key (allowed here: " + list + ")");
      }
    }
  }

  double number() const {
    if (!j_.is_number()) fail("expected a number, got " + describe());
    const double v = j_.get<double>();
    if (!std::isfinite(v)) fail("expected a finite number");
    return v;
  }
  double positive() const {
    const double v = number();
    if (!(v > 0)) fail("must be positive, got " + num(v));
    return v;
  }
  /// A number in [min, max] (unit for the message).
  double in_range(double min, double max, const std::string& unit) const {
    const double v = number();
    if (!(v >= min && v <= max)) fail("must be in [" + num(min) + ", " + num(max) + "] " + unit + ", got " + num(v));
    return v;
  }
  int integer(int min_value, int max_value = 1000000) const {
    if (!j_.is_number_integer()) fail("expected an integer, got " + describe());
    const auto v = j_.get<long long>();
    if (v < min_value || v > max_value) {
      fail("must be an integer in [" + std::to_string(min_value) + ", " + std::to_string(max_value) + "], got " + std::to_string(v));
    }
    return static_cast<int>(v);
  }
  bool is_null() const { return j_.is_null(); }
  bool is_array() const { return j_.is_array(); }
  bool boolean() const {
    if (!j_.is_boolean()) fail("expected true or false, got " + describe());
    return j_.get<bool>();
  }
  std::string string() const {
    if (!j_.is_string()) fail("expected a string, got " + describe());
    return j_.get<std::string>();
  }
  Node array() const {
    if (!j_.is_array()) fail("expected an array, got " + describe());
    return *this;
  }
  template <int N>
  Eigen::Matrix<double, N, 1> vec() const {
    if (!j_.is_array() || j_.size() != N) {
      fail("expected an array of " + std::to_string(N) + " numbers, got " + describe());
    }
    Eigen::Matrix<double, N, 1> v;
    for (int i = 0; i < N; ++i) v[i] = at(static_cast<std::size_t>(i)).number();
    return v;
  }

  core::Pose pose() const {
    only_keys({"translation_m", "quaternion_xyzw", "matrix"});
    const Node tn = (*this)["translation_m"];
    const Eigen::Vector3d t = tn.vec<3>();
    if (!(t.stableNorm() <= kMaxTranslationM)) {  // stableNorm: 1e300 does not overflow to inf
      tn.fail("is " + num(t.stableNorm()) + " m from the origin: more than " + num(kMaxTranslationM) +
              " m is no robot cell (translations are in metres)");
    }
    (void)(*this)["quaternion_xyzw"].vec<4>();  // its shape, named by its path
    try {
      return pose_from_json(j_);
    } catch (const PoseJsonError& e) {
      (*this)[e.key().c_str()].fail(e.problem());
    }
  }

  const std::string& path() const { return path_; }

 private:
  std::string child_path(const char* key) const { return path_.empty() ? key : path_ + "." + key; }
  std::string describe() const {
    if (j_.is_array()) return "an array of " + std::to_string(j_.size());
    if (j_.is_object()) return "an object";
    if (j_.is_string()) return "the string \"" + j_.get<std::string>() + "\"";
    if (j_.is_null()) return "null";
    if (j_.is_boolean()) return j_.get<bool>() ? "true" : "false";
    return j_.dump();
  }

  const json& j_;
  std::string path_;
  const std::string& file_;
};

json vec_json(const Eigen::VectorXd& v) {
  json a = json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

// The 6 x 6 covariance of flange_T_camera (translation x y z in m, then rotation about the flange
// x y z axes in rad, the left perturbation of the stddevs), row-major; nullopt when the refinement
// did not name those parameters (linear only).
std::optional<Eigen::VectorXd> camera_mount_covariance(const core::RefineResult& r, core::Setup setup) {
  // The refinement names the camera's mount as setup.hpp does; a solver that keeps the
  // eye-in-hand names for both set-ups is read too.
  static const char* kAxes[6] = {".tx", ".ty", ".tz", ".rx", ".ry", ".rz"};
  int index[6];
  for (int a = 0; a < 6; ++a) {
    auto it = std::find(r.names.begin(), r.names.end(), core::camera_mount_name(setup) + kAxes[a]);
    if (it == r.names.end()) it = std::find(r.names.begin(), r.names.end(), std::string("flange_T_camera") + kAxes[a]);
    if (it == r.names.end() || static_cast<int>(r.names.size()) != r.covariance.rows()) return std::nullopt;
    index[a] = static_cast<int>(it - r.names.begin());
  }
  Eigen::VectorXd c(36);
  for (int a = 0; a < 6; ++a)
    for (int b = 0; b < 6; ++b) c[6 * a + b] = r.covariance(index[a], index[b]);
  if (!c.allFinite()) return std::nullopt;
  return c;
}

}  // namespace

namespace {

void parse_camera(const Node& cam, Session& s) {
  cam.only_keys({"image_size_px", "principal_point_px", "focal_length_px", "pixel_size_m", "scale_factor_x"});
  const Node size = cam["image_size_px"];
  const Eigen::Vector2d wh = size.vec<2>();
  if (!(wh.x() >= kMinImageSidePx && wh.y() >= kMinImageSidePx && wh.x() <= kMaxImageSidePx && wh.y() <= kMaxImageSidePx) ||
      wh.x() != std::floor(wh.x()) || wh.y() != std::floor(wh.y())) {
    size.fail("expected two integers [width, height] in [" + std::to_string(kMinImageSidePx) + ", " +
              std::to_string(kMaxImageSidePx) + "], got " + pair_text(wh));
  }
  s.image_width_px = static_cast<int>(wh.x());
  s.image_height_px = static_cast<int>(wh.y());
  // The principal point lies on the sensor: inside the image, pixel centres at integers.
  const Node ppn = cam["principal_point_px"];
  const Eigen::Vector2d pp = ppn.vec<2>();
  if (!(pp.x() >= -0.5 && pp.x() <= wh.x() - 0.5 && pp.y() >= -0.5 && pp.y() <= wh.y() - 0.5)) {
    ppn.fail(pair_text(pp) + " is outside the image (" + num(wh.x()) + " x " + num(wh.y()) + " px: u in [-0.5, " +
             num(wh.x() - 0.5) + "], v in [-0.5, " + num(wh.y() - 0.5) + "])");
  }
  s.camera.principal_point_px = pp;
  const double side = std::max(wh.x(), wh.y());
  s.camera.focal_length_px =
      cam["focal_length_px"].in_range(kMinFocalPerSide * side, kMaxFocalPerSide * side,
                                      "px (" + num(kMinFocalPerSide) + " to " + num(kMaxFocalPerSide) + " times the longer image side)");
  if (cam.has("pixel_size_m")) {
    const Node ps = cam["pixel_size_m"];
    const Eigen::Vector2d v = ps.vec<2>();
    if (!(v.x() >= kMinPixelSizeM && v.x() <= kMaxPixelSizeM && v.y() >= kMinPixelSizeM && v.y() <= kMaxPixelSizeM)) {
      ps.fail("pixel sizes must be in [" + num(kMinPixelSizeM) + ", " + num(kMaxPixelSizeM) + "] m, got " + pair_text(v));
    }
    s.camera.pixel_size_m = v;
  }
  if (cam.has("scale_factor_x")) s.camera.scale_factor_x = cam["scale_factor_x"].in_range(kMinScaleFactorX, kMaxScaleFactorX, "");
}

core::Setup parse_setup(const Node& n) {
  const std::string text = n.string();
  const auto setup = core::setup_from_string(text);
  if (!setup) n.fail("unknown setup \"" + text + "\" (eye_in_hand or eye_to_hand)");
  return *setup;
}

// given_translation_m: {"<flange mount>": {"x": m, "y": m, "z": m}} (at least one component), the
// mount the setup's flange carries; the other set-up's mount is refused by name.
void parse_given_translation(const Node& given, Session& s) {
  const std::string mount = flange_mount_name(s.setup);
  const std::string other = flange_mount_name(s.setup == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand);
  if (given.has(other.c_str())) {
    given[other.c_str()].fail("not what the flange carries in a " + core::to_string(s.setup) + " session: the given translation is given_translation_m." +
                              mount + " (setup = \"" + core::to_string(s.setup) + "\")");
  }
  given.only_keys({mount.c_str()});
  const Node t = given[mount.c_str()];
  t.only_keys({"x", "y", "z"});
  const char* const axes[3] = {"x", "y", "z"};
  for (std::size_t i = 0; i < 3; ++i) {
    if (t.has(axes[i])) s.given_flange_translation_m[i] = t[axes[i]].in_range(-kMaxGivenTranslationM, kMaxGivenTranslationM, "m");
  }
  if (!(s.given_flange_translation_m[0] || s.given_flange_translation_m[1] || s.given_flange_translation_m[2])) {
    t.fail("no component given (x, y or z, in m)");
  }
}

void parse_mask(const Node& mask, Session& s) {
  // The taught mount's key follows the set-up (base_T_mask, or flange_T_mask in eye_to_hand): the
  // other one is refused by only_keys, by name.
  const std::string mount = core::mask_mount_name(s.setup);
  const std::string other = core::mask_mount_name(s.setup == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand);
  if (mask.has(other.c_str())) {
    mask[other.c_str()].fail("not a key of a " + core::to_string(s.setup) + " session: its taught mask pose is mask." + mount +
                             " (setup = \"" + core::to_string(s.setup) + "\")");
  }
  mask.only_keys({"type", "rows", "cols", "pitch_m", "dot_diameter_m", "origin_dot_diameter_m", mount.c_str()});
  const std::string type = mask["type"].string();
  try {
    s.mask.type = core::parse_mask_type(type);
  } catch (const std::invalid_argument&) {
    mask["type"].fail("unknown mask type \"" + type + "\" (dot_grid, modified_circle_grid or chessboard)");
  }
  s.mask.rows = mask["rows"].integer(2, kMaxMaskSide);
  s.mask.cols = mask["cols"].integer(2, kMaxMaskSide);
  s.mask.pitch_m = mask["pitch_m"].in_range(kMinPitchM, kMaxPitchM, "m");
  // A dot fits between its neighbours; the origin dot of a modified circle grid is larger.
  if (mask.has("dot_diameter_m")) s.mask.dot_diameter_m = mask["dot_diameter_m"].in_range(0.0, s.mask.pitch_m, "m");
  if (mask.has("origin_dot_diameter_m")) {
    s.mask.origin_dot_diameter_m = mask["origin_dot_diameter_m"].in_range(0.0, 2.0 * s.mask.pitch_m, "m");
  }
  if (mask.has(mount.c_str())) s.base_T_mask = mask[mount.c_str()].pose();
}

// One detected point: its label inside the mask, its pixel inside the image (with a margin).
core::PointObservation parse_point(const Node& p, const Session& s) {
  p.only_keys({"row", "col", "px"});
  core::PointObservation o;
  o.row = p["row"].integer(0);
  o.col = p["col"].integer(0);
  if (o.row >= s.mask.rows) p["row"].fail("row " + std::to_string(o.row) + " is outside the mask (rows = " + std::to_string(s.mask.rows) + ")");
  if (o.col >= s.mask.cols) p["col"].fail("col " + std::to_string(o.col) + " is outside the mask (cols = " + std::to_string(s.mask.cols) + ")");
  const Node px = p["px"];
  o.px = px.vec<2>();
  const double lo = -0.5 - kPointMarginPx;
  const double w = s.image_width_px, h = s.image_height_px;
  if (!(o.px.x() >= lo && o.px.x() <= w - 0.5 + kPointMarginPx && o.px.y() >= lo && o.px.y() <= h - 0.5 + kPointMarginPx)) {
    px.fail(pair_text(o.px) + " is outside the image (" + num(w) + " x " + num(h) + " px: a point must lie in u [" + num(lo) +
            ", " + num(w - 0.5 + kPointMarginPx) + "], v [" + num(lo) + ", " + num(h - 0.5 + kPointMarginPx) + "], " +
            num(kPointMarginPx) + " px beyond its edge at most)");
  }
  return o;
}

SessionView parse_view(const Node& v, const Session& s) {
  v.only_keys({"base_T_flange", "points", "image", "comment"});
  SessionView sv;
  sv.base_T_flange = v["base_T_flange"].pose();
  if (v.has("points")) {
    const Node pts = v["points"].array();
    std::vector<core::PointObservation> obs;
    std::map<std::pair<int, int>, std::size_t> seen;  // label -> first index
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const Node p = pts.at(i);
      core::PointObservation o = parse_point(p, s);
      const auto [it, fresh] = seen.emplace(std::make_pair(o.row, o.col), i);
      if (!fresh) {
        p.fail("row " + std::to_string(o.row) + ", col " + std::to_string(o.col) + " is given twice in this view (first at points[" +
               std::to_string(it->second) + "])");
      }
      obs.push_back(o);
    }
    sv.points = std::move(obs);
  }
  if (v.has("image")) {
    const Node img = v["image"];
    const std::filesystem::path rel = img.string();
    if (rel.empty()) img.fail("empty path");
    if (rel.is_absolute()) img.fail("must be relative to the session's directory");
    sv.image = s.file.parent_path() / rel;
  }
  if (!sv.points && !sv.image) v.fail("a view needs \"points\" or \"image\"");
  return sv;
}

}  // namespace

Session parse_session(const std::string& text, const std::filesystem::path& file) {
  const std::string file_name = file.string();
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for number overflow
    throw InputError(file_name, "", std::string("not valid JSON: ") + e.what());
  }
  Node root(doc, "", file_name);
  root.only_keys({"format", "setup", "camera", "mask", "views", "flange_pose_sigma", "plan", "given_translation_m", "comment"});
  const std::string format = root["format"].string();
  if (format != kSessionFormat) {
    root["format"].fail("unsupported format \"" + format + "\" (this version reads \"" + kSessionFormat + "\")");
  }
  Session s;
  s.file = file;
  if (root.has("setup")) s.setup = parse_setup(root["setup"]);
  parse_camera(root["camera"], s);
  parse_mask(root["mask"], s);
  if (root.has("flange_pose_sigma")) {
    const Node fs = root["flange_pose_sigma"];
    fs.only_keys({"translation_m", "rotation_deg"});
    if (fs.has("translation_m")) s.flange_translation_sigma_m = fs["translation_m"].in_range(0.0, kMaxSigmaTranslationM, "m");
    if (fs.has("rotation_deg")) s.flange_rotation_sigma_deg = fs["rotation_deg"].in_range(0.0, kMaxSigmaRotationDeg, "deg");
  }
  const Node views = root["views"].array();
  if (views.size() == 0) views.fail("no views");
  for (std::size_t k = 0; k < views.size(); ++k) s.views.push_back(parse_view(views.at(k), s));
  if (root.has("plan")) {  // the poses planned (optional record)
    const Node plan = root["plan"];
    plan.only_keys({"kind", "base_T_flange"});
    SessionPlan sp;
    if (plan.has("kind")) sp.kind = plan["kind"].string();
    const Node poses = plan["base_T_flange"].array();
    for (std::size_t k = 0; k < poses.size(); ++k) sp.base_T_flange.push_back(poses.at(k).pose());
    s.plan = std::move(sp);
  }
  if (root.has("given_translation_m")) parse_given_translation(root["given_translation_m"], s);
  return s;
}

namespace {

std::string file_kind(mode_t mode) {
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

// Reads a session file: opened without blocking (a FIFO opens at once and is refused), checked
// with fstat, bounded in size.
std::string read_session_file(const std::filesystem::path& file) {
  const auto unreadable = [&](const std::string& why) {
    return InputError(file.string(), "", why, InputError::Kind::kUnreadable);
  };
  const int fd = ::open(file.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) throw unreadable("cannot be opened (" + std::string(std::strerror(errno)) + ")");
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } const closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw unreadable("cannot be read (" + std::string(std::strerror(errno)) + ")");
  if (!S_ISREG(st.st_mode)) throw unreadable("is " + file_kind(st.st_mode) + ", not a regular file (only regular files are read)");
  if (static_cast<std::uintmax_t>(st.st_size) > kMaxSessionBytes) {
    throw unreadable("is " + std::to_string(st.st_size) + " bytes: larger than the " + std::to_string(kMaxSessionBytes >> 20) +
                     " MiB a session may have");
  }
  std::string text;
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw unreadable("cannot be read (" + std::string(std::strerror(errno)) + ")");
    if (n == 0) break;
    text.append(buf, static_cast<std::size_t>(n));
    if (text.size() > kMaxSessionBytes) throw unreadable("grew beyond " + std::to_string(kMaxSessionBytes >> 20) + " MiB while it was read");
  }
  return text;
}

}  // namespace

std::string not_a_regular_file(const std::filesystem::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return "";  // missing (or unreachable): left to whoever opens it
  return S_ISREG(st.st_mode) ? "" : file_kind(st.st_mode) + ", not a regular file";
}

Session load_session(const std::filesystem::path& dir_or_file) {
  std::filesystem::path file = dir_or_file;
  std::error_code ec;
  if (std::filesystem::is_directory(dir_or_file, ec)) file = dir_or_file / "session.json";
  Session s = parse_session(read_session_file(file), file);
  for (std::size_t k = 0; k < s.views.size(); ++k) {
    if (!s.views[k].image) continue;
    const std::string problem = not_a_regular_file(*s.views[k].image);
    if (!problem.empty()) {
      throw InputError(file.string(), "views[" + std::to_string(k) + "].image",
                       s.views[k].image->string() + " is " + problem + " (only regular files are read)",
                       InputError::Kind::kUnreadable);
    }
  }
  return s;
}

std::string session_to_json(const Session& s) {
  json j;
  j["format"] = kSessionFormat;
  if (s.setup != core::Setup::kEyeInHand) j["setup"] = core::to_string(s.setup);  // absent: eye_in_hand (older readers read it)
  j["camera"]["image_size_px"] = {s.image_width_px, s.image_height_px};
  j["camera"]["principal_point_px"] = vec_json(s.camera.principal_point_px);
  j["camera"]["focal_length_px"] = s.camera.focal_length_px;
  if (s.camera.pixel_size_m) j["camera"]["pixel_size_m"] = vec_json(*s.camera.pixel_size_m);
  if (s.camera.scale_factor_x != 1.0) j["camera"]["scale_factor_x"] = s.camera.scale_factor_x;
  j["mask"]["type"] = std::string(core::to_string(s.mask.type));
  j["mask"]["rows"] = s.mask.rows;
  j["mask"]["cols"] = s.mask.cols;
  j["mask"]["pitch_m"] = s.mask.pitch_m;
  if (s.mask.dot_diameter_m > 0) j["mask"]["dot_diameter_m"] = s.mask.dot_diameter_m;
  if (s.mask.origin_dot_diameter_m > 0) j["mask"]["origin_dot_diameter_m"] = s.mask.origin_dot_diameter_m;
  if (s.base_T_mask) j["mask"][core::mask_mount_name(s.setup)] = pose_to_json(*s.base_T_mask, false);
  if (s.flange_translation_sigma_m > 0 || s.flange_rotation_sigma_deg > 0) {
    j["flange_pose_sigma"] = {{"translation_m", s.flange_translation_sigma_m}, {"rotation_deg", s.flange_rotation_sigma_deg}};
  }
  j["views"] = json::array();
  const std::filesystem::path dir = s.file.parent_path();
  for (const auto& v : s.views) {
    json jv;
    jv["base_T_flange"] = pose_to_json(v.base_T_flange, false);
    if (v.points) {
      jv["points"] = json::array();
      for (const auto& p : *v.points) jv["points"].push_back({{"row", p.row}, {"col", p.col}, {"px", {p.px.x(), p.px.y()}}});
    }
    if (v.image) jv["image"] = std::filesystem::relative(*v.image, dir).generic_string();
    j["views"].push_back(jv);
  }
  if (s.plan) {
    j["plan"]["kind"] = s.plan->kind;
    j["plan"]["base_T_flange"] = json::array();
    for (const auto& p : s.plan->base_T_flange) j["plan"]["base_T_flange"].push_back(pose_to_json(p, false));
  }
  const char* const axes[3] = {"x", "y", "z"};
  for (std::size_t i = 0; i < 3; ++i) {
    if (s.given_flange_translation_m[i]) j["given_translation_m"][flange_mount_name(s.setup)][axes[i]] = *s.given_flange_translation_m[i];
  }
  return j.dump(1) + "\n";
}

namespace {

// camera.model, noise, error_budget, weakest_direction, verdict, notes (issue 11).
void trust_json(const core::CalibrationResult& r, json& j) {
  json params = json::array();
  for (const core::IntrinsicChoice& c : r.model.parameters) {
    json e{{"parameter", core::to_string(c.parameter)}, {"estimated", c.estimated}, {"reason", core::to_string(c.reason)}};
    if (c.stddev > 0) e["stddev"] = c.stddev;
    if (c.plausible_range > 0) e["plausible_range"] = c.plausible_range;
    if (!c.confounded_with.empty()) e["confounded_with"] = c.confounded_with;
    if (c.loo_rms_other_px > 0) e["leave_one_view_out_rms_px"] = {{"chosen", c.loo_rms_px}, {"other", c.loo_rms_other_px}};
    params.push_back(e);
  }
  json candidates = json::array();
  for (const core::CandidateScore& c : r.model.candidates) {
    json e{{"estimates", c.spec.describe()}, {"leave_one_view_out_rms_px", c.loo_rms_px}, {"rms_px", c.rms_px},
           {"admissible", c.admissible}};
    if (!c.admissible) e["rejected_because"] = core::to_string(c.rejected_because);
    candidates.push_back(e);
  }
  j["camera"]["model"] = {{"estimates", r.model.chosen.describe()}, {"parameters", params}, {"candidates", candidates}};
  const core::VarianceComponents& v = r.noise;
  j["noise"] = {{"pixel_sigma_px", v.pixel_sigma_px},
                {"flange_translation_sigma_m", v.flange.translation_m},
                {"flange_rotation_sigma_deg", v.flange.rotation_deg},
                {"flange_origin", core::to_string(v.flange_origin)},
                {"flange_translation_unresolved", v.flange_translation_unresolved},
                {"flange_rotation_unresolved", v.flange_rotation_unresolved},
                {"flange_translation_at_bound", v.flange_translation_at_bound},
                {"flange_rotation_at_bound", v.flange_rotation_at_bound},
                {"redundancy", {{"pixel", v.redundancy_pixel}, {"flange_rotation", v.redundancy_flange_rotation},
                                {"flange_translation", v.redundancy_flange_translation}}}};
  const core::ErrorBudget& b = r.budget;
  j["error_budget"] = {{"detection_noise_px", b.detection_noise_px},
                       {"model_misfit_px", b.model_misfit_px},
                       {"robot_pose_translation_m", b.robot_pose_error.translation_m},
                       {"robot_pose_rotation_deg", b.robot_pose_error.rotation_deg},
                       {"robot_share_translation", b.robot_share_translation},
                       {"robot_share_rotation", b.robot_share_rotation},
                       {"systematic_variance_factor", b.systematic_variance_factor},
                       {"dominant", core::to_string(b.dominant)}};
  j["weighting"] = {{"chosen", core::to_string(r.weighting.chosen)}, {"compared", r.weighting.compared}};
  if (r.weighting.compared) {
    j["weighting"]["leave_one_view_out_rms_px"] = {{"noise_model", r.weighting.loo_rms_noise_model_px},
                                                   {"pixel_only", r.weighting.loo_rms_pixel_only_px}};
  }
  j["stddev_scatter"] = {{"view_scatter_ratio", r.refinement.view_scatter_ratio}, {"covariance_scale", r.refinement.covariance_scale}};
  const core::WeakestDirection& w = r.weakest;
  j["weakest_direction"] = {{"kind", w.kind == core::WeakestDirection::Kind::kRotation ? "rotation" : "translation"},
                            {"axis_camera", vec_json(w.axis_camera)},
                            {"nearest_camera_axis", std::string(1, "xyz"[static_cast<int>(w.nearest_camera_axis)])},
                            {"stddev", w.stddev},
                            {"effect_m", w.effect_m},
                            {"working_distance_m", w.working_distance_m},
                            {"ratio_to_median", w.ratio_to_median}};
  j["verdict"] = core::to_string(r.verdict);
  j["notes"] = r.notes;
  // What the views could not determine and was held at a given value (issue 13): its stddev is 0.
  if (!r.held.empty()) {
    j["held"] = json::array();
    for (const core::HeldParameter& h : r.held) {
      j["held"].push_back({{"name", h.name}, {"value_m", h.value}, {"origin", h.origin}, {"why", h.why}});
    }
  }
}

}  // namespace

namespace {

/// The solver's view index as the session's (the same when the context has no map).
int session_index_of(const ResultContext& ctx, int core_index) {
  return ctx.session_index.empty() ? core_index : ctx.session_index.at(static_cast<std::size_t>(core_index));
}

json camera_json(const core::CalibrationResult& r, const ResultContext& ctx) {
  json c;
  c["focal_length_px"] = r.camera.focal_length_px;
  c["principal_point_px"] = vec_json(r.camera.principal_point_px);
  c["radial_distortion_k1_k2"] = {r.camera.k1, r.camera.k2};
  c["scale_factor_x"] = r.camera.scale_factor_x;
  if (r.camera.pixel_size_m) c["pixel_size_m"] = vec_json(*r.camera.pixel_size_m);
  if (ctx.image_width_px > 0 && ctx.image_height_px > 0) c["image_size_px"] = {ctx.image_width_px, ctx.image_height_px};
  return c;
}

json stddev_json(const core::CalibrationResult& r) {
  json sd;
  sd["rotation_deg"] = vec_json(r.stddev.rotation_deg);
  sd["translation_m"] = vec_json(r.stddev.translation_m);
  sd["focal_length_px"] = r.stddev.focal_length_px;
  const std::string mask = core::mask_mount_name(r.setup);
  if (r.stddev.mask_rotation_deg) sd[mask]["rotation_deg"] = vec_json(*r.stddev.mask_rotation_deg);
  if (r.stddev.mask_translation_m) sd[mask]["translation_m"] = vec_json(*r.stddev.mask_translation_m);
  if (r.stddev.principal_point_px) sd["principal_point_px"] = vec_json(*r.stddev.principal_point_px);
  if (r.stddev.k1 || r.stddev.k2) {
    auto or_null = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
    sd["radial_distortion_k1_k2"] = {or_null(r.stddev.k1), or_null(r.stddev.k2)};
  }
  if (r.stddev.scale_factor_x) sd["scale_factor_x"] = *r.stddev.scale_factor_x;
  return sd;
}

/// flange_T_camera's 6 x 6 block, and every global unknown's covariance named in the solver's
/// order: what a check of the stored result propagates to its predictions (core/verify.hpp).
void covariance_json(const core::CalibrationResult& r, json& j) {
  if (auto cov = camera_mount_covariance(r.refinement, r.setup)) j["covariance"][core::camera_mount_name(r.setup)] = vec_json(*cov);
  const auto nu = static_cast<Eigen::Index>(r.refinement.names.size());
  if (nu >= 6 && r.refinement.covariance.rows() == nu && r.refinement.covariance.cols() == nu && r.refinement.covariance.allFinite()) {
    json m = json::array();
    for (Eigen::Index a = 0; a < nu; ++a)
      for (Eigen::Index b = 0; b < nu; ++b) m.push_back(r.refinement.covariance(a, b));
    j["covariance"]["unknowns"] = {{"names", r.refinement.names}, {"matrix", m}};
  }
}

/// views (used, with their RMS) and views_rejected (before and by the solve), by session index.
void views_json(const core::CalibrationResult& r, const ResultContext& ctx, json& j) {
  json used = json::array();
  for (std::size_t i = 0; i < r.views_used_index.size(); ++i) {
    used.push_back({{"view", session_index_of(ctx, r.views_used_index[i])},
                    {"rms_px", i < r.view_rms_px.size() ? r.view_rms_px[i] : 0.0}});
  }
  j["views"] = used;
  json rejected = json::array();
  std::vector<core::ViewRejection> all = ctx.views_rejected_before_solve;
  for (const auto& v : r.views_rejected) all.push_back({session_index_of(ctx, v.view), v.reason});
  std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.view < b.view; });
  for (const auto& v : all) rejected.push_back({{"view", v.view}, {"reason", v.reason}});
  j["views_rejected"] = rejected;
}

void stages_json(const core::CalibrationResult& r, json& j) {
  j["stages"]["linear"][core::camera_mount_name(r.setup)] = pose_to_json(r.linear.flange_T_camera, true);
  j["stages"]["linear"][core::mask_mount_name(r.setup)] = pose_to_json(r.linear.base_T_mask, false);
  j["stages"]["linear"]["focal_length_px"] = r.linear.focal_length_px;
  j["stages"]["linear"]["method"] = r.linear.method;
  j["stages"]["refined"] = r.refined;
  j["solver"]["iterations"] = r.refinement.iterations;
  j["solver"]["converged"] = r.refinement.converged;
  j["solver"]["huber_threshold_px"] = r.refinement.huber_threshold_px;
  j["solver"]["residual_sigma_px"] = r.refinement.sigma_px;
}

/// validation.leave_one_out: each view's effect when left out, and the jackknife's figures.
json leave_one_out_json(const core::LeaveOneOut& l, const ResultContext& ctx) {
  auto finite = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  json views = json::array();
  for (const auto& v : l.views) {
    json e{{"view", session_index_of(ctx, v.view)}, {"rotation_deg", v.rotation_deg}, {"translation_m", v.translation_m},
           {"normalised", finite(v.normalised)}};
    if (!v.refused.empty()) e["refused"] = v.refused;
    views.push_back(e);
  }
  json out = {{"max_rotation_deg", l.max_rotation_deg},
              {"max_translation_m", l.max_translation_m},
              {"max_normalised", finite(l.max_normalised)},
              {"worst_view", l.worst_view < 0 ? -1 : session_index_of(ctx, l.worst_view)},
              {"views", views}};
  if (l.folds_solved >= 3) {
    out["jackknife"] = {{"folds", l.folds_solved},
                        {"rotation_deg", vec_json(l.jackknife_rotation_deg)},
                        {"translation_m", vec_json(l.jackknife_translation_m)},
                        {"ratio_rotation", vec_json(l.jackknife_ratio_rotation)},
                        {"ratio_translation", vec_json(l.jackknife_ratio_translation)}};
  }
  return out;
}

}  // namespace

json result_json(const core::CalibrationResult& r, const ResultContext& ctx) {
  json j;
  j["format"] = kResultFormat;
  j["setup"] = core::to_string(r.setup);
  const std::string camera = core::camera_mount_name(r.setup), mask = core::mask_mount_name(r.setup);
  j[camera] = pose_to_json(r.flange_T_camera, true);
  j[mask] = pose_to_json(r.base_T_mask, false);
  j[mask]["estimated"] = r.mask_pose_estimated;
  j["camera"] = camera_json(r, ctx);
  j["stddev"] = stddev_json(r);
  covariance_json(r, j);
  j["reprojection_rms_px"] = r.reprojection_rms_px;
  j["reprojection_rms_reported_poses_px"] = r.refinement.rms_reported_px;
  j["leave_one_view_out_rms_px"] = r.loo_prediction_rms_px;
  trust_json(r, j);
  j["views_used"] = r.views_used;
  j["points_used"] = r.points_used;
  views_json(r, ctx, j);
  stages_json(r, j);
  if (ctx.leave_one_out) j["validation"]["leave_one_out"] = leave_one_out_json(*ctx.leave_one_out, ctx);
  return j;
}

std::vector<RecordedView> recorded_views(const std::vector<core::View>& views) {
  std::vector<RecordedView> out;
  out.reserve(views.size());
  for (const core::View& v : views) {
    RecordedView rv;
    rv.base_T_flange = v.base_T_flange;
    rv.points = v.points;
    out.push_back(std::move(rv));
  }
  return out;
}

std::string flange_mount_name(core::Setup setup) {
  return setup == core::Setup::kEyeInHand ? core::camera_mount_name(setup) : core::mask_mount_name(setup);
}

std::string_view to_string(RefusalKind kind) {
  switch (kind) {
    case RefusalKind::kNoFrame: return "no_frame";
    case RefusalKind::kNotDetected: return "not_detected";
  }
  return "unknown";
}

std::string result_file_text(const json& document) { return document.dump(2, ' ', false, json::error_handler_t::replace) + "\n"; }

std::string result_to_json(const core::CalibrationResult& r, const ResultContext& ctx) { return result_file_text(result_json(r, ctx)); }

SessionProblem session_problem(const Session& session, const ViewDetector& detector) {
  SessionProblem sp;
  sp.problem.setup = session.setup;
  sp.problem.camera = session.camera;
  sp.problem.mask = session.mask;
  sp.problem.base_T_mask = session.base_T_mask;
  sp.problem.image_size_px = Eigen::Vector2i(session.image_width_px, session.image_height_px);
  if (session.flange_translation_sigma_m > 0 || session.flange_rotation_sigma_deg > 0) {
    sp.problem.flange_pose_sigma = core::FlangePoseSigma{session.flange_translation_sigma_m, session.flange_rotation_sigma_deg};
  }
  sp.context.image_width_px = session.image_width_px;
  sp.context.image_height_px = session.image_height_px;
  for (std::size_t k = 0; k < session.views.size(); ++k) {
    const SessionView& v = session.views[k];
    core::View view;
    view.base_T_flange = v.base_T_flange;
    if (v.points) {
      view.points = *v.points;
    } else {
      std::string reason;
      std::optional<std::vector<core::PointObservation>> pts;
      if (!detector) {
        reason = "view has no \"points\" and this build cannot detect the mask in " + v.image->string();
      } else {
        pts = detector(v, session, reason);
      }
      if (!pts) {
        sp.context.views_rejected_before_solve.push_back({static_cast<int>(k), reason});
        continue;
      }
      view.points = std::move(*pts);
    }
    sp.problem.views.push_back(std::move(view));
    sp.context.session_index.push_back(static_cast<int>(k));
  }
  return sp;
}

namespace {

// A leaf value as text: strings unquoted, everything else as JSON writes it.
std::string leaf_text(const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

void flatten(const json& j, const std::string& prefix, std::vector<std::pair<std::string, std::string>>& rows) {
  if (j.is_object() && !j.empty()) {
    for (const auto& [k, v] : j.items()) flatten(v, prefix.empty() ? k : prefix + "." + k, rows);
  } else if (j.is_array() && !j.empty() && !std::all_of(j.begin(), j.end(), [](const json& e) { return e.is_primitive(); })) {
    for (std::size_t i = 0; i < j.size(); ++i) flatten(j[i], prefix + "[" + std::to_string(i) + "]", rows);
  } else {
    rows.emplace_back(prefix, leaf_text(j));
  }
}

ResultSection section(const json& j, const std::string& key) {
  ResultSection s;
  s.key = key;
  flatten(j, "", s.rows);
  return s;
}

// A pose that may carry keys besides translation_m, quaternion_xyzw and matrix (base_T_mask's
// "estimated").
core::Pose pose_with_extras(const json& j, const std::string& path, const std::string& file,
                            std::initializer_list<const char*> extras) {
  json copy = j;
  if (copy.is_object()) {
    for (const char* k : extras) copy.erase(k);
  }
  return Node(copy, path, file).pose();
}

void read_stddev(const Node& sd, core::Setup setup, core::StandardDeviations& s) {
  s.rotation_deg = sd["rotation_deg"].vec<3>();
  s.translation_m = sd["translation_m"].vec<3>();
  if (sd.has("focal_length_px")) s.focal_length_px = sd["focal_length_px"].number();
  const std::string mask = core::mask_mount_name(setup);
  if (sd.has(mask.c_str())) {
    const Node m = sd[mask.c_str()];
    if (m.has("rotation_deg")) s.mask_rotation_deg = m["rotation_deg"].vec<3>();
    if (m.has("translation_m")) s.mask_translation_m = m["translation_m"].vec<3>();
  }
  if (sd.has("principal_point_px")) s.principal_point_px = sd["principal_point_px"].vec<2>();
  if (sd.has("radial_distortion_k1_k2")) {  
    const Node k = sd["radial_distortion_k1_k2"];
    if (!k.is_array() || k.size() != 2) k.fail("expected an array of 2 numbers or nulls");
    if (!k.at(0).is_null()) s.k1 = k.at(0).number();  // null: that coefficient was held
    if (!k.at(1).is_null()) s.k2 = k.at(1).number();
  }
  if (sd.has("scale_factor_x")) s.scale_factor_x = sd["scale_factor_x"].number();
}

void read_camera(const Node& cam, StoredResult& r) {
  r.camera.focal_length_px = cam["focal_length_px"].positive();
  r.camera.principal_point_px = cam["principal_point_px"].vec<2>();
  if (cam.has("radial_distortion_k1_k2")) {
    const Eigen::Vector2d k = cam["radial_distortion_k1_k2"].vec<2>();
    r.camera.k1 = k.x();
    r.camera.k2 = k.y();
  }
  if (cam.has("scale_factor_x")) r.camera.scale_factor_x = cam["scale_factor_x"].positive();
  if (cam.has("pixel_size_m")) {
    const Node ps = cam["pixel_size_m"];
    const Eigen::Vector2d v = ps.vec<2>();
    if (!(v.x() > 0 && v.y() > 0)) ps.fail("pixel sizes must be positive");
    r.camera.pixel_size_m = v;
  }
  if (cam.has("image_size_px")) {
    r.image_width_px = cam["image_size_px"].at(0).integer(1);
    r.image_height_px = cam["image_size_px"].at(1).integer(1);
  }
}

void read_views(const Node& root, StoredResult& r) {
  if (root.has("views")) {
    const Node views = root["views"].array();
    for (std::size_t i = 0; i < views.size(); ++i) {
      r.views.push_back({views.at(i)["view"].integer(0), views.at(i)["rms_px"].number()});
    }
  }
  if (root.has("views_rejected")) {
    const Node rej = root["views_rejected"].array();
    for (std::size_t i = 0; i < rej.size(); ++i) {
      r.views_rejected.push_back({rej.at(i)["view"].integer(0), rej.at(i)["reason"].string()});
    }
  }
}

void read_leave_one_out(const Node& l, StoredResult& r) {
  core::LeaveOneOut loo;
  auto normalised = [](const Node& n) {
    return n.is_null() ? std::numeric_limits<double>::infinity() : n.number();
  };
  loo.max_rotation_deg = l["max_rotation_deg"].number();
  loo.max_translation_m = l["max_translation_m"].number();
  loo.max_normalised = normalised(l["max_normalised"]);
  loo.worst_view = l["worst_view"].integer(-1);
  const Node views = l["views"].array();
  for (std::size_t i = 0; i < views.size(); ++i) {
    const Node v = views.at(i);
    core::LeaveOneOutView e;
    e.view = v["view"].integer(0);
    e.rotation_deg = v["rotation_deg"].number();
    e.translation_m = v["translation_m"].number();
    e.normalised = normalised(v["normalised"]);
    if (v.has("refused")) e.refused = v["refused"].string();
    loo.views.push_back(e);
  }
  r.leave_one_out = std::move(loo);
}

void read_stages(const json& doc, const Node& root, StoredResult& r) {
  if (root.has("stages")) {
    const Node st = root["stages"];
    if (st.has("linear")) {
      const Node lin = st["linear"];
      core::LinearEstimate e;
      const std::string camera = core::camera_mount_name(r.setup), mask = core::mask_mount_name(r.setup);
      e.flange_T_camera = lin[camera.c_str()].pose();
      if (lin.has(mask.c_str())) e.base_T_mask = lin[mask.c_str()].pose();
      if (lin.has("focal_length_px")) e.focal_length_px = lin["focal_length_px"].number();
      if (lin.has("method")) e.method = lin["method"].string();
      r.linear = e;
    }
    if (st.has("refined")) r.refined = st["refined"].boolean();
  }
  if (root.has("solver")) {
    const Node s = root["solver"];
    core::RefineResult rr;
    if (s.has("iterations")) rr.iterations = s["iterations"].integer(0);
    if (s.has("converged")) rr.converged = s["converged"].boolean();
    if (s.has("huber_threshold_px")) rr.huber_threshold_px = s["huber_threshold_px"].number();
    if (s.has("residual_sigma_px")) rr.sigma_px = s["residual_sigma_px"].number();
    r.solver = rr;
  }
  if (doc.contains("validation") && doc["validation"].is_object() && doc["validation"].contains("leave_one_out")) {
    read_leave_one_out(root["validation"]["leave_one_out"], r);
  }
}

// The sections a newer solver adds, kept as rows; and every top-level key this reader does not
// know.
void read_sections(const json& doc, StoredResult& r) {
  auto take = [&](const char* key, std::optional<ResultSection>& out) {
    if (doc.contains(key)) out = section(doc[key], key);
  };
  take("error_budget", r.error_budget);
  take("verdict", r.verdict);
  take("weakest_direction", r.weakest_direction);
  take("notes", r.notes);
  take("noise", r.noise);
  take("jackknife", r.jackknife);
  if (doc["camera"].is_object() && doc["camera"].contains("model")) r.camera_model = section(doc["camera"]["model"], "camera.model");
  const json* loo = doc.contains("validation") && doc["validation"].is_object() && doc["validation"].contains("leave_one_out")
                        ? &doc["validation"]["leave_one_out"]
                        : nullptr;
  if (!r.jackknife && loo && loo->is_object() && loo->contains("jackknife")) {
    r.jackknife = section((*loo)["jackknife"], "validation.leave_one_out.jackknife");
  }
  static const std::set<std::string> known{"format", "setup", "flange_T_camera", "base_T_mask", "base_T_camera", "flange_T_mask", "camera", "stddev", "covariance",
                                           "reprojection_rms_px", "views_used", "points_used", "views", "views_rejected",
                                           "stages", "solver", "validation", "error_budget", "verdict", "weakest_direction",
                                           "notes", "noise", "jackknife"};
  for (const auto& [k, v] : doc.items()) {
    if (!known.count(k)) r.other_sections.push_back(section(v, k));
  }
}

}  // namespace

StoredResult parse_result(const std::string& text, const std::string& file) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for number overflow
    throw InputError(file, "", std::string("not valid JSON: ") + e.what());
  }
  Node root(doc, "", file);
  if (!doc.is_object()) root.fail("expected an object");
  const std::string format = root["format"].string();
  if (format != kResultFormat) {
    root["format"].fail("unsupported format \"" + format + "\" (this version reads \"" + kResultFormat + "\")");
  }
  StoredResult r;
  r.file = file;
  if (root.has("setup")) r.setup = parse_setup(root["setup"]);  // absent: written before eye_to_hand
  const std::string camera = core::camera_mount_name(r.setup), mask_key = core::mask_mount_name(r.setup);
  r.flange_T_camera = root[camera.c_str()].pose();
  const Node mask = root[mask_key.c_str()];
  r.base_T_mask = pose_with_extras(doc[mask_key], mask_key, file, {"estimated"});
  if (mask.has("estimated")) r.mask_pose_estimated = mask["estimated"].boolean();
  read_camera(root["camera"], r);
  read_stddev(root["stddev"], r.setup, r.stddev);
  if (doc.contains("covariance") && doc["covariance"].is_object() && doc["covariance"].contains(camera)) {
    const Node c = root["covariance"][camera.c_str()];
    if (!c.is_array() || c.size() != 36) c.fail("expected an array of 36 numbers (6 x 6, row-major)");
    Eigen::Matrix<double, 6, 6> m;
    for (int i = 0; i < 36; ++i) m(i / 6, i % 6) = c.at(static_cast<std::size_t>(i)).number();
    r.flange_T_camera_covariance = m;
  }
  if (doc.contains("covariance") && doc["covariance"].is_object() && doc["covariance"].contains("unknowns")) {
    const Node u = root["covariance"]["unknowns"];
    const Node names = u["names"], matrix = u["matrix"];
    if (!names.is_array() || names.size() < 6 || names.size() > 32) names.fail("expected an array of 6 to 32 names");
    const std::size_t n = names.size();
    if (!matrix.is_array() || matrix.size() != n * n) matrix.fail("expected an array of " + std::to_string(n * n) + " numbers (" + std::to_string(n) + " x " + std::to_string(n) + ", row-major)");
    UnknownsCovariance c;
    for (std::size_t i = 0; i < n; ++i) c.names.push_back(names.at(i).string());
    c.matrix.resize(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
    for (std::size_t i = 0; i < n * n; ++i) c.matrix(static_cast<Eigen::Index>(i / n), static_cast<Eigen::Index>(i % n)) = matrix.at(i).number();
    r.unknowns_covariance = std::move(c);
  }
  if (root.has("reprojection_rms_px")) r.reprojection_rms_px = root["reprojection_rms_px"].number();
  if (root.has("views_used")) r.views_used = root["views_used"].integer(0);
  if (root.has("points_used")) r.points_used = root["points_used"].integer(0);
  read_views(root, r);
  read_stages(doc, root, r);
  read_sections(doc, r);
  return r;
}

core::StoredModel stored_model(const StoredResult& r) {
  core::StoredModel m;
  m.setup = r.setup;
  m.flange_T_camera = r.flange_T_camera;
  m.base_T_mask = r.base_T_mask;
  m.mask_pose_estimated = r.mask_pose_estimated;
  m.camera = r.camera;
  if (!r.unknowns_covariance) {
    throw InputError(r.file, "covariance.unknowns",
                     "absent: the result was written before checks existed, or by a linear-only solve; calibrate again to check it");
  }
  m.names = r.unknowns_covariance->names;
  m.covariance = r.unknowns_covariance->matrix;
  auto noise = [&](const std::string& key) {
    if (r.noise) {
      for (const auto& [k, v] : r.noise->rows) {
        if (k == key) {
          try {
            return std::stod(v);
          } catch (const std::exception&) {
            break;
          }
        }
      }
    }
    throw InputError(r.file, "noise." + key, "absent or not a number: a check needs the result's noise estimates");
  };
  m.pixel_sigma_px = noise("pixel_sigma_px");
  m.flange.translation_m = noise("flange_translation_sigma_m");
  m.flange.rotation_deg = noise("flange_rotation_sigma_deg");
  // The variance estimates' degrees of freedom (absent in older files: taken as known).
  auto row = [&](const std::string& key) -> std::optional<std::string> {
    if (r.noise) {
      for (const auto& [k, v] : r.noise->rows) {
        if (k == key) return v;
      }
    }
    return std::nullopt;
  };
  auto dof = [&](const std::string& key) {
    const auto v = row(key);
    if (!v) return 0.0;
    try {
      const double x = std::stod(*v);
      return std::isfinite(x) && x > 0 ? x : 0.0;
    } catch (const std::exception&) {
      throw InputError(r.file, "noise." + key, "not a number");
    }
  };
  m.pixel_dof = dof("redundancy.pixel");
  const std::string origin = row("flange_origin").value_or("estimated");
  if (origin == "estimated" || origin == "estimated_with_prior") {
    m.flange_rotation_dof = dof("redundancy.flange_rotation");
    m.flange_translation_dof = dof("redundancy.flange_translation");
  }
  return m;
}

}  // namespace handeye::io
