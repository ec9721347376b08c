// System tests: handeye-sim (robot on Modbus/TCP and GigE camera, 127.0.0.1), handeyed and
// handeyectl as separate processes, as an operator runs them; the systemd unit; sd_notify.
#include <arpa/inet.h>
#include <fcntl.h>
#include <grp.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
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

using namespace handeye;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_system_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// A child process, killed (SIGTERM, then SIGKILL) when it goes out of scope.
class Process {
 public:
  Process(const std::vector<std::string>& argv, const fs::path& log, const std::vector<std::string>& env = {}) {
    pid_ = ::fork();
    if (pid_ == 0) {
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
  }
  ~Process() { stop(); }
  [[nodiscard]] pid_t pid() const { return pid_; }
  // SIGTERM and wait (bounded); returns the exit status (-1 if it had to be killed).
  int stop(int sig = SIGTERM) {
    if (pid_ <= 0) return status_;
    ::kill(pid_, sig);
    for (int i = 0; i < 200; ++i) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        pid_ = 0;
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        signal_ = WIFSIGNALED(st) ? WTERMSIG(st) : 0;
        return status_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = 0;
    return -1;
  }
  // Waits (bounded) for the process to exit by itself.
  std::optional<int> wait_exit(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        pid_ = 0;
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        signal_ = WIFSIGNALED(st) ? WTERMSIG(st) : 0;
        return status_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return std::nullopt;
  }
  // The signal that ended the process (0 if it exited, or has not ended).
  [[nodiscard]] int signal() const { return signal_; }

 private:
  pid_t pid_ = -1;
  int status_ = -1;
  int signal_ = 0;
};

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

std::string ctl(const fs::path& dir) { return std::string(HANDEYECTL_PATH) + " --socket " + (dir / "control.sock").string(); }

bool wait_for_daemon(const fs::path& dir) {
  for (int i = 0; i < 150; ++i) {
    if (run(ctl(dir) + " status").status == 0) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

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
  timeval tv{5, 0};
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

// The whole procedure through the processes; checks the result and what the robot was told.
void calibrate_cell(bool unknown_mask, bool restart_check, bool can_link = false) {
  const fs::path dir = fresh_dir(std::string(unknown_mask ? "unknown" : "taught") + (can_link ? "_can" : ""));
  std::vector<std::string> sim_args = {HANDEYE_SIM_PATH, "--port", "0", "--map",
                                       std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
                                       "--truth", (dir / "truth.json").string(), "--daemon-config",
                                       (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
                                       "--lifetime", "240"};
  if (unknown_mask) sim_args.push_back("--unknown-mask");
  if (can_link) {
    for (const std::string a : {"--link", "can", "--can-socket"}) sim_args.push_back(a);
    sim_args.push_back((dir / "can.sock").string());
  }
  Process sim(sim_args, dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
  auto daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                          dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / "handeyed.log");

  // Another client follows the calibration.
  Process watcher({HANDEYECTL_PATH, "--socket", (dir / "control.sock").string(), "watch"}, dir / "watch.log");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const CmdRun cal = run(ctl(dir) + " calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out << io::read_file(dir / "handeyed.log");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  watcher.stop();
  const std::string watched = io::read_file(dir / "watch.log");
  EXPECT_NE(watched.find("view 1 of"), std::string::npos) << watched;
  EXPECT_NE(watched.find("[done] calibration stored"), std::string::npos) << watched;
  EXPECT_NE(cal.out.find("view 1 of"), std::string::npos) << cal.out;
  EXPECT_NE(cal.out.find("calibration stored"), std::string::npos) << cal.out;

  const json result = json::parse(io::read_file(dir / "state" / "result.json"));
  const io::Truth truth = io::parse_truth(io::read_file(dir / "truth.json"), dir / "truth.json");
  const core::Pose X = pose_of(result["flange_T_camera"]);
  const double rot_err = core::rotation_error_deg(X, truth.flange_T_camera);
  const double tr_err = core::translation_error_m(X, truth.flange_T_camera);
  if (can_link) {
    const service::Config written = service::load_config(dir / "handeyed.toml");
    EXPECT_EQ(written.robot.link, "can");
    EXPECT_NE(io::read_file(dir / "handeyed.log").find("unix:" + (dir / "can.sock").string()), std::string::npos)
        << "the daemon's log does not name the CAN link";
  }
  std::printf("%s%s mask: rotation error %.4f deg, translation error %.3f mm, %d views, RMS %.3f px\n",
              can_link ? "CAN, " : "", unknown_mask ? "unknown" : "taught", rot_err, tr_err * 1e3, result["views_used"].get<int>(),
              result["reprojection_rms_px"].get<double>());
  EXPECT_LT(rot_err, 0.05);
  EXPECT_LT(tr_err, 3e-4);
  const Eigen::Vector3d dt = X.translation() - truth.flange_T_camera.translation();
  const Eigen::Vector3d dw = core::matrix_to_rotation_vector(X.linear() * truth.flange_T_camera.linear().transpose()) * 180 / M_PI;
  for (int i = 0; i < 3; ++i) {
    EXPECT_LE(std::abs(dt[i]), 3 * result["stddev"]["translation_m"][i].get<double>()) << "translation axis " << i;
    EXPECT_LE(std::abs(dw[i]), 3 * result["stddev"]["rotation_deg"][i].get<double>()) << "rotation axis " << i;
  }
  EXPECT_EQ(result["base_T_mask"]["estimated"].get<bool>(), unknown_mask);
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
  const core::Pose Xr = pose_of(replayed["flange_T_camera"]);
  EXPECT_LT(core::translation_error_m(Xr, X), 1e-9);
  EXPECT_LT(core::rotation_error_deg(Xr, X), 1e-7);
  EXPECT_EQ(replayed["views_used"], result["views_used"]);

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
  ASSERT_TRUE(wait_for_file(dir / "commands.json", std::chrono::seconds(5)));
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
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

}  // namespace

TEST(System, TaughtMaskCalibrationThroughTheDaemon) { calibrate_cell(false, true); }

TEST(System, UnknownMaskCalibrationThroughTheDaemon) { calibrate_cell(true, false); }

// The same procedure with the robot on the CAN link (PiPER frames over the simulator's seam socket).
TEST(System, TaughtMaskCalibrationOverCan) { calibrate_cell(false, false, true); }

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
  };
  for (const auto& c : cases) {
    io::write_file_atomic(dir / "h.toml", c.text);
    const CmdRun r = run(std::string(HANDEYED_PATH) + " --check-config --config " + (dir / "h.toml").string());
    EXPECT_EQ(r.status, 78) << r.out;
    EXPECT_NE(r.out.find(c.expected), std::string::npos) << "message: " << r.out << "expected: " << c.expected;
  }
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20)));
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
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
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
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(System, SigtermDuringACalibrationStopsTheRobotAndExitsCleanly) {
  const fs::path dir = fresh_dir("sigterm");
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml",
               "--daemon-config", (dir / "handeyed.toml").string(), "--record", (dir / "commands.json").string(),
               "--lifetime", "120"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20)));
  auto daemon = std::make_unique<Process>(std::vector<std::string>{HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()},
                                          dir / "handeyed.log");
  ASSERT_TRUE(wait_for_daemon(dir));
  Process client({HANDEYECTL_PATH, "--socket", (dir / "control.sock").string(), "calibrate"}, dir / "client.log");
  // Wait (bounded) until a few views are done, then SIGTERM the daemon in the middle.
  bool midway = false;
  for (int i = 0; i < 300 && !midway; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    std::error_code ec;
    midway = fs::exists(dir / "client.log", ec) && io::read_file(dir / "client.log").find("view 3 of") != std::string::npos;
  }
  ASSERT_TRUE(midway) << io::read_file(dir / "client.log");
  EXPECT_EQ(daemon->stop(SIGTERM), 0) << io::read_file(dir / "handeyed.log");
  const auto client_status = client.wait_exit(std::chrono::seconds(10));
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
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
    fds.push_back(open_fds(daemon.pid()));
    rss.push_back(rss_kib(daemon.pid()));
    std::printf("%3d  %3d  %7ld  %12.4f  %14.3f  %9.2f\n", i, fds.back(), rss.back(), dw.norm(), dt.norm() * 1e3, sigma);
    std::fflush(stdout);
    EXPECT_LE(fds.back(), fds.front()) << "run " << i << ": descriptors grew";
  }
  const std::size_t w = std::min<std::size_t>(10, static_cast<std::size_t>(runs - 1) / 2);
  const long early = *std::min_element(rss.begin() + 1, rss.begin() + 1 + static_cast<long>(w));
  const long late = *std::min_element(rss.end() - static_cast<long>(w), rss.end());
  const double p = 1.0 - std::pow(1.0 - 0.0027, 6);
  const int allowed = static_cast<int>(std::ceil(runs * p + 3.5 * std::sqrt(runs * p)));
  std::printf("soak: %d runs, descriptors %d -> %d, resident memory after the first run %ld KiB, lowest of runs 2-%zu %ld KiB, "
              "lowest of the last %zu %ld KiB (%+ld KiB), %d of %d with an axis outside 3 sigma (allowed %d; worst %.2f sigma, "
              "mean squared largest %.2f, 3.03 if exact)\n",
              runs, fds.front(), fds.back(), rss.front(), w + 1, early, w, late, late - early, outside, runs, allowed, worst_sigma,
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

// A raw JSON-lines client on 127.0.0.1:PORT; every read is bounded (10 s).
class TcpClient {
 public:
  enum class Read { kLine, kClosed, kTimeout };
  explicit TcpClient(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    timeval tv{10, 0};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  }
  ~TcpClient() {
    if (fd_ >= 0) ::close(fd_);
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
  for (int i = 0; i < 400; ++i) {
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
  // The simulator's configuration sets no tcp key: the defaults apply.
  ASSERT_EQ(io::read_file(dir / "handeyed.toml").find("tcp_"), std::string::npos);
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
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
    io::write_file_atomic(dir / "handeyed.toml", generated + "tcp_port = " + std::to_string(port) + "\ntoken_file = \"token\"\n");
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
    for (int i = 0; i < 100; ++i) {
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
  ASSERT_TRUE(wait_for_file(dir / "commands.json", std::chrono::seconds(5)));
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
  const auto status = daemon.wait_exit(std::chrono::seconds(20));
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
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
  for (int i = 0; i < 100 && ::waitpid(child, &child_status, WNOHANG) != child; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (i == 99) {
      ::kill(child, SIGKILL);
      ::waitpid(child, &child_status, 0);
    }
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
  ASSERT_TRUE(wait_for_file(dir / "commands.json", std::chrono::seconds(5)));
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
                 "--daemon-config", (dir / "handeyed.toml").string(), "--lifetime", "120"},
                dir / ("sim_" + c.at + ".log"));
    ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / ("sim_" + c.at + ".log"));
    {
      Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / ("handeyed_" + c.at + ".log"),
                     {"LD_PRELOAD=" HANDEYE_KILL_SHIM_PATH, "HANDEYE_KILL_AT=" + c.at, "HANDEYE_KILL_FILE=" + result.string(),
                      "ASAN_OPTIONS=verify_asan_link_order=0"});
      ASSERT_TRUE(wait_for_daemon(dir)) << io::read_file(dir / ("handeyed_" + c.at + ".log"));
      const CmdRun cal = run(ctl(dir) + " calibrate");
      EXPECT_NE(cal.status, 0) << cal.out;  // the daemon died before it answered
      ASSERT_TRUE(daemon.wait_exit(std::chrono::seconds(10)).has_value()) << cal.out;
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
    ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / ("sim_after_" + c.at + ".log"));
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
               "--daemon-config", (dir / "handeyed.toml").string(), "--state-dir", state.string(), "--lifetime", "240"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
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
               "--packet-loss", "0.001", "--lifetime", "240"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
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
  ASSERT_TRUE(wait_for_file(dir / "handeyed.toml", std::chrono::seconds(20))) << io::read_file(dir / "sim.log");
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  const auto status = daemon.wait_exit(std::chrono::seconds(30));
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
