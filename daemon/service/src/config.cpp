#include "handeye/service/config.hpp"

#include <arpa/inet.h>
#include <sys/stat.h>
#include <sys/un.h>

#include <toml++/toml.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>

#include <set>
#include <sstream>

#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"

namespace handeye::service {

namespace {

constexpr std::size_t kSunPathBytes = sizeof(sockaddr_un::sun_path);

// A table with its dotted name; every read marks the key as known, so leftovers are unknown keys.
class Table {
 public:
  Table(const toml::table* t, std::string name, const std::string& file) : t_(t), name_(std::move(name)), file_(file) {}

  [[noreturn]] void fail(const std::string& key, const std::string& value, const std::string& rule) const {
    throw ConfigError(file_ + ": " + full(key) + (value.empty() ? "" : " = " + value) + ": " + rule);
  }
  std::string full(const std::string& key) const { return name_.empty() ? key : name_ + "." + key; }

  const toml::node* get(const std::string& key) {
    seen_.insert(key);
    return t_ ? t_->get(key) : nullptr;
  }

  std::optional<double> number(const std::string& key, double min, double max) {
    const toml::node* n = get(key);
    if (!n) return std::nullopt;
    double v;
    if (auto i = n->value<int64_t>(); i && n->is_integer()) {
      v = static_cast<double>(*i);
    } else if (auto d = n->value<double>(); d && n->is_floating_point()) {
      v = *d;
    } else {
      fail(key, describe(n), "must be a number");
    }
    if (!(v >= min && v <= max)) fail(key, describe(n), "must be in [" + num(min) + ", " + num(max) + "]");
    return v;
  }
  void number(const std::string& key, double& out, double min, double max) {
    if (auto v = number(key, min, max)) out = *v;
  }
  void integer(const std::string& key, int& out, int min, int max) {
    const toml::node* n = get(key);
    if (!n) return;
    if (!n->is_integer()) fail(key, describe(n), "must be an integer");
    const auto v = *n->value<int64_t>();
    if (v < min || v > max) fail(key, describe(n), "must be in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    out = static_cast<int>(v);
  }
  void integer64(const std::string& key, std::int64_t& out, std::int64_t min, std::int64_t max) {
    const toml::node* n = get(key);
    if (!n) return;
    if (!n->is_integer()) fail(key, describe(n), "must be an integer");
    const auto v = *n->value<int64_t>();
    if (v < min || v > max) fail(key, describe(n), "must be in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    out = v;
  }
  void boolean(const std::string& key, bool& out) {
    const toml::node* n = get(key);
    if (!n) return;
    if (!n->is_boolean()) fail(key, describe(n), "must be true or false");
    out = *n->value<bool>();
  }
  void millis(const std::string& key, std::chrono::milliseconds& out, int min, int max) {
    int v = static_cast<int>(out.count());
    integer(key, v, min, max);
    out = std::chrono::milliseconds(v);
  }
  void string(const std::string& key, std::string& out, std::initializer_list<const char*> allowed = {}) {
    const toml::node* n = get(key);
    if (!n) return;
    if (!n->is_string()) fail(key, describe(n), "must be a string");
    const std::string v = *n->value<std::string>();
    if (allowed.size()) {
      std::string list;
      bool ok = false;
      for (const char* a : allowed) {
        ok |= v == a;
        list += (list.empty() ? "" : ", ") + std::string(a);
      }
      if (!ok) fail(key, "\"" + v + "\"", "must be one of " + list);
    }
    out = v;
  }
  void path(const std::string& key, std::filesystem::path& out, const std::filesystem::path& base) {
    const toml::node* n = get(key);
    if (!n) return;
    std::string s;
    string(key, s);
    if (s.empty()) fail(key, "\"\"", "must not be empty (leave the key out for the default)");
    std::filesystem::path p = s;
    out = p.is_absolute() ? p : base / p;
  }
  // A path a Unix socket is bound or connected to: sockaddr_un holds 107 bytes and a NUL.
  void socket_path(const std::string& key, std::filesystem::path& out, const std::filesystem::path& base) {
    path(key, out, base);
    if (out.string().size() >= kSunPathBytes) {
      fail(key, "\"" + out.string() + "\"",
           "is " + std::to_string(out.string().size()) + " bytes long: a Unix socket path holds at most " + std::to_string(kSunPathBytes - 1));
    }
  }
  template <int N>
  std::optional<Eigen::Matrix<double, N, 1>> vec(const std::string& key) {
    const toml::node* n = get(key);
    if (!n) return std::nullopt;
    const toml::array* a = n->as_array();
    if (!a || a->size() != N) fail(key, describe(n), "must be an array of " + std::to_string(N) + " numbers");
    Eigen::Matrix<double, N, 1> v;
    for (int i = 0; i < N; ++i) {
      const toml::node* e = a->get(static_cast<std::size_t>(i));
      if (auto d = e->value<double>()) {
        v[i] = *d;
      } else {
        fail(key, describe(n), "must be an array of " + std::to_string(N) + " numbers");
      }
      if (!std::isfinite(v[i])) fail(key, describe(n), "must be finite");
    }
    return v;
  }
  std::optional<core::Pose> pose(const std::string& key) {
    const toml::node* n = get(key);
    if (!n) return std::nullopt;
    Table sub = table(key);
    const auto t = sub.vec<3>("translation_m");
    const auto q = sub.vec<4>("quaternion_xyzw");
    if (!t || !q) fail(key, "", "needs translation_m = [x, y, z] and quaternion_xyzw = [x, y, z, w]");
    if (std::abs(q->norm() - 1.0) > 1e-3) sub.fail("quaternion_xyzw", describe(sub.get("quaternion_xyzw")), "must have unit norm");
    sub.finish();
    return core::pose_from_translation_quaternion(*t, *q);
  }
  Table table(const std::string& key) {
    const toml::node* n = get(key);
    if (n && !n->is_table()) fail(key, describe(n), "must be a table");
    return Table(n ? n->as_table() : nullptr, full(key), file_);
  }
  void finish() const {
    if (!t_) return;
    for (const auto& [k, v] : *t_) {
      (void)v;
      if (!seen_.count(std::string(k.str()))) fail(std::string(k.str()), "", "unknown key");
    }
  }

 private:
  static std::string num(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  }
  static std::string describe(const toml::node* n) {
    std::ostringstream s;
    if (n->is_string()) {
      s << '"' << *n->value<std::string>() << '"';
    } else if (n->is_table()) {
      s << "{...}";
    } else if (n->is_array()) {
      s << *n->as_array();
    } else if (n->is_integer()) {
      s << *n->value<int64_t>();
    } else if (n->is_floating_point()) {
      s << *n->value<double>();
    } else if (n->is_boolean()) {
      s << (*n->value<bool>() ? "true" : "false");
    }
    return s.str();
  }

  const toml::table* t_;
  std::string name_;
  const std::string& file_;
  std::set<std::string> seen_;
};

// "flange_t_camera" (eye_in_hand), "flange_t_mask" (eye_to_hand): the given translation of what the
// flange carries (io::flange_mount_name) is procedure.<this>_x_m, _y_m, _z_m.
std::string given_translation_prefix(core::Setup setup) {
  return setup == core::Setup::kEyeInHand ? "flange_t_camera" : "flange_t_mask";
}

// limits.rotation "none" or "about_z" with the mask not taught: the views cannot determine the
// flange-carried transform's position (none: all of it; about_z: its component along the turn axis
// in the flange frame), so the run would move the robot only to be refused (core/calibrate.hpp).
// Refused here unless the values are given (flange_T_camera's in eye_in_hand, flange_T_mask's in
// eye_to_hand). For about_z the component is the flange axis nearest R_start^T e_z: the start pose
// is read from the robot at run time, so this file cannot name it; here at least one component is
// required, and the solve names the one it needs (CalibrationError::parameters()) if it is not given.
void check_rotation_freedom(const std::string& fname, const Config& c) {
  if (c.base_T_mask || c.limits.plan.rotation == core::RotationFreedom::kFree) return;
  const std::string mount = io::flange_mount_name(c.setup);
  const std::string what = c.setup == core::Setup::kEyeInHand ? "camera" : "mask";
  const std::string key = "procedure." + given_translation_prefix(c.setup);
  const std::string teach = "teach mask." + core::mask_mount_name(c.setup) + ", or give " + key;
  const std::string cell = c.setup == core::Setup::kEyeInHand ? "" : " with setup = \"eye_to_hand\"";
  const auto& g = c.procedure.given_flange_translation_m;
  if (c.limits.plan.rotation == core::RotationFreedom::kNone && !(g[0] && g[1] && g[2])) {
    throw ConfigError(fname + ": limits.rotation = \"none\"" + cell + " with mask." + core::mask_mount_name(c.setup) +
                      " not taught: the " + what + "'s position on the flange (" + mount +
                      ".tx, ty, tz) is not observable from views that only translate; " + teach + "_x_m, _y_m and _z_m");
  }
  if (c.limits.plan.rotation == core::RotationFreedom::kAboutBaseZ && !(g[0] || g[1] || g[2])) {
    throw ConfigError(fname + ": limits.rotation = \"about_z\"" + cell + " with mask." + core::mask_mount_name(c.setup) +
                      " not taught: the " + what + "'s position along the turn axis (base z) is not observable; " + teach +
                      "_z_m if the flange z axis is vertical at the start pose (" + mount +
                      ".tz, a SCARA), else _x_m or _y_m, the flange axis nearest base z there. Which one that is depends "
                      "on the start pose, read from the robot at run time: this file must give at least one, and a "
                      "calibration whose views need another is refused by its solve (the robot has moved by then), naming it");
  }
}

// procedure.flange_t_camera_x_m, _y_m, _z_m (eye_in_hand) or procedure.flange_t_mask_* (eye_to_hand);
// the other set is refused by name, naming the right key.
void read_given_translation(Table& proc, Config& c) {
  const std::string prefix = given_translation_prefix(c.setup);
  const std::string other = given_translation_prefix(c.setup == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand);
  const char* const axes[3] = {"_x_m", "_y_m", "_z_m"};
  for (std::size_t i = 0; i < 3; ++i) {
    if (proc.get(other + axes[i])) {
      proc.fail(other + axes[i], "", "not a key with setup = \"" + core::to_string(c.setup) + "\": " + io::flange_mount_name(c.setup) +
                                         "'s translation is procedure." + prefix + axes[i]);
    }
    c.procedure.given_flange_translation_m[i] = proc.number(prefix + axes[i], -2.0, 2.0);
  }
}

}  // namespace

namespace {

// What every section's reader needs: the top table, the configuration it fills, the folder
// relative paths are resolved against, and the file's name for messages.
struct Section {
  Table& top;
  Config& c;
  std::filesystem::path base;
  std::string fname;
};

void read_robot(const Section& s) {
  Config& c = s.c;
  const std::filesystem::path& base = s.base;
  Table robot = s.top.table("robot");
  robot.string("link", c.robot.link, {"modbus", "can"});
  robot.string("preset", c.robot.preset);
  robot.path("map", c.robot.map_file, base);
  robot.string("host", c.robot.host);
  robot.integer("port", c.robot.port, 1, 65535);
  robot.integer("unit_id", c.robot.unit_id, 0, 255);
  robot.string("can_interface", c.robot.can_interface);
  robot.socket_path("can_socket", c.robot.can_socket, base);
  robot.millis("response_timeout_ms", c.robot.response_timeout, 10, 10000);
  robot.millis("poll_period_ms", c.robot.poll_period, 2, 1000);
  robot.millis("stale_after_ms", c.robot.stale_after, 10, 60000);
  c.robot.flange_T_tcp = robot.pose("flange_T_tcp");
  robot.number("pose_sigma_m", c.robot.pose_sigma_m, 0.0, 0.01);
  robot.number("pose_sigma_deg", c.robot.pose_sigma_deg, 0.0, 1.0);
  robot.finish();
}

void read_camera(const Section& s) {
  Config& c = s.c;
  const std::filesystem::path& base = s.base;
  const std::string& fname = s.fname;
  Table cam = s.top.table("camera");
  cam.string("kind", c.camera.kind, {"gige", "v4l2", "files"});
  cam.string("address", c.camera.address);
  cam.string("device", c.camera.device);
  cam.path("directory", c.camera.directory, base);
  cam.millis("grab_timeout_ms", c.camera.grab_timeout, 10, 60000);
  cam.integer("width_px", c.camera.width_px, 16, 20000);
  cam.integer("height_px", c.camera.height_px, 16, 20000);
  cam.number("focal_length_px", c.camera.focal_length_px, 1.0, 1e6);
  const auto pp = cam.vec<2>("principal_point_px");
  cam.string("trigger", c.camera.trigger, {"free_run", "software"});
  c.camera.exposure_us = cam.number("exposure_us", 1.0, 1e7);
  c.camera.gain_db = cam.number("gain_db", -50, 100);
  cam.millis("watch_period_ms", c.camera.watch_period, 100, 60000);
  cam.millis("reopen_backoff_ms", c.camera.reopen_backoff, 50, 60000);
  cam.millis("reopen_backoff_max_ms", c.camera.reopen_backoff_max, 50, 600000);
  if (c.camera.reopen_backoff_max < c.camera.reopen_backoff) {
    cam.fail("reopen_backoff_max_ms", std::to_string(c.camera.reopen_backoff_max.count()),
             "must not be below camera.reopen_backoff_ms (" + std::to_string(c.camera.reopen_backoff.count()) + ")");
  }
  cam.finish();
  if (c.camera.width_px == 0 || c.camera.height_px == 0) throw ConfigError(fname + ": camera.width_px, camera.height_px: required");
  if (c.camera.focal_length_px == 0) throw ConfigError(fname + ": camera.focal_length_px: required (the initial guess, px)");
  c.camera.principal_point_px = pp ? *pp : Eigen::Vector2d((c.camera.width_px - 1) / 2.0, (c.camera.height_px - 1) / 2.0);
  if (pp && !((*pp)[0] >= 0 && (*pp)[0] <= c.camera.width_px - 1 && (*pp)[1] >= 0 && (*pp)[1] <= c.camera.height_px - 1)) {
    std::ostringstream v;
    v << "[" << (*pp)[0] << ", " << (*pp)[1] << "]";
    throw ConfigError(fname + ": camera.principal_point_px = " + v.str() + ": must lie inside the image (x in [0, " +
                      std::to_string(c.camera.width_px - 1) + "], y in [0, " + std::to_string(c.camera.height_px - 1) +
                      "] for camera.width_px = " + std::to_string(c.camera.width_px) + ", camera.height_px = " +
                      std::to_string(c.camera.height_px) + ")");
  }
  if (c.camera.kind == "files" && c.camera.directory.empty()) throw ConfigError(fname + ": camera.directory: required when camera.kind = \"files\"");
}

void read_mask(const Section& s) {
  Config& c = s.c;
  const std::string& fname = s.fname;
  Table mask = s.top.table("mask");
  std::string type = "modified_circle_grid";
  mask.string("type", type, {"dot_grid", "modified_circle_grid", "chessboard"});
  c.mask.type = vision::parse_mask_type(type);
  mask.integer("rows", c.mask.rows, 2, 1000);
  mask.integer("cols", c.mask.cols, 2, 1000);
  mask.number("pitch_m", c.mask.pitch_m, 1e-4, 10.0);
  mask.number("dot_diameter_m", c.mask.dot_diameter_m, 0.0, 10.0);
  mask.number("origin_dot_diameter_m", c.mask.origin_dot_diameter_m, 0.0, 10.0);
  // The taught mask pose is the mask's mount: base_T_mask, or flange_T_mask in eye_to_hand (the
  // other key is refused by name).
  const std::string mount = core::mask_mount_name(c.setup);
  const std::string other = core::mask_mount_name(c.setup == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand);
  if (mask.get(other)) {
    mask.fail(other, "", "not a key with setup = \"" + core::to_string(c.setup) + "\": the taught mask pose is mask." + mount);
  }
  c.base_T_mask = mask.pose(mount);
  mask.finish();
  if (c.mask.rows == 0 || c.mask.cols == 0 || c.mask.pitch_m == 0) throw ConfigError(fname + ": mask.rows, mask.cols, mask.pitch_m: required");
  try {
    c.mask.validate();
  } catch (const std::invalid_argument& e) {
    throw ConfigError(fname + ": " + e.what());
  }
}

void read_limits(const Section& s) {
  Config& c = s.c;
  const std::string& fname = s.fname;
  Table lim = s.top.table("limits");
  if (auto v = lim.vec<3>("workspace_min_m")) c.limits.plan.workspace_min_m = *v;
  if (auto v = lim.vec<3>("workspace_max_m")) c.limits.plan.workspace_max_m = *v;
  lim.number("max_distance_from_start_m", c.limits.plan.max_distance_from_start_m, 0.0, 5.0);
  lim.number("max_rotation_from_start_deg", c.limits.plan.max_rotation_from_start_deg, 0.0, 180.0);
  std::string rotation = core::to_string(c.limits.plan.rotation);
  lim.string("rotation", rotation, {"free", "none", "about_z"});
  c.limits.plan.rotation = *core::rotation_freedom_from_string(rotation);
  lim.number("max_speed_m_s", c.limits.max_speed_m_s, 1e-4, 5.0);
  lim.number("jog_max_step_m", c.limits.jog_max_step_m, 0.0, 1.0);
  lim.number("jog_max_step_deg", c.limits.jog_max_step_deg, 0.0, 90.0);
  lim.finish();
  for (int i = 0; i < 3; ++i) {
    if (!(c.limits.plan.workspace_min_m[i] < c.limits.plan.workspace_max_m[i])) {
      throw ConfigError(fname + ": limits.workspace_min_m, limits.workspace_max_m: every minimum must be below its maximum (axis " +
                        std::string(1, "xyz"[i]) + ")");
    }
  }
}

void read_procedure(const Section& s) {
  Config& c = s.c;
  const std::string& fname = s.fname;
  Table proc = s.top.table("procedure");
  std::string plan = "auto";
  proc.string("plan", plan, {"auto", "adaptive", "fixed", "translations", "tilted"});
  if (plan == "tilted") c.procedure.plan.kind = core::PlanOptions::Kind::kTilted;
  proc.integer("views", c.procedure.plan.views, 3, 200);
  proc.number("translation_m", c.procedure.plan.translation_m, 0.001, 1.0);
  proc.number("tilt_deg", c.procedure.plan.tilt_deg, 1.0, 60.0);
  proc.number("margin_px", c.procedure.plan.margin_px, 0.0, 1000.0);
  proc.number("speed_m_s", c.procedure.speed_m_s, 1e-4, 5.0);
  proc.millis("settle_ms", c.procedure.settle, 0, 10000);
  proc.millis("move_timeout_ms", c.procedure.move_timeout, 100, 600000);
  proc.integer("min_views", c.procedure.min_views, 3, 200);
  proc.integer("max_frameless_views", c.procedure.max_frameless_views, 1, 200);
  proc.number("target_rotation_deg", c.procedure.target_rotation_deg, 0.0, 10.0);
  proc.number("target_translation_m", c.procedure.target_translation_m, 0.0, 0.1);
  proc.number("max_reprojection_rms_px", c.procedure.max_reprojection_rms_px, 0.01, 100.0);
  proc.number("max_leave_one_out_sigma", c.procedure.max_leave_one_out_sigma, 0.0, 1000.0);
  // The camera mount's guess, for planning: flange_T_camera_guess, or base_T_camera_guess in
  // eye_to_hand (the other key is refused by name).
  const std::string guess = core::camera_mount_name(c.setup) + "_guess";
  const std::string other_guess =
      core::camera_mount_name(c.setup == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand) + "_guess";
  if (proc.get(other_guess)) proc.fail(other_guess, "", "not a key with setup = \"" + core::to_string(c.setup) + "\": the guess is procedure." + guess);
  if (auto g = proc.pose(guess)) c.procedure.flange_T_camera_guess = *g;
  read_given_translation(proc, c);
  proc.finish();
  check_rotation_freedom(fname, c);
  if (c.procedure.speed_m_s > c.limits.max_speed_m_s) {
    throw ConfigError(fname + ": procedure.speed_m_s = " + std::to_string(c.procedure.speed_m_s) +
                      ": must not exceed limits.max_speed_m_s (" + std::to_string(c.limits.max_speed_m_s) + ")");
  }
  if (c.procedure.min_views > c.procedure.plan.views) {
    throw ConfigError(fname + ": procedure.min_views: must not exceed procedure.views");
  }
  c.procedure.plan.kind = plan == "tilted" ? core::PlanOptions::Kind::kTilted : core::PlanOptions::Kind::kTranslations;
  c.procedure.force_plan_kind = plan == "translations" || plan == "tilted";
  // auto is the adaptive plan in both set-ups (it reaches the fixed plans' stddevs in fewer views:
  // docs/benchmarks.md, eye_in_hand and eye_to_hand); the seed views' plan kind, and fixed's,
  // follow the mask (core/next_view.hpp).
  c.procedure.plan.adaptive = plan == "adaptive" || plan == "auto";
}

void read_verify(const Section& s) {
  Config& c = s.c;
  Table verify = s.top.table("verify");
  verify.integer("views", c.verify.views, 1, 20);
  verify.number("min_separation_m", c.verify.min_separation_m, 0.0, 1.0);
  verify.number("min_separation_deg", c.verify.min_separation_deg, 0.0, 90.0);
  verify.number("false_alarm_rate", c.verify.false_alarm_rate, 1e-6, 0.2);
  verify.finish();
}

void read_storage(const Section& s) {
  Config& c = s.c;
  const std::filesystem::path& base = s.base;
  Table storage = s.top.table("storage");
  storage.path("state_dir", c.state_dir, base);
  storage.path("presets_dir", c.presets_dir, base);
  storage.integer("export_max_files_per_peer", c.exports.max_files_per_peer, 1, 100000);
  storage.integer64("export_max_bytes_per_peer", c.exports.max_bytes_per_peer, 1024, 1ll << 40);
  storage.integer64("exports_max_bytes", c.exports.max_bytes, 1024, 1ll << 40);
  storage.finish();
}

void read_control(const Section& s) {
  Config& c = s.c;
  const std::filesystem::path& base = s.base;
  Table control = s.top.table("control");
  control.socket_path("socket", c.control.socket, base);
  control.string("group", c.control.group);
  std::string mode = "0660";
  control.string("mode", mode);
  try {
    std::size_t used = 0;
    const unsigned long m = std::stoul(mode, &used, 8);
    if (used != mode.size() || m > 0777) throw std::invalid_argument("mode");
    c.control.mode = static_cast<unsigned>(m);
  } catch (const std::exception&) {
    control.fail("mode", "\"" + mode + "\"", "must be an octal file mode such as \"0660\"");
  }
  control.integer("max_clients", c.control.max_clients, 1, 1024);
  int max_req = static_cast<int>(c.control.max_request_bytes);
  control.integer("max_request_bytes", max_req, 256, 16 << 20);
  c.control.max_request_bytes = static_cast<std::size_t>(max_req);
  control.millis("idle_timeout_ms", c.control.idle_timeout, 0, 86400000);
  if (c.control.idle_timeout.count() > 0 && c.control.idle_timeout.count() < 1000) {
    control.fail("idle_timeout_ms", std::to_string(c.control.idle_timeout.count()), "must be 0 (never) or at least 1000");
  }
  control.millis("auth_timeout_ms", c.control.auth_timeout, 100, 600000);
  control.integer("log_lines_per_source", c.control.log_lines_per_source, 1, 100000);
  control.integer("log_lines_total", c.control.log_lines_total, 1, 1000000);
  std::int64_t max_out = static_cast<std::int64_t>(c.control.max_output_bytes);
  control.integer64("max_output_bytes", max_out, 65536, 1ll << 30);
  c.control.max_output_bytes = static_cast<std::size_t>(max_out);
  control.integer("max_queued_requests", c.control.max_queued_requests, 1, 1024);
  control.integer("tcp_port", c.control.tcp_port, 0, 65535);
  control.boolean("tcp_allow_remote", c.control.tcp_allow_remote);
  control.string("tcp_address", c.control.tcp_address);
  {
    std::array<unsigned char, 16> b{};
    const std::string& a = c.control.tcp_address;
    if (::inet_pton(AF_INET, a.c_str(), b.data()) != 1 && ::inet_pton(AF_INET6, a.c_str(), b.data()) != 1) {
      control.fail("tcp_address", "\"" + a + "\"", "must be a numeric IPv4 or IPv6 address such as \"127.0.0.1\" or \"::1\"");
    }
    if (!c.control.tcp_allow_remote && !is_loopback_address(a)) {
      control.fail("tcp_address", "\"" + a + "\"",
                   "is not a loopback address: peers on other hosts could reach the robot; set control.tcp_allow_remote = true "
                   "to listen there anyway");
    }
  }
  control.path("token_file", c.control.token_file, base);
  if (c.control.tcp_port != 0 && c.control.token_file.empty()) {
    control.fail("token_file", "", "required when control.tcp_port is set (the file holding the token TCP clients must send)");
  }
  control.finish();
}

void read_export(const Section& s) {
  Config& c = s.c;
  Table exports = s.top.table("export");  // frame names of the exported files
  for (auto [key, name] : {std::pair{"base_frame", &c.export_frames.base}, std::pair{"flange_frame", &c.export_frames.flange},
                           std::pair{"camera_frame", &c.export_frames.camera}, std::pair{"mask_frame", &c.export_frames.mask}}) {
    exports.string(key, *name);
    if (const std::string problem = io::frame_name_problem(*name); !problem.empty()) exports.fail(key, "\"" + *name + "\"", problem);
  }
  if (c.export_frames.flange == c.export_frames.camera) {
    exports.fail("camera_frame", "\"" + c.export_frames.camera + "\"", "must differ from export.flange_frame (the joint connects two links)");
  }
  exports.finish();
}

void read_log(const Section& s) {
  Config& c = s.c;
  Table log = s.top.table("log");
  log.string("level", c.log_level, {"trace", "debug", "info", "warn", "error", "critical", "off"});
  log.finish();
}

}  // namespace

Config parse_config(const std::string& text, const std::filesystem::path& file) {
  const std::string fname = file.string();
  toml::table root;
  try {
    root = toml::parse(text, fname);
  } catch (const toml::parse_error& e) {
    std::ostringstream s;
    s << fname << ":" << e.source().begin.line << ":" << e.source().begin.column << ": not valid TOML: " << e.description();
    throw ConfigError(s.str());
  }
  Config c;
  c.file = file;
  const std::filesystem::path base = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  Table top(&root, "", fname);
  const Section sec{top, c, base, fname};
  std::string setup = core::to_string(c.setup);  // top-level: where the camera is (before any table)
  top.string("setup", setup, {"eye_in_hand", "eye_to_hand"});
  c.setup = *core::setup_from_string(setup);
  read_robot(sec);
  read_camera(sec);
  read_mask(sec);
  read_limits(sec);
  read_procedure(sec);
  read_verify(sec);
  read_storage(sec);
  read_control(sec);
  read_export(sec);
  read_log(sec);
  top.finish();
  return c;
}

Config load_config(const std::filesystem::path& file) {
  std::string text;
  try {
    text = io::read_file(file);
  } catch (const std::exception& e) {
    throw ConfigError(e.what());
  }
  Config c = parse_config(text, file);
  check_paths(c);
  load_token(c);
  return c;
}

void check_speed_resolution(const Config& c, const robot::SpeedResolution& r) {
  const auto check = [&](const char* key, double v, const char* consequence) {
    if (robot::check_speed_resolution(v, r).ok()) return;
    std::ostringstream s;
    s << c.file.string() << ": " << key << " = " << v << ": below the speed resolution of the robot link, " << r.step_m_s
      << " m/s (" << r.source << "): " << consequence;
    throw ConfigError(s.str());
  };
  check("procedure.speed_m_s", c.procedure.speed_m_s, "every move would be commanded as 0");
  check("limits.max_speed_m_s", c.limits.max_speed_m_s, "no move could be commanded");
}

void check_paths(const Config& c) {
  const std::string where = c.file.string() + ": ";
  struct stat st {};
  if (::lstat(c.control.socket.c_str(), &st) == 0 && !S_ISSOCK(st.st_mode)) {
    const char* what = S_ISREG(st.st_mode) ? "a regular file" : S_ISDIR(st.st_mode) ? "a directory" : S_ISLNK(st.st_mode) ? "a symbolic link" : "a special file";
    throw ConfigError(where + "control.socket = \"" + c.control.socket.string() + "\": exists and is " + what +
                      ", not a socket: handeyed never removes it (choose another path, or remove it yourself)");
  }
  if (::stat(c.state_dir.c_str(), &st) == 0 && !S_ISDIR(st.st_mode)) {
    throw ConfigError(where + "storage.state_dir = \"" + c.state_dir.string() + "\": exists and is not a directory");
  }
}

bool is_loopback_address(const std::string& address) {
  std::array<unsigned char, 16> b{};
  if (::inet_pton(AF_INET, address.c_str(), b.data()) == 1) return b[0] == 127;
  if (::inet_pton(AF_INET6, address.c_str(), b.data()) != 1) return false;
  static constexpr std::array<unsigned char, 16> kLoopback{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
  static constexpr std::array<unsigned char, 12> kMapped{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff};
  if (b == kLoopback) return true;
  return std::equal(kMapped.begin(), kMapped.end(), b.begin()) && b[12] == 127;
}

void load_token(Config& c) {
  if (c.control.tcp_port == 0) return;
  const std::string where = c.file.string() + ": control.token_file = \"" + c.control.token_file.string() + "\": ";
  struct stat st {};
  if (::stat(c.control.token_file.c_str(), &st) != 0) throw ConfigError(where + "cannot read it: " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw ConfigError(where + "must be a regular file");
  if ((st.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw ConfigError(where + "is accessible by group or others (mode " + mode + "): the token must be private to the service (chmod 600)");
  }
  std::string token;
  try {
    token = io::read_file(c.control.token_file);
  } catch (const std::exception& e) {
    throw ConfigError(where + "cannot read it: " + e.what());
  }
  while (!token.empty() && (token.back() == '\n' || token.back() == '\r')) token.pop_back();
  if (std::any_of(token.begin(), token.end(), [](char ch) { return static_cast<unsigned char>(ch) < 0x20 || ch == 0x7f; })) {
    throw ConfigError(where + "must hold one line of printable characters (the token)");
  }
  if (token.size() < 16) {
    throw ConfigError(where + "the token is " + std::to_string(token.size()) + " characters long: at least 16 are required");
  }
  // An auth line with the longest token, every character escaped, fits the smallest request bound.
  if (token.size() > 100) throw ConfigError(where + "the token is longer than 100 characters");
  c.control.token = std::move(token);
}

}  // namespace handeye::service
