// System tests: handeye-sim (robot on Modbus/TCP and GigE camera, 127.0.0.1), handeyed and
// handeyectl as separate processes, as an operator runs them; the systemd unit; sd_notify.
#include <arpa/inet.h>
#include <fcntl.h>
#include <grp.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <chrono>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "../support/private_tmpfs.hpp"

#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/service/config.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build
#include "../support/process.hpp"

using namespace handeye;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

// A test's verdict must not depend on how loaded the machine is: every wait below ends as soon as
// what it waits for happens, so its bound is generous, a failure only when it never happens.
constexpr std::chrono::seconds kEventually{60};

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_system_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

using test::Process;  // tests/support/process.hpp

struct CmdRun {
  int status;
  std::string out;
};
CmdRun run(const std::string& cmd) {
  CmdRun r{-1, {}};
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  std::array<char, 4096> b{};
  while (p && std::fgets(b.data(), b.size(), p)) r.out += b.data();
  const int st = p ? ::pclose(p) : -1;
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

bool wait_for_file(const fs::path& p, std::chrono::milliseconds timeout) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < until) {
    std::error_code ec;
    if (fs::exists(p, ec) && fs::file_size(p, ec) > 0) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

// Rewrites handeye-sim's handeyed configuration with generous link and camera timing: the
// simulated controller and camera run on the machine under test, so a loaded machine delays them
// as it would never delay a real controller or camera (seen: 1.3 s per frame and Modbus replies
// later than 250 ms at a load average of 18 on 2 cores). Modbus response timeout 2 s, grab
// timeout 20 s, and a copy of the register map with a 5 s heartbeat bound. The product's defaults
// are what the tests of the driver and the configuration check.
void generous_timing(const fs::path& config) {
  std::string text = io::read_file(config);
  auto insert_after = [&](const std::string& header, const std::string& line) {
    const auto at = text.find(header);
    if (at != std::string::npos) text.insert(at + header.size(), line);
  };
  insert_after("[robot]\n", "response_timeout_ms = 2000\nstale_after_ms = 2000\n");
  insert_after("[camera]\n", "grab_timeout_ms = 20000\n");
  std::smatch m;
  const std::string copy = text;
  if (std::regex_search(copy, m, std::regex("\nmap = \"([^\"]+)\""))) {
    const fs::path generous_map = config.parent_path() / "map_generous_heartbeat.toml";
    io::write_file_atomic(generous_map, std::regex_replace(io::read_file(m[1].str()), std::regex("stale_after_ms = [0-9]+"), "stale_after_ms = 5000"));
    text.replace(static_cast<std::size_t>(m.position(1)), static_cast<std::size_t>(m.length(1)), generous_map.string());
  }
  io::write_file_atomic(config, text);
}

std::string ctl(const fs::path& dir) { return std::string(HANDEYECTL_PATH) + " --socket " + (dir / "control.sock").string(); }

// One raw line to the control socket, the first line back.
std::string raw_request(const fs::path& socket_path, const std::string& line) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, socket_path.c_str(), sizeof addr.sun_path - 1);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return "connect failed";
  }
  const std::string l = line + "\n";
  (void)::send(fd, l.data(), l.size(), MSG_NOSIGNAL);
  timeval tv{30, 0};  // a reply ends the wait
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  std::string out;
  char buf[4096];
  while (out.find('\n') == std::string::npos) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    out.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return out;
}

// Until the daemon answers a status request on its control socket. Asked on the socket directly:
// a handeyectl process per try cost a third of a CPU second under the sanitizers (145 shared
// libraries to map and relocate), taken from the daemon while it started. `handeyectl status`
// itself is checked where the tests use the client.
bool wait_for_daemon(const fs::path& dir) {
  const auto until = std::chrono::steady_clock::now() + kEventually;
  while (std::chrono::steady_clock::now() < until) {
    if (raw_request(dir / "control.sock", R"({"cmd": "status"})").find("\"ok\":true") != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

bool wait_for_log(const fs::path& log, const std::string& text);

// Temporary files of interrupted writes anywhere under dir.
std::vector<fs::path> temporaries_under(const fs::path& dir) {
  std::vector<fs::path> found;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (io::is_atomic_write_temporary(it->path())) found.push_back(it->path());
  }
  return found;
}

// The newest file in dir (names are timestamps), or "".
fs::path newest_in(const fs::path& dir) {
  fs::path newest;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.path().filename().string()[0] != '.' && (newest.empty() || e.path().filename() > newest.filename())) newest = e.path();
  }
  return newest;
}

// A result to start from: a synthetic session solved offline into `file`.
std::string seed_result(const fs::path& dir, const fs::path& file) {
  fs::create_directories(file.parent_path());
  const CmdRun sim = run(std::string(HANDEYECTL_PATH) + " simulate " + (dir / "offline").string());
  EXPECT_EQ(sim.status, 0) << sim.out;
  const CmdRun solve = run(std::string(HANDEYECTL_PATH) + " solve " + (dir / "offline").string() + " --output " + file.string() + " >/dev/null");
  EXPECT_EQ(solve.status, 0) << solve.out;
  return io::read_file(file);
}

// The JSON lines a handeyectl --json command printed (others skipped).
std::vector<json> json_lines(const std::string& out) {
  std::vector<json> lines;
  std::istringstream in(out);
  for (std::string l; std::getline(in, l);) {
    json j = json::parse(l, nullptr, false);
    if (j.is_object()) lines.push_back(j);
  }
  return lines;
}

// Writes to `file` until its file system is full; returns errno of the write that failed.
int fill_until_full(const fs::path& file) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return errno;
  const std::string chunk(1 << 16, 'f');
  int err = 0;
  for (int i = 0; i < 1 << 16 && err == 0; ++i) {  // bounded: 4 GiB
    if (::write(fd, chunk.data(), chunk.size()) < 0) err = errno;
  }
  ::close(fd);
  return err;
}

core::Pose pose_of(const json& p) {
  const auto t = p.at("translation_m").get<std::vector<double>>();
  const auto q = p.at("quaternion_xyzw").get<std::vector<double>>();
  return core::pose_from_translation_quaternion({t[0], t[1], t[2]}, {q[0], q[1], q[2], q[3]});
}

bool wait_for_log(const fs::path& log, const std::string& text);  // below, with the TCP helpers

// Lines added to the simulator's configuration's [procedure] section (a plan, targets).
void add_procedure_lines(const fs::path& config, const std::string& lines) {
  std::string text = io::read_file(config);
  const auto at = text.find("[procedure]\n");
  ASSERT_NE(at, std::string::npos) << text;
  text.insert(at + std::string("[procedure]\n").size(), lines);
  io::write_file_atomic(config, text);
}

// The whole procedure through the processes; checks the result and what the robot was told.
// eye_to_hand: a fixed camera, the mask on the flange (handeye-sim --setup); the files name the
// mounts base_T_camera and flange_T_mask.
// procedure_lines: added to the configuration's [procedure] (none: the default plan, auto, which
// is the adaptive plan in both set-ups). Returns the views the
// stored result used and its largest stddevs (views 0 on a failure).
struct CellRun {
  int views = 0;
  double stddev_deg = 0.0, stddev_m = 0.0;
};
CellRun calibrate_cell(bool unknown_mask, bool restart_check, bool can_link = false, core::Setup setup = core::Setup::kEyeInHand,
                       const std::string& procedure_lines = "") {
  CellRun out;
  [&] {
  const bool to_hand = setup == core::Setup::kEyeToHand;
  const std::string camera_key = core::camera_mount_name(setup), mask_key = core::mask_mount_name(setup);
  const fs::path dir = fresh_dir(std::string(unknown_mask ? "unknown" : "taught") + (can_link ? "_can" : "") + (to_hand ? "_e2h" : ""));
  std::vector<std::string> sim_args = {HANDEYE_SIM_PATH, "--port", "0", "--map",
                                       std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
                                       "--truth", (dir / "truth.json").string(), "--daemon-config",
                                       (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
                                       "--lifetime", "240"};
  if (unknown_mask) sim_args.push_back("--unknown-mask");
  if (to_hand) sim_args.insert(sim_args.end(), {"--setup", "eye_to_hand"});
  if (can_link) {
    for (const std::string a : {"--link", "can", "--can-socket"}) sim_args.push_back(a);
    sim_args.push_back((dir / "can.sock").string());
  }
  Process sim(sim_args, dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  if (!procedure_lines.empty()) add_procedure_lines(dir / "handeyed.toml", procedure_lines);
  auto daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                          dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");

  // Another client follows the calibration: started once the daemon has taken it as a watcher
  // (its "accepted" line), and stopped once it has seen the end.
  Process watcher({HANDEYECTL_PATH, "--socket", (dir / "control.sock").string(), "watch"}, dir / "watch.log");
  ASSERT_TRUE(wait_for_log(dir / "watch.log", "watching every calibration")) << io::read_file(dir / "watch.log");  // registered before the first view
  const CmdRun cal = run(ctl(dir) + " calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out << io::read_file(dir / "handeyed.log");
  EXPECT_TRUE(wait_for_log(dir / "watch.log", "[done] calibration stored")) << io::read_file(dir / "watch.log");
  watcher.stop();
  const std::string watched = io::read_file(dir / "watch.log");
  EXPECT_NE(watched.find("view 1 of"), std::string::npos) << watched;
  EXPECT_NE(watched.find("[done] calibration stored"), std::string::npos) << watched;
  EXPECT_NE(cal.out.find("view 1 of"), std::string::npos) << cal.out;
  EXPECT_NE(cal.out.find("calibration stored"), std::string::npos) << cal.out;
  // The live estimates name the camera's mount in eye_to_hand (the progress events carry `setup`).
  EXPECT_NE(cal.out.find(to_hand ? "| base_T_camera t = (" : "| t = ("), std::string::npos) << cal.out;

  const json result = json::parse(io::read_file(dir / "state" / "result.json"));
  const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
  EXPECT_EQ(result.value("setup", ""), core::to_string(setup));
  EXPECT_EQ(truth.setup, setup);
  const core::Pose X = pose_of(result[camera_key]);
  const double rot_err = core::rotation_error_deg(X, truth.flange_T_camera);
  const double tr_err = core::translation_error_m(X, truth.flange_T_camera);
  if (can_link) {
    const service::Config written = service::load_config(dir / "handeyed.toml");
    EXPECT_EQ(written.robot.link, "can");
    EXPECT_NE(io::read_file(dir / "handeyed.log").find("unix:" + (dir / "can.sock").string()), std::string::npos)
        << "the daemon's log does not name the CAN link";
  }
  std::printf("%s%s%s mask: rotation error %.4f deg, translation error %.3f mm, %d views, RMS %.3f px\n",
              to_hand ? "eye_to_hand, " : "", can_link ? "CAN, " : "", unknown_mask ? "unknown" : "taught", rot_err, tr_err * 1e3, result["views_used"].get<int>(),
              result["reprojection_rms_px"].get<double>());
  EXPECT_LT(rot_err, 0.05);
  EXPECT_LT(tr_err, 3e-4);
  const Eigen::Vector3d dt = X.translation() - truth.flange_T_camera.translation();
  const Eigen::Vector3d dw = core::matrix_to_rotation_vector(X.linear() * truth.flange_T_camera.linear().transpose()) * 180 / M_PI;
  // One run, six axes: 4 sigma each keeps the chance of a false failure under 4e-4 per run (3 sigma
  // would fail 1.6 % of honest runs: one was seen). Coverage over many runs is
  // Soak.CalibrationsBackToBackLeakNothing's business (and the core's coverage tests).
  for (int i = 0; i < 3; ++i) {
    EXPECT_LE(std::abs(dt[i]), 4 * result["stddev"]["translation_m"][i].get<double>()) << "translation axis " << i;
    EXPECT_LE(std::abs(dw[i]), 4 * result["stddev"]["rotation_deg"][i].get<double>()) << "rotation axis " << i;
  }
  EXPECT_EQ(result[mask_key]["estimated"].get<bool>(), unknown_mask);
  // Leave-one-out stability was checked: one entry per used view, every one under the limit.
  const json& loo = result["validation"]["leave_one_out"];
  ASSERT_TRUE(loo.is_object()) << result.dump();
  EXPECT_EQ(loo["views"].size(), result["views_used"].get<std::size_t>());
  EXPECT_LE(loo["max_normalised"].get<double>(), 3.0);
  EXPECT_GT(loo["max_translation_m"].get<double>(), 0.0);
  std::printf("leave-one-out: at most %.2f sigma (%.4f deg, %.3f mm)\n", loo["max_normalised"].get<double>(),
              loo["max_rotation_deg"].get<double>(), loo["max_translation_m"].get<double>() * 1e3);

  // The recorded session replays offline to the same answer.
  std::error_code ec;
  fs::path session_dir;
  for (const auto& e : fs::directory_iterator(dir / "state" / "sessions", ec)) session_dir = e.path();
  ASSERT_FALSE(session_dir.empty());
  // stdout only: solve prints its notes on stderr (run() folds stderr into the output).
  const CmdRun replay = run("sh -c '" + std::string(HANDEYECTL_PATH) + " solve " + session_dir.string() + " 2>/dev/null'");
  ASSERT_EQ(replay.status, 0) << replay.out;
  const json replayed = json::parse(replay.out);
  const core::Pose Xr = pose_of(replayed[camera_key]);
  EXPECT_LT(core::translation_error_m(Xr, X), 1e-9);
  EXPECT_LT(core::rotation_error_deg(Xr, X), 1e-7);
  EXPECT_EQ(replayed["views_used"], result["views_used"]);
  // From its images alone (the points dropped) it replays to the same answer too: offline
  // detection is the daemon's, perspective bias correction included (the session records the dot
  // diameters it needs).
  json images_only = json::parse(io::read_file(session_dir / "session.json"));
  ASSERT_TRUE(images_only["mask"].contains("dot_diameter_m")) << images_only["mask"].dump();
  for (auto& v : images_only["views"]) {
    ASSERT_TRUE(v.contains("image")) << v.dump();
    v.erase("points");
  }
  io::write_file_atomic(session_dir / "images_only.json", images_only.dump(2));
  const CmdRun from_images = run("sh -c '" + std::string(HANDEYECTL_PATH) + " solve " + (session_dir / "images_only.json").string() + " 2>/dev/null'");
  ASSERT_EQ(from_images.status, 0) << from_images.out;
  const core::Pose Xi = pose_of(json::parse(from_images.out)[camera_key]);
  EXPECT_LT(core::translation_error_m(Xi, X), 1e-9);
  EXPECT_LT(core::rotation_error_deg(Xi, X), 1e-7);

  // The result survives a daemon restart.
  if (restart_check) {
    const std::string before = run(ctl(dir) + " --json result").out;
    EXPECT_EQ(daemon->stop(), 0);
    daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                       dir / "handeyed2.log");
    ASSERT_TRUE(wait_for_daemon(dir));
    EXPECT_EQ(run(ctl(dir) + " --json result").out, before);
    const CmdRun st = run(ctl(dir) + " --json status");
    EXPECT_NE(st.out.find("\"state\":\"idle\""), std::string::npos) << st.out;
  }
  EXPECT_EQ(daemon->stop(), 0);

  // Every pose the simulator received lay inside the configured limits.
  EXPECT_EQ(sim.stop(), 0);
  ASSERT_TRUE(wait_for_file(dir / "commands.json", kEventually));
  const service::Config cfg = service::load_config(dir / "handeyed.toml");
  const json cmds = json::parse(io::read_file(dir / "commands.json"));
  core::Pose start = core::Pose::Identity();
  int moves = 0;
  for (const auto& c : cmds["commands"]) {
    if (c["kind"] != "move") continue;
    const core::Pose p = pose_of(c);
    if (moves++ == 0) start = p;  // the plan's first pose is the start pose (or near it)
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(p.translation()[i], cfg.limits.plan.workspace_min_m[i]);
      EXPECT_LE(p.translation()[i], cfg.limits.plan.workspace_max_m[i]);
    }
    EXPECT_LE(c["speed_m_s"].get<double>(), cfg.limits.max_speed_m_s + 1e-9);
  }
  EXPECT_GE(moves, 6);
  out.views = result["views_used"].get<int>();
  for (int i = 0; i < 3; ++i) {
    out.stddev_deg = std::max(out.stddev_deg, result["stddev"]["rotation_deg"][i].get<double>());
    out.stddev_m = std::max(out.stddev_m, result["stddev"]["translation_m"][i].get<double>());
  }
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
  }();
  return out;
}

}  // namespace

// The default plan (auto: adaptive) with rendered images, against the simulator's truth.
TEST(System, TaughtMaskCalibrationThroughTheDaemon) { calibrate_cell(false, true); }

TEST(System, UnknownMaskCalibrationThroughTheDaemon) { calibrate_cell(true, false); }

// The same procedure with the robot on the CAN link (PiPER frames over the simulator's seam socket).
TEST(System, TaughtMaskCalibrationOverCan) { calibrate_cell(false, false, true); }

// Issue 16: views to a target through the processes (rendered images, the simulator's truth),
// mask taught: the fixed plan's 18-view stddevs (plan = "fixed", no target) as the target, 5 %
// above, and the adaptive plan's views to it (the target then set). Both runs check their result
// against the truth (calibrate_cell); the adaptive plan must get there in at most half the views.
// The fixed plan's stored stddevs (5 % above) as the adaptive plan's target, in `setup`; the
// adaptive plan must get there in at most half the views. Both runs check their result against the
// truth and every command against the limits (calibrate_cell).
static void adaptive_reaches_the_fixed_plans_stddevs(core::Setup setup) {
  const CellRun fixed = calibrate_cell(false, false, false, setup, "plan = \"fixed\"\n");
  ASSERT_GT(fixed.views, 0);
  char target[160];
  std::snprintf(target, sizeof target, "plan = \"adaptive\"\ntarget_rotation_deg = %.6g\ntarget_translation_m = %.6g\n",
                1.05 * fixed.stddev_deg, 1.05 * fixed.stddev_m);
  const CellRun adaptive = calibrate_cell(false, false, false, setup, target);
  std::printf("%s through handeye-sim: fixed %d views to %.5f deg, %.4f mm; adaptive %d views to %.5f deg, %.4f mm\n",
              std::string(core::to_string(setup)).c_str(), fixed.views, fixed.stddev_deg, fixed.stddev_m * 1e3, adaptive.views,
              adaptive.stddev_deg, adaptive.stddev_m * 1e3);
  ASSERT_GT(adaptive.views, 0);
  // The run stops only once a solve that chooses the model afresh, as the stored result's does, meets
  // the target; the stored result is that solve (1 % for the printed target's six digits).
  EXPECT_LE(adaptive.stddev_deg, 1.01 * 1.05 * fixed.stddev_deg);
  EXPECT_LE(adaptive.stddev_m, 1.01 * 1.05 * fixed.stddev_m);
  EXPECT_LE(2 * adaptive.views, fixed.views);
}

TEST(System, TheAdaptivePlanReachesTheFixedPlansStddevsInHalfTheViews) {
  adaptive_reaches_the_fixed_plans_stddevs(core::Setup::kEyeInHand);
}

// Eye-to-hand (issue 13): the camera fixed above the table, the mask carried by the flange; the
// default plan (auto: adaptive, issue 16 item 1).
TEST(System, EyeToHandTaughtMaskCalibrationThroughTheDaemon) { calibrate_cell(false, false, false, core::Setup::kEyeToHand); }
TEST(System, EyeToHandTaughtMaskCalibrationOverCan) { calibrate_cell(false, false, true, core::Setup::kEyeToHand); }
TEST(System, EyeToHandUnknownMaskCalibrationThroughTheDaemon) { calibrate_cell(true, false, false, core::Setup::kEyeToHand); }

TEST(System, InvalidConfigurationIsRefusedWithStatus78) {
  const fs::path dir = fresh_dir("badconfig");
  const std::string good = R"([robot]
port = 1502
[camera]
width_px = 640
height_px = 480
focal_length_px = 500
[mask]
rows = 7
cols = 9
pitch_m = 0.02
[storage]
state_dir = "state"
[control]
socket = "control.sock"
)";
  struct Case {
    std::string text;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {good + "[limits]\nmax_speed_m_s = 9\n", "limits.max_speed_m_s = 9: must be in [0.0001, 5]"},
      {good + "[procedure]\nspeeed_m_s = 0.1\n", "procedure.speeed_m_s: unknown key"},
      {good + "[log]\nlevel = \"loud\"\n", "log.level = \"loud\": must be one of"},
      {"[robot]\nport = \"x\"\n", "robot.port = \"x\": must be an integer"},
      {good + "[limits]\nworkspace_min_m = [1, 0, 0]\nworkspace_max_m = [0, 1, 1]\n", "every minimum must be below its maximum (axis x)"},
      {"[robot\n", "not valid TOML"},
      {"[robot]\npoll_period_ms = 1\n", "robot.poll_period_ms = 1: must be in [2, 1000]"},
      // Issue 12, class 10: what --check-config used to accept and the daemon then tripped on.
      {std::regex_replace(good, std::regex("socket = \"control.sock\""), "socket = \"\""), "control.socket = \"\": must not be empty"},
      {std::regex_replace(good, std::regex("control.sock"), std::string(110, 'x') + ".sock"), "a Unix socket path holds at most 107"},
      {std::regex_replace(good, std::regex("state_dir = \"state\""), "state_dir = \"h.toml\""),
       "storage.state_dir = \"" + (dir / "h.toml").string() + "\": exists and is not a directory"},
      {std::regex_replace(good, std::regex("focal_length_px = 500"), "focal_length_px = 500\nprincipal_point_px = [800, 100]"),
       "camera.principal_point_px = [800, 100]: must lie inside the image"},
      {std::regex_replace(good, std::regex("socket = \"control.sock\""), "socket = \"precious.txt\""),
       "control.socket = \"" + (dir / "precious.txt").string() + "\": exists and is a regular file, not a socket: handeyed never removes it"},
      {"[robot]\nlink = \"can\"\nstale_after_ms = 5\n", "robot.stale_after_ms = 5: must be in [10, 60000]"},
  };
  io::write_file_atomic(dir / "precious.txt", "an operator's notes\n");
  for (const auto& c : cases) {
    io::write_file_atomic(dir / "h.toml", c.text);
    const CmdRun r = run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "h.toml").string());
    EXPECT_EQ(r.status, 78) << r.out;
    EXPECT_NE(r.out.find(c.expected), std::string::npos) << "message: " << r.out << "expected: " << c.expected;
  }
  // Started for real (not only checked), a regular file named as the socket stops it with 78 and
  // is left as it was (it used to be deleted).
  io::write_file_atomic(dir / "h.toml", std::regex_replace(good, std::regex("socket = \"control.sock\""), "socket = \"precious.txt\""));
  {
    Process daemon({HANDEYED_PATH, "--config", (dir / "h.toml").string()}, dir / "handeyed.log");
    const auto status = daemon.wait_exit(std::chrono::seconds(20));
    ASSERT_TRUE(status.has_value());
    EXPECT_EQ(*status, 78) << io::read_file(dir / "handeyed.log");
  }
  EXPECT_EQ(io::read_file(dir / "precious.txt"), "an operator's notes\n");
  io::write_file_atomic(dir / "h.toml", good);
  EXPECT_EQ(run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "h.toml").string()).status, 0);
  // The shipped example is valid.
  EXPECT_EQ(run(std::string(HANDEYED_PATH) + " --check-config --config " + HANDEYE_SOURCE_DIR + "/config/handeyed.toml").status, 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, NotifyProtocolReadyStatusWatchdogStopping) {
  const fs::path dir = fresh_dir("notify");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--lifetime", "60"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually));
  generous_timing(dir / "handeyed.toml");
  // The test's own notify socket.
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string path = (dir / "notify.sock").string();
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  timeval tv{0, 200000};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log",
                 {"NOTIFY_SOCKET=" + path, "WATCHDOG_USEC=600000"});
  std::string seen;
  const auto until = std::chrono::steady_clock::now() + kEventually;
  while (std::chrono::steady_clock::now() < until &&
         !(seen.find("READY=1") != std::string::npos && seen.find("WATCHDOG=1") != std::string::npos &&
           seen.find("STATUS=") != std::string::npos)) {
    char buf[512];
    const ssize_t n = ::recv(fd, buf, sizeof buf - 1, 0);
    if (n > 0) seen += std::string(buf, static_cast<std::size_t>(n)) + "\n";
  }
  EXPECT_NE(seen.find("READY=1"), std::string::npos) << seen;
  // Malformed requests get an error line and the daemon keeps serving.
  for (const std::string bad : {R"({"cmd": "result", "format": 5})", R"({"cmd": "jog", "speed_m_s": "fast"})",
                                R"({"cmd": "status", "x": 1E999999})", "not json", R"({"cmd": 7})", R"({"cmd": "frobnicate"})"}) {
    const std::string reply = raw_request(dir / "control.sock", bad);
    EXPECT_NE(reply.find("\"ok\":false"), std::string::npos) << bad << " -> " << reply;
  }
  EXPECT_EQ(run(ctl(dir) + " status").status, 0);
  EXPECT_NE(seen.find("STATUS=idle; robot ready"), std::string::npos) << seen;
  EXPECT_NE(seen.find("WATCHDOG=1"), std::string::npos) << seen;
  EXPECT_EQ(daemon.stop(SIGTERM), 0);
  std::string tail;
  for (int i = 0; i < 20; ++i) {
    char buf[512];
    const ssize_t n = ::recv(fd, buf, sizeof buf - 1, 0);
    if (n > 0) tail += std::string(buf, static_cast<std::size_t>(n)) + "\n";
  }
  EXPECT_NE((seen + tail).find("STOPPING=1"), std::string::npos) << seen << tail;
  ::close(fd);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, SystemdUnitVerifiesAndIsHardened) {
  if (run("command -v systemd-analyze").status != 0) GTEST_SKIP() << "systemd-analyze is not installed";
  const fs::path dir = fresh_dir("unit");
  // verify checks that ExecStart exists: point it at the built program.
  std::string unit = io::read_file(std::string(HANDEYE_SOURCE_DIR) + "/systemd/handeyed.service");
  unit = std::regex_replace(unit, std::regex("/usr/sbin/handeyed"), HANDEYED_PATH);
  io::write_file_atomic(dir / "handeyed.service", unit);
  const CmdRun v = run("systemd-analyze verify " + (dir / "handeyed.service").string());
  EXPECT_EQ(v.status, 0) << v.out;
  EXPECT_EQ(v.out.find("handeyed.service:"), std::string::npos) << v.out;  // no complaint about our unit
  const CmdRun s = run("systemd-analyze security --offline=true " + (dir / "handeyed.service").string());
  std::smatch m;
  ASSERT_TRUE(std::regex_search(s.out, m, std::regex("Overall exposure level for handeyed.service: ([0-9.]+)"))) << s.out;
  const double score = std::stod(m[1].str());
  std::printf("systemd-analyze security exposure: %.1f\n", score);
  EXPECT_LE(score, 2.5);
  // The unit keeps what the daemon needs.
  EXPECT_NE(unit.find("Type=notify"), std::string::npos);
  EXPECT_NE(unit.find("AF_CAN"), std::string::npos);
  EXPECT_NE(unit.find("DeviceAllow=char-video4linux"), std::string::npos);
  EXPECT_NE(unit.find("WatchdogSec="), std::string::npos);
  // Issue 12: group members may read but not create entries (no planted links); exit 73 (the
  // state directory cannot be used) is not restarted in a loop.
  EXPECT_NE(unit.find("\nUMask=0027\n"), std::string::npos);
  EXPECT_NE(unit.find("\nRestartPreventExitStatus=78 73\n"), std::string::npos);
  EXPECT_NE(unit.find("\nStateDirectoryMode=0750\n"), std::string::npos);
  // Issue 13: the scheduled check (a timer and its oneshot service running handeyectl verify),
  // verified beside the daemon's unit it requires; hardened; shipped without being enabled.
  std::string check = io::read_file(std::string(HANDEYE_SOURCE_DIR) + "/systemd/handeye-verify.service");
  EXPECT_NE(check.find("\nExecStart=/usr/bin/handeyectl verify\n"), std::string::npos);
  check = std::regex_replace(check, std::regex("/usr/bin/handeyectl"), HANDEYECTL_PATH);
  io::write_file_atomic(dir / "handeye-verify.service", check);
  const std::string timer = io::read_file(std::string(HANDEYE_SOURCE_DIR) + "/systemd/handeye-verify.timer");
  io::write_file_atomic(dir / "handeye-verify.timer", timer);
  EXPECT_NE(timer.find("\nOnCalendar="), std::string::npos);
  EXPECT_NE(timer.find("\nWantedBy=timers.target\n"), std::string::npos);
  const CmdRun tv = run("cd " + dir.string() + " && systemd-analyze verify handeye-verify.timer handeye-verify.service");
  EXPECT_EQ(tv.status, 0) << tv.out;
  EXPECT_EQ(tv.out.find("handeye-verify."), std::string::npos) << tv.out;  // no complaint about either unit
  const CmdRun ts = run("systemd-analyze security --offline=true " + (dir / "handeye-verify.service").string());
  ASSERT_TRUE(std::regex_search(ts.out, m, std::regex("Overall exposure level for handeye-verify.service: ([0-9.]+)"))) << ts.out;
  std::printf("systemd-analyze security exposure of the check: %s\n", m[1].str().c_str());
  EXPECT_LE(std::stod(m[1].str()), 2.5);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, SigtermDuringACalibrationStopsTheRobotAndExitsCleanly) {
  const fs::path dir = fresh_dir("sigterm");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
               "--lifetime", "120"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually));
  generous_timing(dir / "handeyed.toml");
  auto daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                          dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir));
  Process client({HANDEYECTL_PATH, "--socket", (dir / "control.sock").string(), "calibrate"}, dir / "client.log");
  // Wait (bounded) until a few views are done, then SIGTERM the daemon in the middle.
  ASSERT_TRUE(wait_for_log(dir / "client.log", "view 3 of")) << io::read_file(dir / "client.log");
  EXPECT_EQ(daemon->stop(SIGTERM), 0) << io::read_file(dir / "handeyed.log");
  const auto client_status = client.wait_exit(kEventually);
  ASSERT_TRUE(client_status.has_value());
  EXPECT_NE(*client_status, 0);  // the calibration did not complete
  EXPECT_FALSE(fs::exists(dir / "state" / "result.json"));  // nothing half-done was stored
  // The partial session was kept.
  std::error_code ec;
  int sessions = 0;
  for (const auto& e : fs::directory_iterator(dir / "state" / "sessions", ec)) sessions += fs::exists(e.path() / "session.json");
  EXPECT_EQ(sessions, 1);
  // After a restart the daemon is idle with no result.
  daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                     dir / "handeyed2.log");
  ASSERT_TRUE(wait_for_daemon(dir));
  const CmdRun st = run(ctl(dir) + " --json status");
  EXPECT_NE(st.out.find("\"state\":\"idle\""), std::string::npos) << st.out;
  EXPECT_NE(st.out.find("\"result_available\":false"), std::string::npos) << st.out;
  EXPECT_EQ(daemon->stop(), 0);
  // The robot was told to stop after its last move, and is not moving.
  EXPECT_EQ(sim.stop(), 0);
  const json cmds = json::parse(io::read_file(dir / "commands.json"));
  std::string last;
  for (const auto& c : cmds["commands"]) last = c["kind"];
  EXPECT_EQ(last, "stop");
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

namespace {
int open_fds(pid_t pid) {
  std::error_code ec;
  int n = 0;
  for (auto it = fs::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec); !ec && it != fs::directory_iterator(); it.increment(ec)) ++n;
  return n;
}
long rss_kib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}
}  // namespace

// Calibrations back to back against one daemon: no descriptor leak, no memory growth, results
// within their own 3-sigma of the truth. HANDEYE_SOAK_RUNS sets the count (default 5;
// scripts/soak.sh runs 100; figures in docs/benchmarks.md).
//
// Memory: resident memory moves by one 1024 x 768 frame (768 KiB) depending on whether a frame
// buffer is held at the moment it is read, so growth is the lowest value over the last runs
// against the lowest over the first runs after the warm-up calibration (a leak lifts the lowest).
// 3-sigma: with correct standard deviations an axis falls outside 3 sigma with probability
// 0.27 %, so one of 6 axes in 1.6 % of the runs; the test allows what that rate gives with a
// margin (n p + 3.5 sqrt(n p), 6 of 100) and reports the mean of the squared largest normalised
// error (3.03 for exact standard deviations).
TEST(Soak, CalibrationsBackToBackLeakNothing) {
  const char* env = std::getenv("HANDEYE_SOAK_RUNS");
  const int runs = env != nullptr ? std::max(3, std::atoi(env)) : 5;
  const fs::path dir = fresh_dir("soak");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--truth", (dir / "truth.json").string(), "--daemon-config", (dir / "handeyed.toml").string(), "--views", "8",
               "--lifetime", std::to_string(120 + 60 * runs)},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
  std::vector<int> fds;
  std::vector<long> rss;
  int outside = 0;
  double worst_sigma = 0.0, sum_max2 = 0.0;
  std::printf("run  fds  rss_kib  rotation_deg  translation_mm  max_sigma\n");
  for (int i = 1; i <= runs; ++i) {
    const CmdRun cal = run(ctl(dir) + " --json calibrate");
    ASSERT_EQ(cal.status, 0) << "run " << i << ": " << cal.out << io::read_file(dir / "handeyed.log");
    const json result = json::parse(io::read_file(dir / "state" / "result.json"));
    const core::Pose X = pose_of(result["flange_T_camera"]);
    const Eigen::Vector3d dt = X.translation() - truth.flange_T_camera.translation();
    const Eigen::Vector3d dw = core::matrix_to_rotation_vector(X.linear() * truth.flange_T_camera.linear().transpose()) * 180 / M_PI;
    double sigma = 0.0;
    for (int a = 0; a < 3; ++a) {
      sigma = std::max(sigma, std::abs(dt[a]) / result["stddev"]["translation_m"][a].get<double>());
      sigma = std::max(sigma, std::abs(dw[a]) / result["stddev"]["rotation_deg"][a].get<double>());
    }
    worst_sigma = std::max(worst_sigma, sigma);
    sum_max2 += sigma * sigma;
    outside += sigma > 3.0;
    // A descriptor of the run just ended (the client's connection, a link being reopened) may
    // still be open when the client has its answer: on a loaded machine the daemon closes it a
    // little later. A leak stays; so the count is taken once it is back to the first run's, or
    // after a generous bound (then the check below fails).
    int n = open_fds(daemon.pid());
    const auto settle_by = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (!fds.empty() && n > fds.front() && std::chrono::steady_clock::now() < settle_by) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      n = open_fds(daemon.pid());
    }
    fds.push_back(n);
    rss.push_back(rss_kib(daemon.pid()));
    std::printf("%3d  %3d  %7ld  %12.4f  %14.3f  %9.2f\n", i, fds.back(), rss.back(), dw.norm(), dt.norm() * 1e3, sigma);
    std::fflush(stdout);
    EXPECT_LE(fds.back(), fds.front()) << "run " << i << ": descriptors grew";
  }
  // A leak grows with every run; the heap's warm-up is a step in the first runs (run 3 of 5 once
  // took 1.3 MB more than run 2, then stayed flat to the KiB). So the early window starts after the
  // first two runs (or the first third of a long soak) and ends where the late one begins.
  const std::size_t a = std::max<std::size_t>(2, static_cast<std::size_t>(runs) / 3);
  const std::size_t w = std::max<std::size_t>(1, std::min<std::size_t>(10, (static_cast<std::size_t>(runs) - a) / 2));
  const long early = *std::min_element(rss.begin() + static_cast<long>(a), rss.begin() + static_cast<long>(a + w));
  const long late = *std::min_element(rss.end() - static_cast<long>(w), rss.end());
  const double p = 1.0 - std::pow(1.0 - 0.0027, 6);
  const int allowed = static_cast<int>(std::ceil(runs * p + 3.5 * std::sqrt(runs * p)));
  std::printf("soak: %d runs, descriptors %d -> %d, resident memory after the first run %ld KiB, lowest of runs %zu-%zu %ld KiB, "
              "lowest of the last %zu %ld KiB (%+ld KiB), %d of %d with an axis outside 3 sigma (allowed %d; worst %.2f sigma, "
              "mean squared largest %.2f, 3.03 if exact)\n",
              runs, fds.front(), fds.back(), rss.front(), a + 1, a + w, early, w, late, late - early, outside, runs, allowed, worst_sigma,
              sum_max2 / runs);
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  // Sanitized, handeyed's resident memory is the sanitizer's: ASan keeps freed blocks in its
  // quarantine (up to 256 MB) and TSan grows shadow memory, so growth says nothing about leaks
  // here (18 MB over 5 runs seen under ASan). The figure is printed; the release suite asserts it.
  std::printf("soak: resident memory not checked in a sanitizer build (the release build checks it)\n");
#else
  EXPECT_LT(late - early, 1024) << "resident memory grew by 1 MB or more";
#endif
  EXPECT_LE(outside, allowed) << "more results outside their 3 sigma than correct standard deviations give";
  EXPECT_LT(sum_max2 / runs, 3.03 * 2.0) << "normalised errors too large on average: the standard deviations are too small";
  EXPECT_EQ(daemon.stop(), 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// ---- The control listeners: TCP with a token, and who may move the robot -------------------------

namespace {

// The TCP sockets a process listens on, as "ADDRESS:PORT" (IPv4 and IPv6), from /proc.
std::set<std::string> listening_tcp(pid_t pid) {
  std::set<std::string> inodes;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec)) {
    std::error_code lec;
    const std::string target = fs::read_symlink(e.path(), lec).string();
    if (target.rfind("socket:[", 0) == 0) inodes.insert(target.substr(8, target.size() - 9));
  }
  std::set<std::string> out;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream in(table);
    std::string line;
    std::getline(in, line);  // header
    for (int n = 0; n < 100000 && std::getline(in, line); ++n) {
      std::istringstream f(line);
      std::string slot, local, remote, state, queues, timer, retr, uid, timeout, inode;
      if (!(f >> slot >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >> inode)) continue;
      if (state != "0A" || !inodes.count(inode)) continue;  // 0A: LISTEN
      const auto colon = local.find(':');
      const std::string hex = local.substr(0, colon);
      const int port = std::stoi(local.substr(colon + 1), nullptr, 16);
      char text[INET6_ADDRSTRLEN] = "?";
      if (hex.size() == 8) {
        in_addr a{};
        a.s_addr = static_cast<in_addr_t>(std::stoul(hex, nullptr, 16));  // the kernel prints the raw word
        ::inet_ntop(AF_INET, &a, text, sizeof text);
      } else if (hex.size() == 32) {
        in6_addr a{};
        for (int w = 0; w < 4; ++w) {
          const auto word = static_cast<std::uint32_t>(std::stoul(hex.substr(static_cast<std::size_t>(w) * 8, 8), nullptr, 16));
          std::memcpy(a.s6_addr + w * 4, &word, 4);
        }
        ::inet_ntop(AF_INET6, &a, text, sizeof text);
      }
      out.insert(std::string(text) + ":" + std::to_string(port));
    }
  }
  return out;
}

// A port nothing listens on right now (the kernel's pick for a socket bound to port 0).
int free_tcp_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 && ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  ::close(fd);
  return port;
}

// A raw JSON-lines client on 127.0.0.1:PORT or on a Unix socket; every read is bounded (TCP 30 s,
// Unix 10 s; a line ends it).
class LineClient {
 public:
  enum class Read { kLine, kClosed, kReset, kTimeout };
  explicit LineClient(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    timeval tv{30, 0};  // a line ends the wait
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  }
  explicit LineClient(const fs::path& unix_socket) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, unix_socket.c_str(), sizeof a.sun_path - 1);
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    timeval tv{10, 0};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  }
  ~LineClient() {
    if (fd_ >= 0) ::close(fd_);
  }
  LineClient(const LineClient&) = delete;
  LineClient& operator=(const LineClient&) = delete;
  // Bytes as they are, no newline added; false if the daemon no longer takes them.
  bool send_raw(const std::string& bytes) {
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
      if (n <= 0) return false;
      done += static_cast<std::size_t>(n);
    }
    return true;
  }
  // Shuts down the sending side only: no more requests, answers still read.
  void shutdown_write() { ::shutdown(fd_, SHUT_WR); }
  void close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  // Every line until the connection ends (at most `max` lines); how it ended in `end`.
  std::vector<std::string> read_all(Read& end, std::size_t max = 1000) {
    std::vector<std::string> lines;
    std::string l;
    while (lines.size() < max && (end = read(l)) == Read::kLine) lines.push_back(l);
    return lines;
  }
  // Closes at once with a reset (SO_LINGER 0), as a client that gives up does.
  void reset() {
    linger l{1, 0};
    ::setsockopt(fd_, SOL_SOCKET, SO_LINGER, &l, sizeof l);
    ::close(fd_);
    fd_ = -1;
  }
  [[nodiscard]] bool connected() const { return connected_; }
  void send(const std::string& line) {
    const std::string l = line + "\n";
    (void)::send(fd_, l.data(), l.size(), MSG_NOSIGNAL);
  }
  Read read(std::string& line) {
    for (int i = 0; i < 1000; ++i) {
      if (const auto pos = buf_.find('\n'); pos != std::string::npos) {
        line = buf_.substr(0, pos);
        buf_.erase(0, pos + 1);
        return Read::kLine;
      }
      char b[4096];
      const ssize_t n = ::recv(fd_, b, sizeof b, 0);
      if (n == 0) return Read::kClosed;
      if (n < 0 && errno == ECONNRESET) return Read::kReset;
      if (n < 0) return errno == EINTR ? Read::kTimeout : (errno == EAGAIN || errno == EWOULDBLOCK) ? Read::kTimeout : Read::kClosed;
      buf_.append(b, static_cast<std::size_t>(n));
    }
    return Read::kTimeout;
  }
  // One request, its first answer line ("" if none came).
  std::string ask(const std::string& request) {
    send(request);
    std::string line;
    return read(line) == Read::kLine ? line : std::string();
  }

 private:
  int fd_ = -1;
  bool connected_ = false;
  std::string buf_;
};

using TcpClient = LineClient;

void write_private(const fs::path& p, const std::string& text, unsigned mode) {
  std::error_code ec;
  fs::remove(p, ec);
  {
    std::ofstream f(p);
    f << text;
  }
  ::chmod(p.c_str(), mode);
}

// Waits (bounded) until a log file holds `text`.
bool wait_for_log(const fs::path& log, const std::string& text) {
  const auto until = std::chrono::steady_clock::now() + kEventually;
  while (std::chrono::steady_clock::now() < until) {
    std::error_code ec;
    if (fs::exists(log, ec) && io::read_file(log).find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

std::string sim_map() { return std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml"; }

int count_moves(const fs::path& commands) {
  const json cmds = json::parse(io::read_file(commands));
  int moves = 0;
  for (const auto& c : cmds["commands"]) moves += c["kind"] == "move";
  return moves;
}

}  // namespace

TEST(System, TcpControlListenerIsOffByDefault) {
  const fs::path dir = fresh_dir("tcp_off");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--daemon-config", (dir / "handeyed.toml").string(), "--lifetime", "60"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  // The simulator's configuration sets no tcp key: the defaults apply.
  ASSERT_EQ(io::read_file(dir / "handeyed.toml").find("tcp_"), std::string::npos);
  generous_timing(dir / "handeyed.toml");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  ASSERT_TRUE(wait_for_log(dir / "handeyed.log", "ready: control socket")) << io::read_file(dir / "handeyed.log");
  const std::set<std::string> listening = listening_tcp(daemon.pid());
  std::string all;
  for (const auto& l : listening) all += l + " ";
  EXPECT_TRUE(listening.empty()) << "handeyed listens on TCP without control.tcp_port: " << all;
  EXPECT_EQ(daemon.stop(), 0);
  const std::string log = io::read_file(dir / "handeyed.log");
  EXPECT_NE(log.find("ready: control socket " + (dir / "control.sock").string() + "\n"), std::string::npos) << log;
  EXPECT_EQ(log.find("control: tcp"), std::string::npos) << log;
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, TcpControlRequiresTheToken) {
  const fs::path dir = fresh_dir("tcp_token");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--daemon-config", (dir / "handeyed.toml").string(), "--record",
               (dir / "commands.json").string(), "--lifetime", "120"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  const std::string token = "tcp-test-token-5f1c9a7e";
  write_private(dir / "token", token + "\n", 0600);
  write_private(dir / "wrong-token", "tcp-test-token-5f1c9a7f\n", 0600);
  const std::string generated = io::read_file(dir / "handeyed.toml");
  // The port is picked free just before the daemon binds it; should another program take it in
  // between, the daemon exits (71, naming the listener) and the test tries another (at most 3).
  int port = 0;
  std::unique_ptr<Process> daemon;
  for (int attempt = 0; attempt < 3; ++attempt) {
    port = free_tcp_port();
    ASSERT_GT(port, 0);
    // The log lines this test looks for come after many refusals from 127.0.0.1: with the default
    // limit (5 per 10 s) whether they are written or counted would depend on the test's pace.
    io::write_file_atomic(dir / "handeyed.toml", generated + "tcp_port = " + std::to_string(port) +
                                                     "\ntoken_file = \"token\"\nlog_lines_per_source = 1000\nlog_lines_total = 1000\n");
    daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                       dir / "handeyed.log");
    if (wait_for_daemon(dir)) break;
    const std::string log = io::read_file(dir / "handeyed.log");
    daemon->stop();
    daemon.reset();
    ASSERT_NE(log.find("tcp listener"), std::string::npos) << "handeyed did not start: " << log;
  }
  ASSERT_TRUE(daemon) << "no free port after 3 attempts";
  const std::string endpoint = "127.0.0.1:" + std::to_string(port);
  // Exactly one TCP listener, on the configured loopback address and port.
  const std::set<std::string> listening = listening_tcp(daemon->pid());
  EXPECT_EQ(listening, std::set<std::string>{endpoint});

  // No token: every request is refused, nothing is served, the connection stays open.
  {
    TcpClient c(port);
    ASSERT_TRUE(c.connected());
    for (const std::string req : {R"({"cmd": "status"})", R"({"cmd": "jog", "translation_m": [0.01, 0, 0]})", R"({"cmd": "calibrate"})"}) {
      const std::string reply = c.ask(req);
      EXPECT_NE(reply.find("\"ok\":false"), std::string::npos) << req << " -> " << reply;
      EXPECT_NE(reply.find("not authenticated"), std::string::npos) << req << " -> " << reply;
      EXPECT_EQ(reply.find("state"), std::string::npos) << req << " -> " << reply;
    }
  }
  // Until a new client is served (bounded): the daemon frees a slot when it sees a client go.
  auto served_again = [&] {
    const auto until = std::chrono::steady_clock::now() + kEventually;
    while (std::chrono::steady_clock::now() < until) {
      TcpClient c(port);
      if (c.ask(R"({"cmd": "status"})").find("not authenticated") != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  };
  // Eight unauthenticated clients fill the TCP listener (control.max_clients = 8): a ninth is
  // turned away, while the Unix socket, counted apart, still serves.
  {
    std::vector<std::unique_ptr<TcpClient>> idle;
    for (int i = 0; i < 8; ++i) {
      idle.push_back(std::make_unique<TcpClient>(port));
      EXPECT_NE(idle.back()->ask(R"({"cmd": "status"})").find("not authenticated"), std::string::npos) << "client " << i;
    }
    TcpClient ninth(port);
    std::string line;
    EXPECT_EQ(ninth.read(line), TcpClient::Read::kLine);
    EXPECT_NE(line.find("too many clients"), std::string::npos) << line;
    EXPECT_EQ(run(ctl(dir) + " status").status, 0);
  }
  EXPECT_TRUE(served_again()) << "the slots of eight clients that left were not freed";
  // Clients that send a wrong token and reset the connection at once leave no slot behind.
  for (int i = 0; i < 12; ++i) {
    TcpClient c(port);
    c.send(R"({"cmd": "auth", "token": "tcp-test-token-5f1c9a7f"})");
    c.reset();
  }
  EXPECT_TRUE(served_again()) << "wrong-token clients that reset their connection kept their slots";
  // A wrong token: an error line, then the daemon closes the connection.
  {
    TcpClient c(port);
    ASSERT_TRUE(c.connected());
    const std::string reply = c.ask(R"({"cmd": "auth", "token": "tcp-test-token-5f1c9a7f"})");
    EXPECT_NE(reply.find("\"ok\":false"), std::string::npos) << reply;
    EXPECT_NE(reply.find("wrong token"), std::string::npos) << reply;
    c.send(R"({"cmd": "status"})");
    std::string line;
    EXPECT_EQ(c.read(line), TcpClient::Read::kClosed) << "after a wrong token the daemon still answered: " << line;
  }
  // The right token: status, and the token holder may jog.
  {
    TcpClient c(port);
    ASSERT_TRUE(c.connected());
    const std::string auth = c.ask(json{{"cmd", "auth"}, {"token", token}}.dump());
    EXPECT_NE(auth.find("\"ok\":true"), std::string::npos) << auth;
    const std::string st = c.ask(R"({"cmd": "status"})");
    EXPECT_NE(st.find("\"state\":\"idle\""), std::string::npos) << st;
  }
  const std::string ctl_tcp = std::string(HANDEYECTL_PATH) + " --tcp " + endpoint + " --token-file ";
  const CmdRun st = run(ctl_tcp + (dir / "token").string() + " --json status");
  EXPECT_EQ(st.status, 0) << st.out;
  EXPECT_NE(st.out.find("\"state\":\"idle\""), std::string::npos) << st.out;
  const CmdRun jog = run(ctl_tcp + (dir / "token").string() + " --json jog --translation 0.01 0 0");
  EXPECT_EQ(jog.status, 0) << jog.out;
  EXPECT_NE(jog.out.find("base_T_flange"), std::string::npos) << jog.out;
  const CmdRun refused = run(ctl_tcp + (dir / "wrong-token").string() + " status");
  EXPECT_EQ(refused.status, 77) << refused.out;
  EXPECT_NE(refused.out.find("refused the token"), std::string::npos) << refused.out;
  EXPECT_NE(refused.out.find("wrong token"), std::string::npos) << refused.out;

  EXPECT_EQ(daemon->stop(), 0);
  const std::string log = io::read_file(dir / "handeyed.log");
  EXPECT_NE(log.find("tcp " + endpoint), std::string::npos) << log;
  EXPECT_NE(log.find("request before auth refused"), std::string::npos) << log;
  EXPECT_NE(log.find("refused: wrong token (connection closed)"), std::string::npos) << log;
  EXPECT_NE(log.find("authenticated"), std::string::npos) << log;
  EXPECT_EQ(log.find(token), std::string::npos) << "the token was logged";
  // Only the authenticated jog reached the robot.
  EXPECT_EQ(sim.stop(), 0);
  ASSERT_TRUE(wait_for_file(dir / "commands.json", kEventually));
  EXPECT_EQ(count_moves(dir / "commands.json"), 1);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, TcpConfigurationIsRefusedWithStatus78) {
  const fs::path dir = fresh_dir("tcp_config");
  const std::string good = "[robot]\nport = 1502\n[camera]\nwidth_px = 640\nheight_px = 480\nfocal_length_px = 500\n"
                           "[mask]\nrows = 7\ncols = 9\npitch_m = 0.02\n[storage]\nstate_dir = \"state\"\n"
                           "[control]\nsocket = \"control.sock\"\ntcp_port = 7000\ntoken_file = \"token\"\n";
  const std::string token_path = (dir / "token").string();
  struct Case {
    std::string text;
    unsigned token_mode;
    std::string token;
    std::string expected;  // empty: valid
  };
  const std::vector<Case> cases = {
      {good, 0600, "0123456789abcdef\n", ""},
      {good + "tcp_address = \"192.0.2.10\"\n", 0600, "0123456789abcdef\n",
       "control.tcp_address = \"192.0.2.10\": is not a loopback address"},
      {good + "tcp_address = \"0.0.0.0\"\ntcp_allow_remote = true\n", 0600, "0123456789abcdef\n", ""},
      {good, 0644, "0123456789abcdef\n", "control.token_file = \"" + token_path + "\": is accessible by group or others (mode 0644)"},
      {good, 0600, "short\n", "control.token_file = \"" + token_path + "\": the token is 5 characters long: at least 16 are required"},
      {good.substr(0, good.find("token_file")), 0600, "0123456789abcdef\n", "control.token_file: required when control.tcp_port is set"},
  };
  for (const auto& c : cases) {
    io::write_file_atomic(dir / "h.toml", c.text);
    write_private(dir / "token", c.token, c.token_mode);
    const CmdRun r = run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "h.toml").string());
    EXPECT_EQ(r.status, c.expected.empty() ? 0 : 78) << r.out;
    EXPECT_NE(r.out.find(c.expected.empty() ? ": valid" : c.expected), std::string::npos) << "message: " << r.out << "expected: " << c.expected;
  }
  // Started for real (not --check-config), a world-readable token stops it before anything else.
  io::write_file_atomic(dir / "h.toml", good);
  write_private(dir / "token", "0123456789abcdef\n", 0644);
  Process daemon({HANDEYED_PATH, "--config", (dir / "h.toml").string()}, dir / "handeyed.log");
  const auto status = daemon.wait_exit(kEventually);
  ASSERT_TRUE(status.has_value()) << "handeyed kept running with a world-readable token file";
  EXPECT_EQ(*status, 78);
  EXPECT_NE(io::read_file(dir / "handeyed.log").find(token_path + "\": is accessible by group or others"), std::string::npos)
      << io::read_file(dir / "handeyed.log");
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, UnprivilegedUnixPeerMayNotMoveTheRobot) {
  if (::geteuid() != 0) {
    GTEST_SKIP() << "needs root: the test switches a child process to uid/gid 65534 (nobody) to be an unprivileged peer "
                    "of the control socket; run the system tests as root to cover it";
  }
  const fs::path dir = fresh_dir("nobody");
  ::chmod(dir.c_str(), 0755);  // nobody may reach the socket inside
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--daemon-config", (dir / "handeyed.toml").string(), "--record",
               (dir / "commands.json").string(), "--lifetime", "120"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  // Anyone may connect (mode 0666): the credentials, not the file mode, decide who moves the robot.
  io::write_file_atomic(dir / "handeyed.toml", io::read_file(dir / "handeyed.toml") + "mode = \"0666\"\n");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");

  // A child that drops to nobody asks for a jog, a calibration and the status; its answers come
  // back through a pipe. Everything it needs is prepared before the fork.
  const std::string socket_path = (dir / "control.sock").string();
  const std::vector<std::string> requests = {R"({"cmd": "jog", "translation_m": [0.01, 0, 0]})" "\n", R"({"cmd": "calibrate"})" "\n",
                                             R"({"cmd": "status"})" "\n"};
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, socket_path.c_str(), sizeof addr.sun_path - 1);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::close(fds[0]);
    auto say = [&](const char* s, std::size_t n) { (void)!::write(fds[1], s, n); };
    if (::setgroups(0, nullptr) != 0 || ::setgid(65534) != 0 || ::setuid(65534) != 0 || ::getuid() != 65534) {
      say("cannot become uid 65534\n", 24);
      ::_exit(3);
    }
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      say("connect failed\n", 15);
      ::_exit(4);
    }
    timeval tv{10, 0};
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    static char line[65536];  // one answer line, passed on whole
    for (const auto& r : requests) {
      (void)::send(fd, r.data(), r.size(), MSG_NOSIGNAL);
      std::size_t n = 0;
      while (n < sizeof line && ::recv(fd, line + n, 1, 0) == 1 && line[n++] != '\n') {
      }
      say(line, n);
    }
    ::_exit(0);
  }
  ::close(fds[1]);
  std::string answers;
  for (int i = 0; i < 10000; ++i) {  // bounded: each read waits at most 10 s, the child writes 3 lines
    pollfd p{fds[0], POLLIN, 0};
    if (::poll(&p, 1, 10000) <= 0) break;
    char b[4096];
    const ssize_t n = ::read(fds[0], b, sizeof b);
    if (n <= 0) break;
    answers.append(b, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  int child_status = -1;
  const auto child_until = std::chrono::steady_clock::now() + kEventually;
  while (::waitpid(child, &child_status, WNOHANG) != child) {
    if (std::chrono::steady_clock::now() > child_until) {
      ::kill(child, SIGKILL);
      ::waitpid(child, &child_status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(WIFEXITED(child_status) && WEXITSTATUS(child_status) == 0)
      << "child status " << child_status << " (signal " << (WIFSIGNALED(child_status) ? WTERMSIG(child_status) : 0) << "): " << answers;
  std::vector<std::string> lines;
  std::istringstream in(answers);
  for (std::string l; lines.size() < 10 && std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 3u) << answers;
  for (int i = 0; i < 2; ++i) {
    const std::string cmd = i == 0 ? "jog" : "calibrate";
    EXPECT_NE(lines[static_cast<std::size_t>(i)].find("\"ok\":false"), std::string::npos) << lines[static_cast<std::size_t>(i)];
    EXPECT_NE(lines[static_cast<std::size_t>(i)].find(cmd + ": not permitted: only root may move the robot (control.group is not set) (peer uid 65534)"),
              std::string::npos)
        << lines[static_cast<std::size_t>(i)];
  }
  EXPECT_NE(lines[2].find("\"ok\":true"), std::string::npos) << lines[2];
  EXPECT_NE(lines[2].find("\"state\":\"idle\""), std::string::npos) << lines[2];
  // Root still may: the same socket, the test's own credentials.
  EXPECT_NE(raw_request(dir / "control.sock", R"({"cmd": "status"})").find("\"ok\":true"), std::string::npos);
  EXPECT_EQ(daemon.stop(), 0);
  const std::string log = io::read_file(dir / "handeyed.log");
  EXPECT_NE(log.find("control: jog refused to uid 65534 (gid 65534)"), std::string::npos) << log;
  EXPECT_NE(log.find("control: calibrate refused to uid 65534 (gid 65534)"), std::string::npos) << log;
  EXPECT_EQ(sim.stop(), 0);
  ASSERT_TRUE(wait_for_file(dir / "commands.json", kEventually));
  EXPECT_EQ(count_moves(dir / "commands.json"), 0) << "the robot was commanded to move";
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// handeyed killed with SIGKILL at three moments of storing a result (tests/system/kill_shim.cpp,
// preloaded): half-way through writing result.json's temporary file, just before the rename, just
// after it. After each kill result.json is complete: the previous result for the first two, the
// new one for the last. A restarted daemon serves that, removes the temporary the kill left, and
// never lists it in the history.
TEST(System, SigkillWhileStoringAResultLeavesThePreviousOrTheNewOne) {
  const fs::path dir = fresh_dir("sigkill");
  const fs::path state = dir / "state";
  const fs::path result = state / "result.json";
  std::string previous = seed_result(dir, result);
  ASSERT_FALSE(previous.empty());
  struct Case {
    std::string at;
    bool new_result;  // the rename happened before the kill
  };
  int runs = 0;
  for (const Case& c : {Case{"write", false}, Case{"rename", false}, Case{"dirsync", true}}) {
    SCOPED_TRACE("killed at " + c.at);
    // A simulator per case: Aravis's fake camera keeps a killed client as its controller (any
    // client's heartbeat read renews it), so a restarted daemon could not stream from it.
    fs::remove(dir / "handeyed.toml");
    Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
                 "--daemon-config", (dir / "handeyed.toml").string(), "--views", "8", "--lifetime", "120"},
                dir / ("sim_" + c.at + ".log"));
    ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / ("sim_" + c.at + ".log"));
    generous_timing(dir / "handeyed.toml");
    {
      Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / ("handeyed_" + c.at + ".log"),
                     {std::string("LD_PRELOAD=") + HANDEYE_KILL_SHIM_PATH, "HANDEYE_KILL_AT=" + c.at, "HANDEYE_KILL_FILE=" + result.string(),
                      "ASAN_OPTIONS=verify_asan_link_order=0"});
      ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / ("handeyed_" + c.at + ".log"));
      const CmdRun cal = run(ctl(dir) + " calibrate");
      EXPECT_NE(cal.status, 0) << cal.out;  // the daemon died before it answered
      ASSERT_TRUE(daemon.wait_exit(kEventually).has_value()) << cal.out;
      ASSERT_EQ(daemon.signal(), SIGKILL) << io::read_file(dir / ("handeyed_" + c.at + ".log"));
    }
    ++runs;
    // What the kill left: the history copy (written first), result.json complete, and the
    // temporary if the kill came before the rename.
    const fs::path entry = newest_in(state / "history");
    ASSERT_FALSE(entry.empty());
    const std::string stored = io::read_file(entry);
    ASSERT_NE(stored, previous);
    const std::string expected = c.new_result ? stored : previous;
    EXPECT_EQ(io::read_file(result), expected);
    EXPECT_EQ(temporaries_under(state).size(), c.new_result ? 0u : 1u);

    // The restarted daemon takes the camera before READY. Aravis's fake camera still holds the
    // killed daemon as its controller (a real camera lets it go after its heartbeat timeout, and
    // systemd's next restart gets it), so the cell is restarted as well.
    EXPECT_EQ(sim.stop(), 0);
    fs::remove(dir / "handeyed.toml");
    Process sim_again({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
                       "--daemon-config", (dir / "handeyed.toml").string(), "--lifetime", "120"},
                      dir / ("sim_after_" + c.at + ".log"));
    ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / ("sim_after_" + c.at + ".log"));
    generous_timing(dir / "handeyed.toml");
    Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / ("handeyed_after_" + c.at + ".log"));
    ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / ("handeyed_after_" + c.at + ".log"));
    const json served = json::parse(run(ctl(dir) + " --json result").out, nullptr, false);
    ASSERT_TRUE(served.is_object() && served.contains("text")) << served;
    EXPECT_EQ(served["text"].get<std::string>(), expected);
    EXPECT_FALSE(json::parse(expected, nullptr, false).is_discarded());
    EXPECT_TRUE(temporaries_under(state).empty());
    const json history = json::parse(run(ctl(dir) + " --json history").out, nullptr, false);
    ASSERT_TRUE(history.is_object() && history.contains("history")) << history;
    EXPECT_EQ(history["history"].size(), static_cast<std::size_t>(runs)) << history;
    for (const auto& n : history["history"]) EXPECT_NE(n.get<std::string>()[0], '.') << history;
    EXPECT_EQ(daemon.stop(), 0);
    EXPECT_EQ(sim_again.stop(), 0);
    previous = expected;
  }
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// The disk fills up: the state directory on a 64 MiB tmpfs that only this test sees
// (tests/support/private_tmpfs.hpp), filled before a calibration. The calibration ends with
// ok = false, an error naming the file that could not be written and the system's reason, and
// the session that could not be recorded is removed; the previous result is still served and no
// temporary is left. Once space is freed the next calibration is stored, without a restart.
TEST(System, FullDiskDuringAStoreKeepsThePreviousResultAndNamesTheFile) {
  const fs::path dir = fresh_dir("fulldisk");
  fs::create_directories(dir / "disk");
  test::PrivateTmpfs disk(dir / "disk", "size=64m");
  if (!disk.ok()) GTEST_SKIP() << "no private tmpfs here (" << disk.error() << ")";
  const fs::path state = disk.path() / "state";
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--state-dir", state.string(), "--views", "8", "--lifetime", "240"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  const std::string previous = seed_result(dir, state / "result.json");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");

  ASSERT_EQ(fill_until_full(disk.path() / "filler"), ENOSPC);
  const CmdRun cal = run(ctl(dir) + " --json calibrate");
  EXPECT_NE(cal.status, 0) << cal.out;
  const auto lines = json_lines(cal.out);
  ASSERT_FALSE(lines.empty()) << cal.out;
  const json& done = lines.back();
  ASSERT_EQ(done.value("event", ""), "done") << done;
  EXPECT_FALSE(done.value("ok", true)) << done;
  EXPECT_EQ(done.value("status", ""), "store_failed") << done;
  const std::string error = done.value("error", "");
  std::printf("full disk: %s\n", error.c_str());
  EXPECT_NE(error.find("cannot store the result"), std::string::npos) << error;
  EXPECT_NE(error.find("No space left on device"), std::string::npos) << error;
  EXPECT_NE(error.find((state / "history").string() + "/"), std::string::npos) << error;  // the file
  EXPECT_NE(done.value("session_error", "").find("No space left on device"), std::string::npos) << done;
  const json served = json::parse(run(ctl(dir) + " --json result").out, nullptr, false);
  ASSERT_TRUE(served.is_object() && served.contains("text")) << served;
  EXPECT_EQ(served["text"].get<std::string>(), previous);
  const json status = json::parse(run(ctl(dir) + " --json status").out, nullptr, false);
  EXPECT_NE(status.value("last_error", "").find("No space left on device"), std::string::npos) << status;
  EXPECT_TRUE(temporaries_under(state).empty());
  EXPECT_TRUE(newest_in(state / "sessions").empty()) << newest_in(state / "sessions");  // removed
  EXPECT_TRUE(newest_in(state / "history").empty()) << newest_in(state / "history");

  // Space again.
  fs::remove(disk.path() / "filler");
  const CmdRun again = run(ctl(dir) + " calibrate");
  EXPECT_EQ(again.status, 0) << again.out << io::read_file(dir / "handeyed.log");
  const std::string stored = io::read_file(state / "result.json");
  EXPECT_NE(stored, previous);
  EXPECT_EQ(io::read_file(newest_in(state / "history")), stored);
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);
  disk.stop();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// Lost GigE packets during a calibration: the simulator's camera drops 0.1 % of its stream packets
// and never resends, so about 40 % of its 1024 x 768 frames (580 packets each) arrive incomplete.
// The driver skips them; the calibration succeeds as accurately as without loss, and the done
// event counts the frames discarded.
TEST(System, CalibrationUnderPacketLossSucceeds) {
  const fs::path dir = fresh_dir("loss");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--truth", (dir / "truth.json").string(), "--daemon-config", (dir / "handeyed.toml").string(),
               "--packet-loss", "0.001", "--views", "10", "--lifetime", "240"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  generous_timing(dir / "handeyed.toml");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  const CmdRun cal = run(ctl(dir) + " --json calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out << io::read_file(dir / "handeyed.log");
  const auto lines = json_lines(cal.out);
  ASSERT_FALSE(lines.empty());
  const json& done = lines.back();
  ASSERT_TRUE(done.value("ok", false)) << done;
  int skipped = 0;
  for (const auto& l : lines) skipped += l.value("stage", "") == "skipped";
  const auto incomplete = done["timing"].value("incomplete_frames", 0);
  const auto frames = done["timing"].value("frames", 0);
  const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
  const core::Pose X = pose_of(done["result"]["flange_T_camera"]);
  const double rot_err = core::rotation_error_deg(X, truth.flange_T_camera);
  const double tr_err = core::translation_error_m(X, truth.flange_T_camera);
  std::printf("0.1 %% packet loss: %d frames used, %d incomplete frames discarded, %d views skipped, %d views used; "
              "rotation error %.4f deg, translation error %.3f mm\n",
              frames, incomplete, skipped, done["result"]["views_used"].get<int>(), rot_err, tr_err * 1e3);
  EXPECT_GT(incomplete, 0);  // the loss was in effect
  EXPECT_LT(rot_err, 0.05);
  EXPECT_LT(tr_err, 3e-4);
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// A camera that answers control packets but whose frames never arrive (here the simulator drops
// every stream packet, as a filtered GVSP port would) stops handeyed before READY with the
// reason, status 69 (systemd retries), instead of failing the first calibration.
TEST(System, ACameraWhoseFramesNeverArriveStopsTheDaemonAtStart) {
  const fs::path dir = fresh_dir("noframes");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--packet-loss", "1", "--lifetime", "60"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  const auto status = daemon.wait_exit(kEventually);
  const std::string log = io::read_file(dir / "handeyed.log");
  ASSERT_TRUE(status.has_value()) << "handeyed kept running without frames: " << log;
  EXPECT_EQ(*status, 69) << log;
  EXPECT_NE(log.find("gige:127.0.0.1"), std::string::npos) << log;
  EXPECT_NE(log.find("no frame arrives at start"), std::string::npos) << log;
  EXPECT_NE(log.find("incomplete frames"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(dir / "control.sock")) << "the control socket was served without a camera";
  EXPECT_EQ(sim.stop(), 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// ---- issue 12: the camera watch (class 6) and speed resolution (class 9) ----
namespace {

// Starts handeye-sim and waits (bounded) for the configuration it writes once its robot and camera
// serve. One simulated camera can serve 127.0.0.1 at a time: while another simulator holds it (a
// test run of another checkout on this machine), it exits 69 naming the lock, and is started again.
std::unique_ptr<Process> start_sim(const std::vector<std::string>& args, const fs::path& dir) {
  for (int attempt = 0; attempt < 60; ++attempt) {
    auto sim = std::make_unique<Process>(args, dir / "sim.log");
    for (int i = 0; i < 400; ++i) {  // 20 s
      std::error_code ec;
      if (fs::exists(dir / "handeyed.toml", ec) && fs::file_size(dir / "handeyed.toml", ec) > 0) return sim;
      if (sim->wait_exit(std::chrono::milliseconds(50))) break;
    }
    if (io::read_file(dir / "sim.log").find("another simulated camera serves") == std::string::npos) return sim;
    std::this_thread::sleep_for(std::chrono::seconds(2));
  }
  return nullptr;
}

// handeyectl --json status, parsed (an empty object when it failed).
json status_of(const fs::path& dir) {
  const CmdRun r = run(ctl(dir) + " --json status");
  const auto lines = json_lines(r.out);
  return lines.empty() ? json::object() : lines.back();
}

// A datagram socket of the test's own for the notify protocol; what it received, drained.
class NotifySocket {
 public:
  explicit NotifySocket(const fs::path& path) : path_(path) {
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    bound_ = fd_ >= 0 && ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
  }
  ~NotifySocket() {
    if (fd_ >= 0) ::close(fd_);
  }
  NotifySocket(const NotifySocket&) = delete;
  NotifySocket& operator=(const NotifySocket&) = delete;
  [[nodiscard]] bool bound() const { return bound_; }
  const std::string& drain() {
    char buf[2048];
    for (int i = 0; i < 10000; ++i) {  // bounded
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) break;
      seen_ += std::string(buf, static_cast<std::size_t>(n)) + "\n";
    }
    return seen_;
  }

 private:
  fs::path path_;
  int fd_ = -1;
  bool bound_ = false;
  std::string seen_;
};

// Polls status (bounded) until pred holds; every camera state seen goes into `states`.
bool camera_status_until(const fs::path& dir, const std::function<bool(const json&)>& pred, std::chrono::seconds bound,
                         std::set<std::string>* states = nullptr, json* last = nullptr) {
  const auto until = std::chrono::steady_clock::now() + bound;
  while (std::chrono::steady_clock::now() < until) {
    const json st = status_of(dir);
    if (st.contains("camera") && st["camera"].is_object()) {
      if (states) states->insert(st["camera"].value("state", std::string()));
      if (last) *last = st;
      if (pred(st["camera"])) return true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  return false;
}

bool log_has(const fs::path& log, const std::string& text, std::chrono::seconds bound) {
  const auto until = std::chrono::steady_clock::now() + bound;
  while (std::chrono::steady_clock::now() < until) {
    std::error_code ec;
    if (fs::exists(log, ec) && io::read_file(log).find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

}  // namespace

// Issue 12, class 6: the camera stalls (it goes off the network for 3 s, as a camera that freezes,
// and comes back as after a power cycle), then restarts. status and systemd's STATUS line show the
// camera's state and reason while it is gone; the daemon reopens it by itself, with no grab and no
// restart, and grabs work again. Before, status showed the camera fine and every later grab failed.
TEST(System, ACameraThatStallsOrRestartsShowsInStatusAndRecovers) {
  const fs::path dir = fresh_dir("camera_watch");
  const auto sim_process = start_sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--lifetime", "240"},
                                     dir);
  ASSERT_TRUE(sim_process && fs::exists(dir / "handeyed.toml")) << io::read_file(dir / "sim.log");
  Process& sim = *sim_process;
  NotifySocket notify(dir / "notify.sock");
  ASSERT_TRUE(notify.bound());
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log",
                 {"NOTIFY_SOCKET=" + (dir / "notify.sock").string()});
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  json st = status_of(dir);
  ASSERT_TRUE(st.contains("camera") && st["camera"].is_object()) << "status tells nothing of the camera's state: " << st;
  ASSERT_EQ(st["camera"].value("state", std::string()), "ok") << st;
  EXPECT_EQ(st["camera"].value("device", std::string()), std::string("gige:127.0.0.1")) << st;

  // The stall: 3 s off the network.
  const auto off = std::chrono::steady_clock::now();
  ASSERT_EQ(::kill(sim.pid(), SIGUSR1), 0);
  ASSERT_TRUE(log_has(dir / "sim.log", "off the network", std::chrono::seconds(5))) << io::read_file(dir / "sim.log");
  std::set<std::string> states;
  json last;
  ASSERT_TRUE(camera_status_until(dir, [](const json& c) { return c.value("state", std::string()) != "ok"; }, std::chrono::seconds(20),
                                  &states, &last))
      << "status never showed the camera gone: " << last;
  EXPECT_NE(last["camera"].value("reason", std::string()).find(std::string("gige:127.0.0.1")), std::string::npos) << last;
  std::this_thread::sleep_until(off + std::chrono::seconds(3));
  ASSERT_EQ(::kill(sim.pid(), SIGUSR1), 0);
  ASSERT_TRUE(log_has(dir / "sim.log", "back, as after a power cycle", std::chrono::seconds(5)));
  ASSERT_TRUE(camera_status_until(
      dir, [](const json& c) { return c.value("state", std::string()) == "ok" && c.value("reopens", 0) >= 1; }, std::chrono::seconds(60),
      &states, &last))
      << "the camera was not reopened: " << last << io::read_file(dir / "handeyed.log");
  const std::string status_lines = notify.drain();
  EXPECT_TRUE(status_lines.find("; camera stalled (gige:127.0.0.1") != std::string::npos ||
              status_lines.find("; camera lost (gige:127.0.0.1") != std::string::npos)
      << status_lines;
  std::string seen;
  for (const auto& s : states) seen += s + " ";
  std::printf("camera states seen in status during the stall: %s\n", seen.c_str());
  CmdRun grab = run(ctl(dir) + " --json grab");
  EXPECT_EQ(grab.status, 0) << grab.out;
  EXPECT_NE(grab.out.find("\"detected\":true"), std::string::npos) << grab.out;

  // A restart: reopened again.
  ASSERT_EQ(::kill(sim.pid(), SIGUSR2), 0);
  ASSERT_TRUE(log_has(dir / "sim.log", "restarted (SIGUSR2)", std::chrono::seconds(5)));
  ASSERT_TRUE(camera_status_until(
      dir, [](const json& c) { return c.value("state", std::string()) == "ok" && c.value("reopens", 0) >= 2; }, std::chrono::seconds(60),
      nullptr, &last))
      << "the restarted camera was not reopened: " << last << io::read_file(dir / "handeyed.log");
  grab = run(ctl(dir) + " --json grab");
  EXPECT_EQ(grab.status, 0) << grab.out;
  EXPECT_NE(grab.out.find("\"detected\":true"), std::string::npos) << grab.out;
  const std::string log = io::read_file(dir / "handeyed.log");
  EXPECT_NE(log.find("camera gige:127.0.0.1: reopened"), std::string::npos) << log;
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// Issue 12, class 6: the camera dies in the middle of a calibration. The calibration stops after
// procedure.max_frameless_views (3) views without a frame, naming the camera and the reason; the
// robot is not sent to the remaining views and ends at rest. Before, the robot was moved through
// every planned view (29 views, 165 s in the reported cell) before the run failed.
TEST(System, ACameraThatDiesDuringACalibrationStopsItWithinABoundedNumberOfViews) {
  const fs::path dir = fresh_dir("camera_dies");
  const auto sim_process = start_sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
               "--lifetime", "240"},
                                     dir);
  ASSERT_TRUE(sim_process && fs::exists(dir / "handeyed.toml")) << io::read_file(dir / "sim.log");
  Process& sim = *sim_process;
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  Process client({HANDEYECTL_PATH, "--socket", (dir / "control.sock").string(), "--json", "calibrate"}, dir / "client.log");
  ASSERT_TRUE(log_has(dir / "client.log", "\"view\":3,", std::chrono::seconds(60))) << io::read_file(dir / "client.log");
  const auto died = std::chrono::steady_clock::now();
  ASSERT_EQ(::kill(sim.pid(), SIGUSR1), 0);  // off the network for good
  // Bounded wait only; the figure is printed, not asserted.
  const auto client_status = client.wait_exit(std::chrono::seconds(150));
  ASSERT_TRUE(client_status.has_value()) << "the calibration went on without a camera: " << io::read_file(dir / "client.log");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - died).count();
  EXPECT_EQ(*client_status, 1);
  const auto lines = json_lines(io::read_file(dir / "client.log"));
  ASSERT_FALSE(lines.empty());
  const json& done = lines.back();
  EXPECT_EQ(done.value("event", std::string()), "done") << done;
  EXPECT_FALSE(done.value("ok", true)) << done;
  EXPECT_EQ(done.value("status", std::string()), "camera_failed") << done;
  const std::string error = done.value("error", std::string());
  EXPECT_NE(error.find("camera gige:127.0.0.1: no frame in 3 views in a row"), std::string::npos) << error;
  int planned = 0;
  for (const auto& l : lines) planned = std::max(planned, l.value("views_planned", 0));
  // The views without a frame, as the error names them: "(views 4, 5, 6)".
  std::smatch m;
  ASSERT_TRUE(std::regex_search(error, m, std::regex(R"(\(views ([0-9]+), ([0-9]+), ([0-9]+)\))"))) << error;
  const int last_view = std::stoi(m[3].str());
  std::printf("camera died at view 3 of %d: the calibration stopped at view %d, %.1f s later (%s)\n", planned, last_view, seconds,
              error.c_str());
  ASSERT_GT(planned, 10);
  EXPECT_LE(last_view, 3 + 1 + 3) << "views visited after the camera died (it died during view 3 or the move to view 4)";
  // The robot ends at rest: the link is ready, not moving.
  const json st = status_of(dir);
  EXPECT_EQ(st["robot"].value("link", std::string()), "ready") << st;
  EXPECT_NE(st["camera"].value("state", std::string()), "ok") << st;
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);
  // The robot was not sent to the views after the bound (view 1 is the start pose: no move).
  const json cmds = json::parse(io::read_file(dir / "commands.json"));
  int moves = 0;
  for (const auto& c : cmds["commands"]) moves += c["kind"] == "move";
  EXPECT_LE(moves, (last_view - 1) + 1) << "moves: views 2 to the last frameless one, and the return; none after the bound";
  EXPECT_LT(moves, planned - 1);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// Issue 12, class 9: speeds below the link's resolution (jog 0.0005 m/s on UR's mm/s register,
// procedure.speed_m_s = 0.0001) were accepted and written as 0 (or rounded up). The configuration is
// refused with status 78, a jog at the request; the controller is sent nothing.
TEST(System, SpeedsBelowTheLinksResolutionAreRefusedInTheConfigurationAndAtTheJog) {
  const fs::path dir = fresh_dir("speed_step");
  const auto sim_process = start_sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/ur.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
               "--lifetime", "120"},
                                     dir);
  ASSERT_TRUE(sim_process && fs::exists(dir / "handeyed.toml")) << io::read_file(dir / "sim.log");
  Process& sim = *sim_process;
  const std::string cell = io::read_file(dir / "handeyed.toml");
  // The configuration: the UR map's speed register is uint16 mm/s; PiPER's step is 1 % of 0.2 m/s.
  struct Case {
    std::string text;
    std::string expected;
  };
  const std::string slow = std::regex_replace(cell, std::regex("\nspeed_m_s = 0.2\n"), "\nspeed_m_s = 0.0001\n");
  const std::string can = std::regex_replace(std::regex_replace(cell, std::regex("link = \"modbus\""), "link = \"can\""),
                                             std::regex("\nspeed_m_s = 0.2\n"), "\nspeed_m_s = 0.0015\n");
  for (const Case& c : {Case{slow, "procedure.speed_m_s = 0.0001: below the speed resolution of the robot link, 0.001 m/s (target.speed"},
                        Case{can, "procedure.speed_m_s = 0.0015: below the speed resolution of the robot link, 0.002 m/s (PiPER speed percent"}}) {
    ASSERT_NE(c.text, cell);
    io::write_file_atomic(dir / "bad.toml", c.text);
    const CmdRun r = run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "bad.toml").string());
    EXPECT_EQ(r.status, 78) << r.out;
    EXPECT_NE(r.out.find(c.expected), std::string::npos) << r.out;
  }
  EXPECT_EQ(run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "handeyed.toml").string()).status, 0);
  // A started daemon refuses it too, before touching the robot.
  io::write_file_atomic(dir / "bad.toml", slow);
  Process refused({HANDEYED_PATH, "--config", (dir / "bad.toml").string()}, dir / "refused.log");
  const auto refused_status = refused.wait_exit(std::chrono::seconds(20));
  ASSERT_TRUE(refused_status.has_value());
  EXPECT_EQ(*refused_status, 78) << io::read_file(dir / "refused.log");

  // The jog: refused at the request with the step in the message; a jog at the step is carried out.
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  CmdRun jog = run(ctl(dir) + " jog --translation 0.0002 0 0 --speed 0.0005");
  EXPECT_EQ(jog.status, 1) << jog.out;
  EXPECT_NE(jog.out.find("speed 0.0005 m/s is below the speed resolution of the robot link, 0.001 m/s"), std::string::npos) << jog.out;
  jog = run(ctl(dir) + " jog --translation 0.0002 0 0 --speed 0.001");
  EXPECT_EQ(jog.status, 0) << jog.out;
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);
  const json cmds = json::parse(io::read_file(dir / "commands.json"));
  std::vector<json> moves;
  for (const auto& c : cmds["commands"]) {
    if (c["kind"] == "move") moves.push_back(c);
  }
  ASSERT_EQ(moves.size(), 1u) << cmds.dump();  // the jog at the step; the daemon's stop at exit aside
  EXPECT_NEAR(moves[0]["speed_m_s"].get<double>(), 0.001, 1e-9);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// ---- Issue 12: hardening of the service, its files and its connections -----------------------------

namespace {

// handeye-sim (recording every command) and handeyed configured for it; `control` is appended to
// the configuration's [control] table, the last one the simulator writes.
struct SimCell {
  explicit SimCell(const std::string& name, const std::string& control = "", const std::vector<std::string>& sim_extra = {},
                   const std::function<void(const fs::path&)>& prepare = {})
      : dir(fresh_dir(name)) {
    std::vector<std::string> args = {HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--truth", (dir / "truth.json").string(),
                                     "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
                                     "--lifetime", "240"};
    args.insert(args.end(), sim_extra.begin(), sim_extra.end());
    sim = std::make_unique<Process>(args, dir / "sim.log");
    if (!wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) return;
    if (!control.empty()) io::write_file_atomic(dir / "handeyed.toml", io::read_file(dir / "handeyed.toml") + control);
    if (prepare) prepare(dir);
    start_daemon();
  }
  void start_daemon(const std::string& log = "handeyed.log") {
    daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / log);
    ready = wait_for_daemon(dir);
  }
  [[nodiscard]] std::string log() const {
    std::error_code ec;
    if (fs::exists(dir / "handeyed.log", ec)) return io::read_file(dir / "handeyed.log");
    return "(handeyed not started) " + (fs::exists(dir / "sim.log", ec) ? io::read_file(dir / "sim.log") : std::string());
  }
  [[nodiscard]] fs::path socket() const { return dir / "control.sock"; }
  // Stops both (daemon first: exit 0 expected) and returns the commands the robot received.
  json stop_and_record() {
    EXPECT_EQ(daemon->stop(), 0) << log();
    EXPECT_EQ(sim->stop(), 0);
    if (!wait_for_file(dir / "commands.json", std::chrono::seconds(5))) return json::object();
    return json::parse(io::read_file(dir / "commands.json"));
  }
  fs::path dir;
  std::unique_ptr<Process> sim, daemon;
  bool ready = false;
};

std::vector<std::string> command_kinds(const json& record) {
  std::vector<std::string> kinds;
  for (const auto& c : record.value("commands", json::array())) kinds.push_back(c["kind"]);
  return kinds;
}


// Waits (bounded, 20 s) until `done` holds for the daemon's status.
bool wait_for_status(const fs::path& dir, const std::function<bool(const json&)>& done) {
  for (int i = 0; i < 200; ++i) {
    const json st = status_of(dir);
    if (st.is_object() && done(st)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}
bool robot_is(const json& st, const std::string& link) { return st.contains("robot") && st["robot"].value("link", "") == link; }

// 6 s: long enough that the stop arrives during it from a sanitized daemon on a loaded machine (at
// 3 s an ASan run at two tests per core saw the jog end and the next queued one start first).
const std::string kSlowJog = R"({"cmd": "jog", "translation_m": [0.048, 0, 0], "speed_m_s": 0.008})";  // within limits.jog_max_step_m

}  // namespace

// Class 3: four jogs queued on one connection, the first in flight, and an abort from another:
// the robot received one move and then a stop, the jog in flight reports that it was stopped and
// the three others that they were dropped; the log names who aborted. (Before: all four were
// carried out and abort said {"ok": true, "aborting": false}.)
TEST(System, AbortStopsTheJogInFlightAndDropsTheQueuedOnes) {
  SimCell cell("abort_jogs");
  ASSERT_TRUE(cell.ready) << cell.log();
  LineClient jogger(cell.socket());
  ASSERT_TRUE(jogger.send_raw(kSlowJog + "\n" + kSlowJog + "\n" + kSlowJog + "\n" + kSlowJog + "\n"));
  ASSERT_TRUE(wait_for_status(cell.dir, [](const json& st) { return robot_is(st, "moving"); })) << cell.log();
  const CmdRun abort = run(ctl(cell.dir) + " --json abort");
  EXPECT_EQ(abort.status, 0) << abort.out;
  const json reply = json::parse(abort.out, nullptr, false);
  EXPECT_EQ(reply.value("dropped", -1), 3) << abort.out;
  EXPECT_TRUE(reply.value("jog_stopped", false)) << abort.out;
  std::multiset<std::string> errors;
  for (int i = 0; i < 4; ++i) {
    std::string line;
    ASSERT_EQ(jogger.read(line), LineClient::Read::kLine) << i;
    errors.insert(json::parse(line, nullptr, false).value("error", line));
  }
  EXPECT_EQ(errors.count("jog: dropped: the robot was stopped by abort from uid 0 before it started"), 3u) << ::testing::PrintToString(errors);
  EXPECT_EQ(std::count_if(errors.begin(), errors.end(), [](const std::string& e) { return e.rfind("jog: stopped: ", 0) == 0; }), 1)
      << ::testing::PrintToString(errors);
  ASSERT_TRUE(wait_for_status(cell.dir, [](const json& st) { return robot_is(st, "ready"); }));
  const std::string log = cell.log();
  const json record = cell.stop_and_record();
  const auto kinds = command_kinds(record);
  EXPECT_EQ(std::count(kinds.begin(), kinds.end(), "move"), 1) << ::testing::PrintToString(kinds);
  ASSERT_FALSE(kinds.empty());
  EXPECT_EQ(kinds.front(), "move") << ::testing::PrintToString(kinds);
  EXPECT_EQ(kinds.back(), "stop") << ::testing::PrintToString(kinds);
  EXPECT_NE(log.find("control: abort by uid 0: no calibration running, jog stopped, 3 queued motion requests dropped"), std::string::npos) << log;
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 3: a client that goes away during its own jog (killed, or its connection closed) can no
// longer stop it: the daemon stops it. (Before: the jog ran to its end, unwatched.)
TEST(System, AClientThatGoesAwayDuringItsJogStopsIt) {
  SimCell cell("vanished_jog");
  ASSERT_TRUE(cell.ready) << cell.log();
  const json start = json::parse(raw_request(cell.socket(), R"({"cmd": "pose"})"), nullptr, false);
  ASSERT_TRUE(start.contains("base_T_flange")) << start;
  {
    LineClient jogger(cell.socket());
    ASSERT_TRUE(jogger.send_raw(kSlowJog + "\n"));
    ASSERT_TRUE(wait_for_status(cell.dir, [](const json& st) { return robot_is(st, "moving"); })) << cell.log();
  }  // closed
  ASSERT_TRUE(wait_for_status(cell.dir, [](const json& st) { return robot_is(st, "ready"); })) << cell.log();
  // Stopped short of the jog's 48 mm (the jog takes 6 s; it ran to its end before).
  const json end = json::parse(raw_request(cell.socket(), R"({"cmd": "pose"})"), nullptr, false);
  ASSERT_TRUE(end.contains("base_T_flange")) << end;
  const double moved_m = end["base_T_flange"]["translation_m"][0].get<double>() - start["base_T_flange"]["translation_m"][0].get<double>();
  std::printf("the vanished client's jog moved %.1f mm of 48 mm\n", moved_m * 1e3);
  EXPECT_LT(moved_m, 0.048 - 1e-3);
  const std::string log = cell.log();
  const auto kinds = command_kinds(cell.stop_and_record());
  EXPECT_EQ(kinds.size() >= 2 ? std::vector<std::string>(kinds.begin(), kinds.begin() + 2) : kinds, (std::vector<std::string>{"move", "stop"}))
      << ::testing::PrintToString(kinds);
  EXPECT_EQ(std::count(kinds.begin(), kinds.end(), "move"), 1);
  EXPECT_NE(log.find("control: uid 0 closed the connection during its jog: robot stopped"), std::string::npos) << log;
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 3: Ctrl-C on `handeyectl calibrate` aborts the calibration it started (before: the daemon
// went on calibrating, unwatched); a killed client's calibration is aborted too; a calibration
// started with --detach goes on without its client until `handeyectl stop`.
TEST(System, CtrlCOnHandeyectlAbortsTheCalibrationItStarted) {
  SimCell cell("ctrl_c");
  ASSERT_TRUE(cell.ready) << cell.log();
  auto until_view = [&](const fs::path& log, int view) {
    return wait_for_log(log, "view " + std::to_string(view) + " of");
  };
  for (const int sig : {SIGINT, SIGTERM, SIGKILL}) {
    SCOPED_TRACE("signal " + std::to_string(sig));
    const fs::path log = cell.dir / ("client_" + std::to_string(sig) + ".log");
    Process client({HANDEYECTL_PATH, "--socket", cell.socket().string(), "calibrate"}, log);
    ASSERT_TRUE(until_view(log, 2)) << io::read_file(log);
    ::kill(client.pid(), sig);
    const auto status = client.wait_exit(std::chrono::seconds(15));
    ASSERT_TRUE(status.has_value()) << io::read_file(log);
    const std::string out = io::read_file(log);
    if (sig != SIGKILL) {
      EXPECT_EQ(*status, 128 + sig) << out;
      EXPECT_NE(out.find("interrupted: asking handeyed to abort"), std::string::npos) << out;
      EXPECT_NE(out.find("calibration failed"), std::string::npos) << out;
    }
    EXPECT_TRUE(wait_for_status(cell.dir, [](const json& st) { return st.value("state", "") == "idle" && robot_is(st, "ready"); }))
        << cell.log();
  }
  const CmdRun detached = run(ctl(cell.dir) + " calibrate --detach");
  EXPECT_EQ(detached.status, 0) << detached.out;
  EXPECT_NE(detached.out.find("detached"), std::string::npos) << detached.out;
  ASSERT_TRUE(wait_for_log(cell.dir / "handeyed.log", "calibration started"));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // its client is gone by now
  EXPECT_EQ(status_of(cell.dir).value("state", ""), "calibrating");
  const CmdRun stop = run(ctl(cell.dir) + " --json stop");
  EXPECT_EQ(stop.status, 0) << stop.out;
  const json stopped = json::parse(stop.out, nullptr, false);
  EXPECT_TRUE(stopped.is_object() && stopped.value("aborting", false)) << stop.out;
  EXPECT_TRUE(wait_for_status(cell.dir, [](const json& st) { return st.value("state", "") == "idle"; }));
  // None of the four calibrations ran to its end (before, an interrupted client's went on).
  EXPECT_FALSE(fs::exists(cell.dir / "state" / "result.json"));
  const std::string log = cell.log();
  EXPECT_NE(log.find("closed the connection during its calibration: calibration aborted, robot stopped"), std::string::npos) << log;
  EXPECT_NE(log.find("control: stop by uid 0: calibration aborted"), std::string::npos) << log;
  const auto kinds = command_kinds(cell.stop_and_record());
  ASSERT_FALSE(kinds.empty());
  EXPECT_EQ(kinds.back(), "stop");
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 5: a live watcher keeps getting events after any number of short watch sessions (the
// list was capped at 64 and never pruned: the 65th short session pushed the live one out).
TEST(System, ALiveWatcherKeepsItsEventsAfterManyShortWatches) {
  SimCell cell("watchers", "", {"--views", "3"});
  ASSERT_TRUE(cell.ready) << cell.log();
  Process watcher({HANDEYECTL_PATH, "--socket", cell.socket().string(), "--json", "watch"}, cell.dir / "watch.log");
  ASSERT_TRUE(wait_for_log(cell.dir / "watch.log", "\"watching\":true"));
  for (int i = 0; i < 80; ++i) {
    LineClient brief(cell.socket());
    std::string line;
    brief.send_raw("{\"cmd\": \"watch\"}\n");
    ASSERT_EQ(brief.read(line), LineClient::Read::kLine) << i;
  }
  const CmdRun cal = run(ctl(cell.dir) + " calibrate");
  EXPECT_TRUE(wait_for_log(cell.dir / "watch.log", "\"stage\":\"done\"")) << io::read_file(cell.dir / "watch.log") << cal.out;
  watcher.stop();
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

namespace {

// With the socket open to everyone, a child switched to uid 65534 takes every slot it may have
// (seven watches and an idle connection) and a ninth; root then asks for abort and status. With
// `idle_ms`, the idle connection must then be closed after control.idle_timeout_ms and its slot be
// free again.
void lockout(const std::string& name, int idle_ms) {
  SimCell cell(name, "mode = \"0666\"\n" + (idle_ms > 0 ? "idle_timeout_ms = " + std::to_string(idle_ms) + "\n" : std::string()));
  ::chmod(cell.dir.c_str(), 0755);
  ASSERT_TRUE(cell.ready) << cell.log();
  const std::string path = cell.socket().string();
  int to_parent[2], to_child[2];
  ASSERT_EQ(::pipe(to_parent), 0);
  ASSERT_EQ(::pipe(to_child), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::close(to_parent[0]);
    ::close(to_child[1]);
    auto say = [&](const std::string& s) { (void)!::write(to_parent[1], s.data(), s.size()); };
    if (::setgroups(0, nullptr) != 0 || ::setgid(65534) != 0 || ::setuid(65534) != 0) {
      say("cannot become uid 65534\n");
      ::_exit(3);
    }
    std::vector<std::unique_ptr<LineClient>> held;
    std::string line;
    for (int i = 0; i < 7; ++i) {
      held.push_back(std::make_unique<LineClient>(fs::path(path)));
      held.back()->send_raw("{\"cmd\": \"watch\"}\n");
      if (held.back()->read(line) != LineClient::Read::kLine) say("watch " + std::to_string(i) + " not served\n");
    }
    LineClient idle{fs::path(path)};
    LineClient ninth{fs::path(path)};
    say(ninth.read(line) == LineClient::Read::kLine ? "ninth: " + line + "\n" : "ninth: nothing\n");
    say("held\n");
    char go = 0;
    (void)!::read(to_child[0], &go, 1);  // root has been served
    if (idle_ms == 0) ::_exit(0);
    LineClient::Read end;
    for (const auto& l : idle.read_all(end, 5)) say("idle: " + l + "\n");
    say(end == LineClient::Read::kClosed ? "idle: closed\n" : "idle: not closed\n");
    idle.close();
    // Its slot is free once the daemon has seen the close (bounded: it waits at most 2 s for it).
    std::string answer;
    for (int i = 0; i < 100; ++i) {
      LineClient again{fs::path(path)};
      answer = again.ask(R"({"cmd": "status"})");
      if (answer.find("too many clients") == std::string::npos) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    say("again: " + answer + "\n");
    ::_exit(0);
  }
  ::close(to_parent[1]);
  ::close(to_child[0]);
  std::string from_child;
  auto read_child_until = [&](const std::string& marker) {
    for (int i = 0; i < 100 && from_child.find(marker) == std::string::npos; ++i) {
      pollfd p{to_parent[0], POLLIN, 0};
      if (::poll(&p, 1, 30000) <= 0) break;
      char b[4096];
      const ssize_t n = ::read(to_parent[0], b, sizeof b);
      if (n <= 0) break;
      from_child.append(b, static_cast<std::size_t>(n));
    }
    return from_child.find(marker) != std::string::npos;
  };
  ASSERT_TRUE(read_child_until("held\n")) << from_child;
  const CmdRun abort = run(ctl(cell.dir) + " --json abort");
  EXPECT_EQ(abort.status, 0) << abort.out;
  EXPECT_NE(abort.out.find("\"ok\":true"), std::string::npos) << abort.out;
  EXPECT_EQ(run(ctl(cell.dir) + " status").status, 0);
  (void)!::write(to_child[1], "g", 1);
  if (idle_ms > 0) {
    EXPECT_TRUE(read_child_until("again: ")) << from_child;
    read_child_until("\"state\"");
  }
  ::close(to_parent[0]);
  ::close(to_child[1]);
  int status = 0;
  for (int i = 0; i < 200 && ::waitpid(child, &status, WNOHANG) != child; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  if (::waitpid(child, &status, WNOHANG) == 0) {
    ::kill(child, SIGKILL);
    ::waitpid(child, &status, 0);
  }
  EXPECT_EQ(from_child.find("not served"), std::string::npos) << from_child;
  EXPECT_NE(from_child.find("ninth: {\"ok\":false,\"kind\":\"busy\",\"error\":\"too many clients\"}"), std::string::npos) << from_child;
  if (idle_ms > 0) {
    EXPECT_NE(from_child.find("idle: {\"ok\":false,\"kind\":\"timed_out\",\"error\":\"idle for control.idle_timeout_ms = " + std::to_string(idle_ms) +
                              " (it may not move the robot) (connection closed)\"}"),
              std::string::npos)
        << from_child;
    EXPECT_NE(from_child.find("idle: closed"), std::string::npos) << from_child;
    EXPECT_NE(from_child.find("again: {\"ok\":true"), std::string::npos) << from_child;
  }
  const std::string log = cell.log();
  EXPECT_NE(log.find("control: abort by uid 0"), std::string::npos) << log;
  EXPECT_NE(log.find("control: uid 65534 refused: too many clients (control.max_clients = 8 that may not move the robot)"), std::string::npos) << log;
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

}  // namespace

// Class 4: an unprivileged peer (uid 65534) holding every slot it may have cannot keep root out:
// root's abort and status are served, since peers that may move the robot are counted apart; the
// unprivileged ninth is turned away; the log says who aborted. (Before: 8 idle connections from
// uid 65534 exhausted control.max_clients and root's abort failed with a broken pipe.)
TEST(System, AnUnprivilegedPeerCannotLockOutTheOperator) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root: a child process becomes uid 65534";
  lockout("lockout", 0);
}

// Class 4: an unprivileged peer's idle connection is closed after control.idle_timeout_ms with a
// line saying so, and its slot can be taken again; its watches (requests in progress) are kept.
TEST(System, AnIdleUnprivilegedConnectionIsClosed) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root: a child process becomes uid 65534";
  lockout("idle", 2000);
}


// Class 1: result.json holding bytes that are not UTF-8 (and not a result): result in every
// format, export, history and status are answered with JSON lines naming the file; the daemon
// keeps serving and stops cleanly. (Before: it logged critical [json.exception...] and exited 70.)
TEST(System, AStoredResultThatIsNotUtf8IsReportedAndTheDaemonKeepsServing) {
  SimCell cell("not_utf8");
  ASSERT_TRUE(cell.ready) << cell.log();
  const fs::path result = cell.dir / "state" / "result.json";
  for (const std::string& text : std::vector<std::string>{std::string("{\"format\": \"handeye-result/1\", \"x\": \"\xff\"}"), std::string("\xff\xfe\x00 junk", 8)}) {
    { std::ofstream(result, std::ios::binary | std::ios::trunc) << text; }
    for (const std::string req : {R"({"cmd": "result"})", R"({"cmd": "result", "format": "ros"})", R"({"cmd": "result", "format": "urdf"})",
                                  R"({"cmd": "export", "format": "opencv"})"}) {
      const std::string reply = raw_request(cell.socket(), req);
      const json j = json::parse(reply, nullptr, false);
      ASSERT_TRUE(j.is_object()) << req << " -> " << reply << cell.log();
      EXPECT_FALSE(j.value("ok", true)) << reply;
      EXPECT_NE(j.value("error", "").find(result.string() + " is unreadable"), std::string::npos) << reply;
    }
    EXPECT_NE(raw_request(cell.socket(), R"({"cmd": "history"})").find("\"ok\":true"), std::string::npos);
    EXPECT_NE(raw_request(cell.socket(), R"({"cmd": "status"})").find("\"ok\":true"), std::string::npos);
  }
  const std::string log = cell.log();
  EXPECT_EQ(log.find("critical"), std::string::npos) << log;
  (void)cell.stop_and_record();  // exit 0
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 2: links planted in the state directory (by a member of the service's group, which the
// unit's UMask used to allow) are never followed: a grab overlay and an export named like a link
// to result.json and to a file outside are refused and both targets unchanged (before: the overlay
// was written through the link over result.json); the subdirectories are 0750 (one found 0777 is
// tightened); a directory replaced by a link stops the daemon at start (exit 73, named) and
// nothing is written through it.
TEST(System, LinksPlantedInTheStateDirectoryAreNeverFollowed) {
  SimCell cell("links");
  ASSERT_TRUE(cell.ready) << cell.log();
  const fs::path state = cell.dir / "state", outside = cell.dir / "outside";
  const std::string previous = seed_result(cell.dir, state / "result.json");
  fs::create_directories(outside);
  io::write_file_atomic(outside / "secret", "outside\n");
  fs::create_symlink("../result.json", state / "exports" / "evil.png");
  fs::create_symlink(outside / "secret", state / "exports" / "out.json");
  const std::string grab = raw_request(cell.socket(), R"({"cmd": "grab", "overlay": "evil.png"})");
  EXPECT_NE(grab.find("evil.png: it is a symbolic link, not a regular file (left as it is)"), std::string::npos) << grab;
  EXPECT_EQ(io::read_file(state / "result.json"), previous);
  const std::string exp = raw_request(cell.socket(), R"({"cmd": "export", "format": "ros", "name": "out.json"})");
  EXPECT_NE(exp.find("out.json: it is a symbolic link"), std::string::npos) << exp;
  EXPECT_EQ(io::read_file(state / "result.json"), previous);
  EXPECT_EQ(io::read_file(outside / "secret"), "outside\n");
  EXPECT_TRUE(fs::is_symlink(state / "exports" / "evil.png"));
  EXPECT_NE(raw_request(cell.socket(), R"({"cmd": "grab", "overlay": "fine.png"})").find("\"overlay\""), std::string::npos);
  EXPECT_EQ(cell.daemon->stop(), 0);

  // Modes: a directory left group-writable is tightened at start; everything is 0750 / 0640.
  ::chmod((state / "exports").c_str(), 0777);
  cell.start_daemon("handeyed2.log");
  ASSERT_TRUE(cell.ready);
  for (const char* d : {"", "history", "sessions", "exports"}) {
    struct stat st {};
    ASSERT_EQ(::stat((state / d).c_str(), &st), 0) << d;
    EXPECT_EQ(st.st_mode & 07777, 0750u) << "state/" << d;
  }
  struct stat fst {};
  ASSERT_EQ(::stat((state / "exports" / "fine.png").c_str(), &fst), 0);
  EXPECT_EQ(fst.st_mode & 07777, 0640u);
  EXPECT_NE(io::read_file(cell.dir / "handeyed2.log").find("exports: mode 0777 let the group write or others in: set to 0750"), std::string::npos);
  EXPECT_EQ(cell.daemon->stop(), 0);

  // A directory replaced by a link to a folder outside: refused at start, named, not restarted.
  fs::rename(state / "sessions", cell.dir / "sessions.moved");
  fs::create_symlink(outside, state / "sessions");
  Process refused({HANDEYED_PATH, "--config", (cell.dir / "handeyed.toml").string()}, cell.dir / "handeyed3.log");
  const auto status = refused.wait_exit(std::chrono::seconds(30));
  ASSERT_TRUE(status.has_value());
  EXPECT_EQ(*status, 73);
  EXPECT_NE(io::read_file(cell.dir / "handeyed3.log").find((state / "sessions").string() + " is a symbolic link, not a directory: it is not followed"),
            std::string::npos)
      << io::read_file(cell.dir / "handeyed3.log");
  std::set<std::string> outside_entries;
  for (const auto& e : fs::directory_iterator(outside)) outside_entries.insert(e.path().filename().string());
  EXPECT_EQ(outside_entries, std::set<std::string>{"secret"});
  EXPECT_EQ(cell.sim->stop(), 0);
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 5: a client that sends 20,000 result requests and never reads the answers is
// disconnected once control.max_output_bytes of them are queued, logged once; the daemon's
// resident memory stays near where it was (before: it grew from 116 MB to 446 MB) and it keeps
// serving.
TEST(System, AClientThatNeverReadsIsDisconnected) {
  SimCell cell("never_reads");
  ASSERT_TRUE(cell.ready) << cell.log();
  (void)seed_result(cell.dir, cell.dir / "state" / "result.json");
  const long before = rss_kib(cell.daemon->pid());
  {
    LineClient greedy(cell.socket());
    std::string burst;
    for (int i = 0; i < 1000; ++i) burst += "{\"cmd\": \"result\"}\n";
    int sent = 0;
    for (; sent < 20 && greedy.send_raw(burst); ++sent) {
    }
    ASSERT_TRUE(wait_for_log(cell.dir / "handeyed.log", "bytes of answers not read (control.max_output_bytes = 4194304): disconnected")) << cell.log();
    std::printf("never-reading client: %d000 requests sent before the daemon stopped taking them\n", sent);
  }
  const long after = rss_kib(cell.daemon->pid());
  std::printf("handeyed resident memory: %ld KiB before, %ld KiB after (%+ld KiB)\n", before, after, after - before);
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  // Sanitized, resident memory is the sanitizer's: ASan keeps the freed answers in its quarantine
  // (up to 256 MB; +197 MB seen here), so the bound is asserted in the release build only.
  std::printf("resident memory not checked in a sanitizer build (the release build checks it)\n");
#else
  EXPECT_LT(after - before, 64 * 1024) << "resident memory grew by 64 MiB or more";
#endif
  EXPECT_EQ(run(ctl(cell.dir) + " status").status, 0);
  const std::string log = cell.log();
  const auto first = log.find("bytes of answers not read");
  EXPECT_EQ(log.find("bytes of answers not read", first + 1), std::string::npos) << "logged more than once: " << log;
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 11: a client that half-closes its sending side after pose, grab and status still gets all
// three answers, then a clean end (before: pose and grab got none); a request longer than
// control.max_request_bytes without a newline gets its error line and then a clean end, not a
// reset, on the Unix socket and over TCP (before: a reset came before the error).
TEST(System, AnswersArriveAfterAHalfCloseAndBeforeAClose) {
  const int port = free_tcp_port();
  ASSERT_GT(port, 0);
  SimCell cell("half_close", "tcp_port = " + std::to_string(port) + "\ntoken_file = \"token\"\n", {},
               [](const fs::path& d) { write_private(d / "token", "half-close-token-0123456789\n", 0600); });
  ASSERT_TRUE(cell.ready) << cell.log();
  {
    LineClient c(cell.socket());
    ASSERT_TRUE(c.send_raw("{\"cmd\": \"pose\"}\n{\"cmd\": \"grab\"}\n{\"cmd\": \"status\"}\n"));
    c.shutdown_write();
    LineClient::Read end;
    const auto lines = c.read_all(end);
    ASSERT_EQ(lines.size(), 3u) << ::testing::PrintToString(lines);
    std::set<std::string> keys;
    for (const auto& l : lines) {
      const json j = json::parse(l, nullptr, false);
      EXPECT_TRUE(j.value("ok", false)) << l;
      for (const char* k : {"base_T_flange", "detected", "state"}) {
        if (j.contains(k)) keys.insert(k);
      }
    }
    EXPECT_EQ(keys, (std::set<std::string>{"base_T_flange", "detected", "state"}));
    EXPECT_EQ(end, LineClient::Read::kClosed);
  }
  {  // The last request before EOF without its newline (printf '...' | nc -N) is answered too.
    LineClient c(cell.socket());
    ASSERT_TRUE(c.send_raw("{\"cmd\": \"status\"}"));
    c.shutdown_write();
    LineClient::Read end;
    const auto lines = c.read_all(end);
    ASSERT_EQ(lines.size(), 1u);
    EXPECT_NE(lines[0].find("\"state\""), std::string::npos) << lines[0];
    EXPECT_EQ(end, LineClient::Read::kClosed);
  }
  for (const bool tcp : {false, true}) {
    SCOPED_TRACE(tcp ? "tcp" : "unix");
    std::unique_ptr<LineClient> c = tcp ? std::make_unique<LineClient>(port) : std::make_unique<LineClient>(cell.socket());
    (void)c->send_raw(std::string(70000, 'x'));  // more than control.max_request_bytes (65536), no newline
    LineClient::Read end;
    const auto lines = c->read_all(end);
    ASSERT_EQ(lines.size(), 1u) << ::testing::PrintToString(lines);
    EXPECT_EQ(lines[0], "{\"ok\":false,\"kind\":\"bad_request\",\"error\":\"request too long (control.max_request_bytes = 65536)\"}");
    EXPECT_EQ(end, LineClient::Read::kClosed) << "not a clean end (a reset?)";
  }
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 4, over TCP: a peer that does not authenticate within control.auth_timeout_ms is told so
// and closed, so unauthenticated peers cannot hold the TCP slots a token holder needs.
TEST(System, ATcpPeerThatDoesNotAuthenticateInTimeIsClosed) {
  const int port = free_tcp_port();
  ASSERT_GT(port, 0);
  SimCell cell("auth_timeout", "tcp_port = " + std::to_string(port) + "\ntoken_file = \"token\"\nauth_timeout_ms = 1500\n", {},
               [](const fs::path& d) { write_private(d / "token", "auth-timeout-token-0123456789\n", 0600); });
  ASSERT_TRUE(cell.ready) << cell.log();
  std::vector<std::unique_ptr<LineClient>> idle;
  for (int i = 0; i < 8; ++i) idle.push_back(std::make_unique<LineClient>(port));  // the unauthenticated pool, full
  for (auto& c : idle) {
    LineClient::Read end;
    const auto lines = c->read_all(end);
    ASSERT_EQ(lines.size(), 1u);
    EXPECT_EQ(lines[0], "{\"ok\":false,\"kind\":\"unauthenticated\",\"error\":\"not authenticated within control.auth_timeout_ms = 1500 (connection closed)\"}");
    EXPECT_EQ(end, LineClient::Read::kClosed);
  }
  idle.clear();
  // Their slots are free: a token holder gets in (bounded retries while the daemon sees them go).
  std::string auth;
  for (int i = 0; i < 100 && auth.find("\"ok\":true") == std::string::npos; ++i) {
    LineClient c(port);
    auth = c.ask(R"({"cmd": "auth", "token": "auth-timeout-token-0123456789"})");
    if (auth.find("\"ok\":true") == std::string::npos) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_NE(auth.find("\"authenticated\":true"), std::string::npos) << auth;
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// Class 5: an unauthenticated TCP peer sending junk lines makes the daemon log a bounded number
// of lines, then one summary (before: 10 MB of log in 3 s).
TEST(System, JunkFromAnUnauthenticatedPeerIsLoggedBounded) {
  const int port = free_tcp_port();
  ASSERT_GT(port, 0);
  SimCell cell("junk", "tcp_port = " + std::to_string(port) + "\ntoken_file = \"token\"\n", {},
               [](const fs::path& d) { write_private(d / "token", "junk-test-token-0123456789\n", 0600); });
  ASSERT_TRUE(cell.ready) << cell.log();
  {
    LineClient c(port);
    std::string junk;
    for (int i = 0; i < 5000; ++i) junk += "junk " + std::to_string(i) + "\n";
    ASSERT_TRUE(c.send_raw(junk));
    std::string line;
    int answered = 0;
    while (answered < 5000 && c.read(line) == LineClient::Read::kLine) ++answered;
    EXPECT_EQ(answered, 5000);
  }
  ASSERT_TRUE(wait_for_log(cell.dir / "handeyed.log", "similar lines from tcp 127.0.0.1 suppressed")) << cell.log();
  const std::string log = cell.log();
  std::size_t refusals = 0;
  for (auto pos = log.find("request before auth refused"); pos != std::string::npos; pos = log.find("request before auth refused", pos + 1)) ++refusals;
  std::printf("5000 junk lines: %zu refusals logged, %zu bytes of log in all\n", refusals, log.size());
  EXPECT_LE(refusals, 6u) << log;  // five, and the last one quoted in the summary
  EXPECT_LT(log.size(), 64u * 1024);
  (void)cell.stop_and_record();
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

// ---- issue 13 item 3: handeyectl verify on the simulated cell ------------------------------------
namespace {

struct Cell {
  fs::path dir;
  std::unique_ptr<Process> sim, daemon;
};

// A simulated cell (handeye-sim) and its handeyed in `dir` (state in dir/state, kept across
// restarts); `extra` goes to handeye-sim (a seed, a knock, the CAN link).
void start_cell(Cell& cell, const std::string& tag, const std::vector<std::string>& extra) {
  std::vector<std::string> args = {HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--daemon-config",
                                   (cell.dir / "handeyed.toml").string(), "--record", (cell.dir / ("commands_" + tag + ".json")).string(),
                                   "--views", "10", "--lifetime", "240"};
  args.insert(args.end(), extra.begin(), extra.end());
  std::error_code ec;
  fs::remove(cell.dir / "handeyed.toml", ec);
  cell.sim = std::make_unique<Process>(args, cell.dir / ("sim_" + tag + ".log"));
  ASSERT_TRUE(wait_for_file(cell.dir / "handeyed.toml", kEventually)) << io::read_file(cell.dir / ("sim_" + tag + ".log"));
  generous_timing(cell.dir / "handeyed.toml");
  // Five checks of an unchanged cell must hold in each of the three CI stages: at the default false
  // alarm rate (0.1 %) about 1 run in 40 would see one drift. The rate itself is tested in core's
  // VerifyTest over many seeds; the knock below stays far beyond the rarer alarm's threshold
  // (statistic 4300-4750 against 55 at 0.1 %, 24 degrees of freedom).
  {
    std::ofstream f(cell.dir / "handeyed.toml", std::ios::app);
    f << "\n[verify]\nfalse_alarm_rate = 1e-6\n";
  }
  cell.daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (cell.dir / "handeyed.toml").string()},
                                          cell.dir / ("handeyed_" + tag + ".log"));
  ASSERT_TRUE(wait_for_daemon(cell.dir)) << io::read_file(cell.dir / ("handeyed_" + tag + ".log"));
}

// Stops the daemon and the simulator; every move the simulator recorded lay inside the limits.
void stop_cell(Cell& cell, const std::string& tag) {
  EXPECT_EQ(cell.daemon->stop(), 0);
  EXPECT_EQ(cell.sim->stop(), 0);
  cell.daemon.reset();
  cell.sim.reset();
  const fs::path rec = cell.dir / ("commands_" + tag + ".json");
  ASSERT_TRUE(wait_for_file(rec, kEventually));
  const service::Config cfg = service::load_config(cell.dir / "handeyed.toml");
  const json cmds = json::parse(io::read_file(rec));
  for (const auto& c : cmds["commands"]) {
    if (c["kind"] != "move") continue;
    const core::Pose p = pose_of(c);
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(p.translation()[i], cfg.limits.plan.workspace_min_m[i]) << tag;
      EXPECT_LE(p.translation()[i], cfg.limits.plan.workspace_max_m[i]) << tag;
    }
    EXPECT_LE(c["speed_m_s"].get<double>(), cfg.limits.max_speed_m_s + 1e-9) << tag;
  }
}

std::vector<json> check_records(const fs::path& dir) {
  std::vector<json> out;
  std::istringstream in(io::read_file(dir / "state" / "checks.jsonl"));
  for (std::string l; std::getline(in, l);) out.push_back(json::parse(l));
  return out;
}

// The check's figures for the test's output ("statistic S against T"), or "" if it printed none.
std::string check_figures(const std::string& out) {
  const std::size_t at = out.find("statistic ");
  return at == std::string::npos ? std::string() : out.substr(at, out.find_first_of(";\n", at) - at);
}

void verify_cell(bool can_link) {
  Cell cell;
  cell.dir = fresh_dir(std::string("verify") + (can_link ? "_can" : ""));
  auto with = [&](std::vector<std::string> a) {
    if (can_link) a.insert(a.end(), {"--link", "can", "--can-socket", (cell.dir / "can.sock").string()});
    return a;
  };
  const std::vector<std::string> knock = {"--knock", "0.05", "0", "0", "0.3", "0", "0"};  // deg about x, then mm along x
  start_cell(cell, "first", with({"--seed", "1"}));
  // No stored result: a clear error naming it, no motion, nothing recorded.
  const CmdRun none = run(ctl(cell.dir) + " verify");
  EXPECT_EQ(none.status, 66) << none.out;  // kind not_found: EX_NOINPUT (docs/daemon.md)
  EXPECT_NE(none.out.find("no calibration result stored yet"), std::string::npos) << none.out;
  EXPECT_NE(none.out.find("result.json"), std::string::npos) << none.out;
  const CmdRun cal = run(ctl(cell.dir) + " calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out;
  // Unchanged cell: holds, with the figures; stored in checks.jsonl and reported by status.
  const CmdRun holds = run(ctl(cell.dir) + " verify --views 4");
  std::printf("verify (holds): %s\n", check_figures(holds.out).c_str());
  EXPECT_EQ(holds.status, 0) << holds.out << io::read_file(cell.dir / "handeyed_first.log");
  EXPECT_NE(holds.out.find("holds: prediction error"), std::string::npos) << holds.out;
  EXPECT_NE(holds.out.find("back at the start pose"), std::string::npos) << holds.out;
  const json st = json::parse(run(ctl(cell.dir) + " --json status").out);
  ASSERT_TRUE(st.contains("last_check")) << st.dump();
  EXPECT_EQ(st["last_check"]["outcome"], "holds");
  EXPECT_EQ(st["last_check"]["views"], 4);
  stop_cell(cell, "first");

  // The same cell, the simulator's noise drawn again: still holds (the false alarm property over
  // seeds; its rate is tested in core's VerifyTest over many more).
  start_cell(cell, "second", with({"--seed", "2"}));
  const CmdRun holds2 = run(ctl(cell.dir) + " verify");
  std::printf("verify (holds2): %s\n", check_figures(holds2.out).c_str());
  EXPECT_EQ(holds2.status, 0) << holds2.out;
  EXPECT_NE(holds2.out.find("holds:"), std::string::npos) << holds2.out;
  stop_cell(cell, "second");

  // The camera mount knocked by 0.3 mm and 0.05 deg while the cell was off: drifted (exit 1).
  auto knocked = knock;
  knocked.insert(knocked.begin(), {"--seed", "3"});
  start_cell(cell, "knocked", with(knocked));
  const std::string result_before = io::read_file(cell.dir / "state" / "result.json");
  const CmdRun drifted = run(ctl(cell.dir) + " verify");
  std::printf("verify (drifted): %s\n", check_figures(drifted.out).c_str());
  EXPECT_EQ(drifted.status, 1) << drifted.out;
  EXPECT_NE(drifted.out.find("drifted: recalibrate"), std::string::npos) << drifted.out;
  EXPECT_EQ(io::read_file(cell.dir / "state" / "result.json"), result_before);  // a check never touches the result

  // An abort during a check stops the robot: the last command it got is the stop (no return to
  // the start pose after it); recorded as aborted.
  Process client({HANDEYECTL_PATH, "--socket", (cell.dir / "control.sock").string(), "verify", "--views", "6"}, cell.dir / "abort.log");
  ASSERT_TRUE(wait_for_log(cell.dir / "abort.log", "view 2 of")) << io::read_file(cell.dir / "abort.log");
  const CmdRun ab = run(ctl(cell.dir) + " abort");
  EXPECT_EQ(ab.status, 0) << ab.out;
  const auto rc = client.wait_exit(kEventually);
  ASSERT_TRUE(rc.has_value());
  EXPECT_EQ(*rc, 1);
  EXPECT_NE(io::read_file(cell.dir / "abort.log").find("aborted"), std::string::npos) << io::read_file(cell.dir / "abort.log");
  // A client that goes away during its check aborts it as it would its calibration, and the log
  // says it was a check. (Over CAN the abort's stop leaves the PiPER arm in its emergency stop, and
  // the next check is refused until the cell restarts: Modbus only.)
  const std::size_t checks = can_link ? 4u : 5u;
  if (!can_link) {
    Process gone({HANDEYECTL_PATH, "--socket", (cell.dir / "control.sock").string(), "verify", "--views", "6"}, cell.dir / "gone.log");
    ASSERT_TRUE(wait_for_log(cell.dir / "gone.log", "view 2 of")) << io::read_file(cell.dir / "gone.log");
    (void)gone.stop(SIGKILL);
    ASSERT_TRUE(wait_for_log(cell.dir / "handeyed_knocked.log", "closed the connection during its check (verify): check aborted, robot stopped"))
        << io::read_file(cell.dir / "handeyed_knocked.log");
    for (int i = 0; i < 500 && check_records(cell.dir).size() < checks; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const std::vector<json> recs = check_records(cell.dir);
  ASSERT_EQ(recs.size(), checks);
  EXPECT_EQ(recs[0]["outcome"], "holds");
  EXPECT_EQ(recs[2]["outcome"], "drifted");
  EXPECT_EQ(recs[3]["outcome"], "aborted");
  EXPECT_EQ(recs[checks - 1]["outcome"], "aborted");
  EXPECT_EQ(json::parse(run(ctl(cell.dir) + " --json status").out)["last_check"]["outcome"], "aborted");
  stop_cell(cell, "knocked");
  const json knocked_cmds = json::parse(io::read_file(cell.dir / "commands_knocked.json"));
  std::string last;
  for (const auto& c : knocked_cmds["commands"]) last = c["kind"];
  EXPECT_EQ(last, "stop");

  // Recalibrated on the knocked cell: the new result is compared with the previous one.
  knocked[1] = "4";
  start_cell(cell, "recalibrated", with(knocked));
  const CmdRun recal = run(ctl(cell.dir) + " calibrate");
  ASSERT_EQ(recal.status, 0) << recal.out;
  const json stored = json::parse(io::read_file(cell.dir / "state" / "result.json"));
  ASSERT_TRUE(stored.contains("since_previous")) << stored.dump();
  // The knock (0.05 deg about x, 0.3 mm along x) stands out on those two axes, in sigmas.
  EXPECT_GT(std::abs(stored["since_previous"]["translation_sigma"][0].get<double>()), 5.0) << stored["since_previous"].dump();
  EXPECT_GT(std::abs(stored["since_previous"]["rotation_sigma"][0].get<double>()), 5.0) << stored["since_previous"].dump();
  EXPECT_NEAR(stored["since_previous"]["translation_m"][0].get<double>(), 3e-4, 1e-4);
  EXPECT_NE(stored["since_previous"]["sentence"].get<std::string>().find(" sigma in "), std::string::npos)
      << stored["since_previous"].dump();
  const CmdRun after = run(ctl(cell.dir) + " verify");
  std::printf("verify (after): %s\n", check_figures(after.out).c_str());
  EXPECT_EQ(after.status, 0) << after.out;
  EXPECT_NE(after.out.find("stored result: moved"), std::string::npos) << after.out;

  // A corrupt history file: status names it and its line, nothing crashes, the next check appends.
  EXPECT_EQ(cell.daemon->stop(), 0);
  {
    std::ofstream f(cell.dir / "state" / "checks.jsonl", std::ios::app);
    f << "{\"format\": \"handeye-check/1\", \"outcome\": 7}\n";
  }
  cell.daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (cell.dir / "handeyed.toml").string()},
                                          cell.dir / "handeyed_corrupt.log");
  ASSERT_TRUE(wait_for_daemon(cell.dir));
  const json bad = json::parse(run(ctl(cell.dir) + " --json status").out);
  ASSERT_TRUE(bad.contains("check_history_error")) << bad.dump();
  EXPECT_NE(bad["check_history_error"].get<std::string>().find("checks.jsonl: line " + std::to_string(checks + 2)), std::string::npos) << bad.dump();
  const CmdRun again = run(ctl(cell.dir) + " verify");
  std::printf("verify (again): %s\n", check_figures(again.out).c_str());
  EXPECT_EQ(again.status, 0) << again.out;
  EXPECT_NE(io::read_file(cell.dir / "state" / "checks.jsonl").find("\"outcome\": 7}\n{"), std::string::npos);  // kept as it was
  stop_cell(cell, "recalibrated");
  if (!::testing::Test::HasFailure()) fs::remove_all(cell.dir);
}

}  // namespace

TEST(System, VerifyHoldsDriftsAbortsAndRecordsOverModbus) { verify_cell(false); }
TEST(System, VerifyHoldsDriftsAbortsAndRecordsOverCan) { verify_cell(true); }

// Issue 16 item 1 in eye_to_hand, through the processes (rendered images of the mask the flange
// carries, the simulator's truth), mask taught: as TheAdaptivePlanReachesTheFixedPlansStddevsInHalfTheViews,
// the fixed plan's 18-view stddevs (5 % above) as the adaptive plan's target; both results
// checked against the truth and every command against the limits (calibrate_cell).
TEST(System, EyeToHandTheAdaptivePlanReachesTheFixedPlansStddevsInHalfTheViews) {
  adaptive_reaches_the_fixed_plans_stddevs(core::Setup::kEyeToHand);
}

// ---- issue 13 item 2: arms with restricted rotation through the processes ---------------------------
namespace {

// One restricted cell through handeye-sim, handeyed and handeyectl (the fixed plan, `views` views):
// limits.rotation = `rotation`; the mask taught unless `given` names the flange-carried translation's
// components to give (0 x, 1 y, 2 z), taken from the simulator's truth. Realistic noise: the
// simulator's sensor noise and declared pose noise, an undeclared arm error of 20 um and 0.002 deg
// per move. Checks every recorded move against the freedom (from the start orientation the daemon
// returned to), the workspace and the speed; the result against truth.json within 4 of its stddevs,
// the stddevs against figures from the noise; and what was held, in the result and its notes.
void restricted_cell(const std::string& rotation, core::Setup setup, bool can_link, const std::vector<int>& given, int views) {
  const bool to_hand = setup == core::Setup::kEyeToHand;
  const std::string tag = rotation + (to_hand ? "_e2h" : "") + (can_link ? "_can" : "");
  const fs::path dir = fresh_dir("restricted_" + tag);
  constexpr double kArmErrorM = 2e-5, kArmErrorDeg = 0.002;
  std::vector<std::string> args = {HANDEYE_SIM_PATH, "--port", "0", "--map", sim_map(), "--truth", (dir / "truth.json").string(),
                                   "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
                                   "--lifetime", "240", "--views", std::to_string(views), "--setup", std::string(core::to_string(setup)),
                                   "--pose-error-m", std::to_string(kArmErrorM), "--pose-error-deg", std::to_string(kArmErrorDeg)};
  if (!given.empty()) args.push_back("--unknown-mask");
  if (can_link) args.insert(args.end(), {"--link", "can", "--can-socket", (dir / "can.sock").string()});
  Process sim(args, dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", kEventually)) << io::read_file(dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "truth.json", kEventually));
  const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
  generous_timing(dir / "handeyed.toml");
  std::string lines = "plan = \"fixed\"\n";
  const std::string prefix = to_hand ? "flange_t_mask" : "flange_t_camera";
  const char* const axis_names[3] = {"x", "y", "z"};
  char value[64];
  for (const int i : given) {
    // The truth names the mounts eye_in_hand's way: flange_T_mask is its base_T_mask in eye_to_hand.
    const core::Pose& mount = to_hand ? truth.base_T_mask : truth.flange_T_camera;
    std::snprintf(value, sizeof value, "%.17g", mount.translation()[i]);
    lines += prefix + "_" + axis_names[i] + "_m = " + value + "\n";
  }
  add_procedure_lines(dir / "handeyed.toml", lines);
  {
    std::string text = io::read_file(dir / "handeyed.toml");
    const auto at = text.find("[limits]\n");
    ASSERT_NE(at, std::string::npos) << text;
    text.insert(at + std::string("[limits]\n").size(), "rotation = \"" + rotation + "\"\n");
    io::write_file_atomic(dir / "handeyed.toml", text);
  }
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");
  const json read_start = json::parse(raw_request(dir / "control.sock", R"({"cmd": "pose"})"), nullptr, false);
  ASSERT_TRUE(read_start.is_object() && read_start.contains("base_T_flange")) << read_start.dump();
  const CmdRun cal = run(ctl(dir) + " calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out << io::read_file(dir / "handeyed.log");
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);

  // Every move kept the freedom about the start orientation (the return to the start pose, the
  // last move, is the start as the daemon read it), and the workspace and the speed limits.
  ASSERT_TRUE(wait_for_file(dir / "commands.json", kEventually));
  const service::Config cfg = service::load_config(dir / "handeyed.toml");
  ASSERT_EQ(core::to_string(cfg.limits.plan.rotation), rotation);
  std::vector<core::Pose> moves;
  const json record = json::parse(io::read_file(dir / "commands.json"));
  for (const auto& c : record["commands"]) {
    if (c["kind"] != "move") continue;
    moves.push_back(pose_of(c));
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(moves.back().translation()[i], cfg.limits.plan.workspace_min_m[i]);
      EXPECT_LE(moves.back().translation()[i], cfg.limits.plan.workspace_max_m[i]);
    }
    EXPECT_LE(c["speed_m_s"].get<double>(), cfg.limits.max_speed_m_s + 1e-9);
  }
  ASSERT_GE(moves.size(), static_cast<std::size_t>(views));
  const Eigen::Matrix3d start = moves.back().linear();
  // The daemon's reading of the start against the test's own: two reads of the reported rotation
  // noise (pose_sigma_deg per axis), 6 sigma.
  const double read_sigma_rad = cfg.robot.pose_sigma_deg * M_PI / 180;
  EXPECT_LT(core::rotation_angle_between(start, pose_of(read_start["base_T_flange"]).linear()), 6 * std::sqrt(6.0) * read_sigma_rad);
  // A turned pose is recorded as the link carries it: over Modbus the generic map's rotation vector
  // in steps of 1 urad (two poses: up to 2 x sqrt(3) x 0.5 urad across z, 0.45 urad seen), over CAN
  // PiPER's Euler angles, of which a turn about base z changes only the last. An unturned pose is
  // the start's registers again.
  const double across_z_rad = 1e-6 + (can_link ? 0.0 : std::sqrt(3.0) * 1e-6);
  double largest_turn_deg = 0, largest_across_rad = 0;
  for (const core::Pose& p : moves) {
    const Eigen::Vector3d w = core::matrix_to_rotation_vector(p.linear() * start.transpose());  // base frame
    largest_turn_deg = std::max(largest_turn_deg, w.norm() * 180 / M_PI);
    largest_across_rad = std::max(largest_across_rad, w.head<2>().norm());
    EXPECT_LT(rotation == "none" ? w.norm() : w.head<2>().norm(), rotation == "none" ? 1e-6 : across_z_rad) << w.transpose();
    EXPECT_LE((p.translation() - moves.back().translation()).norm(), cfg.limits.plan.max_distance_from_start_m + 1e-6);
  }
  EXPECT_LE(largest_turn_deg, cfg.limits.plan.max_rotation_from_start_deg);
  if (rotation == "about_z") {
    EXPECT_GT(largest_turn_deg, 10.0);  // it did turn (the plan's +-25 deg)
  }

  // The result against the truth, in its own stddevs; what was held, exactly at the given value.
  const json result = json::parse(io::read_file(dir / "state" / "result.json"));
  const std::string mount = core::camera_mount_name(setup);
  const core::Pose X = pose_of(result[mount]);
  const Eigen::Vector3d dt = X.translation() - truth.flange_T_camera.translation();
  const Eigen::Vector3d dw = core::matrix_to_rotation_vector(X.linear() * truth.flange_T_camera.linear().transpose()) * 180 / M_PI;
  const int n = result["views_used"].get<int>();
  EXPECT_EQ(n, views);
  const json& held = result.value("held", json::array());
  ASSERT_EQ(held.size(), given.size()) << result.dump();
  std::string notes;
  for (const auto& note : result["notes"]) notes += note.get<std::string>() + "\n";
  const std::string flange_mount = to_hand ? "flange_T_mask" : "flange_T_camera";
  for (std::size_t k = 0; k < given.size(); ++k) {
    const std::string name = flange_mount + ".t" + axis_names[given[k]];
    EXPECT_EQ(held[k]["name"], name);
    EXPECT_EQ(held[k]["origin"], "given");
    const core::Pose& carried = to_hand ? truth.base_T_mask : truth.flange_T_camera;
    EXPECT_DOUBLE_EQ(held[k]["value_m"].get<double>(), carried.translation()[given[k]]);
    EXPECT_NE(notes.find("held fixed: " + name + " = "), std::string::npos) << notes;
  }
  if (!given.empty()) {  // the session records what was given, so the held set-up replays to the same answer
    fs::path session_dir;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(dir / "state" / "sessions", ec)) session_dir = e.path();
    ASSERT_FALSE(session_dir.empty());
    const json session = json::parse(io::read_file(session_dir / "session.json"));
    for (std::size_t k = 0; k < given.size(); ++k) {
      EXPECT_EQ(session["given_translation_m"][flange_mount][axis_names[given[k]]].get<double>(), held[k]["value_m"].get<double>())
          << session["given_translation_m"].dump();
    }
    const CmdRun replay = run("sh -c '" + std::string(HANDEYECTL_PATH) + " solve " + session_dir.string() + " 2>/dev/null'");
    ASSERT_EQ(replay.status, 0) << replay.out;
    const core::Pose Xr = pose_of(json::parse(replay.out)[mount]);
    EXPECT_LT(core::translation_error_m(Xr, X), 1e-9);
    EXPECT_LT(core::rotation_error_deg(Xr, X), 1e-7);
  }
  // The noise the figures come from: the flange pose error per view (declared and undeclared) and
  // the pixel error's share of one view's camera pose (RMS over the 63 dots, 0.35 m away at f ~ 980 px).
  const double pose_t = std::hypot(cfg.robot.pose_sigma_m, kArmErrorM);
  const double pose_r = std::hypot(cfg.robot.pose_sigma_deg, kArmErrorDeg) * M_PI / 180;
  const double pixel_rad = result["reprojection_rms_px"].get<double>() / 980.0 / std::sqrt(63.0);
  // One view's error, nothing averaged: a stddev above it would be absurd. The camera's position:
  // the flange's, and the turn of the flange and of the camera's view at 0.35 m (in depth 10 times
  // the lateral); its rotation: the flange's, the view's (3 x, the mask spans half the distance),
  // and with the mask unknown the direction of a translation step between two views (sqrt(2) x the
  // flange position error over the step).
  const double one_view_t = std::hypot(pose_t, 0.35 * std::hypot(pose_r, pixel_rad) * 10);
  const double step_rad = given.empty() ? 0.0 : std::sqrt(2.0) * pose_t / cfg.procedure.plan.translation_m;
  const double one_view_deg = std::hypot(std::hypot(pose_r, 3 * pixel_rad), step_rad) * 180 / M_PI;
  std::printf("%s: %d views, largest turn %.1f deg (%.2g rad across z); error %.4f deg, %.3f mm; stddevs (deg) %.5f %.5f %.5f, (mm) %.4f %.4f %.4f; "
              "one view's noise %.5f deg, %.4f mm\n",
              tag.c_str(), n, largest_turn_deg, largest_across_rad, dw.norm(), dt.norm() * 1e3, result["stddev"]["rotation_deg"][0].get<double>(),
              result["stddev"]["rotation_deg"][1].get<double>(), result["stddev"]["rotation_deg"][2].get<double>(),
              result["stddev"]["translation_m"][0].get<double>() * 1e3, result["stddev"]["translation_m"][1].get<double>() * 1e3,
              result["stddev"]["translation_m"][2].get<double>() * 1e3, one_view_deg, one_view_t * 1e3);
  for (int i = 0; i < 3; ++i) {
    const double sr = result["stddev"]["rotation_deg"][i].get<double>();
    const double st = result["stddev"]["translation_m"][i].get<double>();
    std::printf("  axis %d: rotation error %.2f sigma, translation error %.2f sigma\n", i, dw[i] / sr, st > 0 ? dt[i] / st : 0.0);
    EXPECT_LE(std::abs(dw[i]), 4 * sr) << "rotation axis " << i;
    EXPECT_GT(sr, 0.3 * pose_r * 180 / M_PI / std::sqrt(n)) << "rotation axis " << i;
    EXPECT_LT(sr, one_view_deg) << "rotation axis " << i;
    if (!to_hand && std::find(given.begin(), given.end(), i) != given.end()) {
      EXPECT_EQ(st, 0.0) << "held axis " << i;
      EXPECT_LT(std::abs(dt[i]), 1e-9) << "held axis " << i;
      continue;
    }
    EXPECT_LE(std::abs(dt[i]), 4 * st) << "translation axis " << i;
    EXPECT_GT(st, 0.3 * pose_t / std::sqrt(n)) << "translation axis " << i;
    EXPECT_LT(st, one_view_t) << "translation axis " << i;
  }
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

}  // namespace

// A Cartesian gantry (limits.rotation = "none"): the mask taught, the translations only, over Modbus.
TEST(System, RestrictedGantryCellKeepsTheStartOrientationOverModbus) {
  restricted_cell("none", core::Setup::kEyeInHand, false, {}, 8);
}
// A SCARA (about_z): the mask unknown, the camera's height on the flange given from the truth and
// held; translations and turns about base z, over CAN.
TEST(System, RestrictedScaraCellTurnsAboutZOnlyAndHoldsTheGivenHeightOverCan) {
  restricted_cell("about_z", core::Setup::kEyeInHand, true, {2}, 10);
}
// Eye-to-hand on a SCARA: the camera fixed above, the mask taught on the flange, over Modbus.
TEST(System, RestrictedEyeToHandScaraCellTurnsAboutZOnlyOverModbus) {
  restricted_cell("about_z", core::Setup::kEyeToHand, false, {}, 10);
}
