// A third-party Modbus master (Debian's mbpoll) against the simulated robot: it reads the
// documented pose registers of the generic preset and writes a target through the documented
// handshake. Also runs the standalone handeye-sim-robot program and stops it with SIGTERM.
#include <gtest/gtest.h>

#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <map>
#include <regex>
#include <sstream>

#include "robot_test_util.hpp"

using namespace handeye;
using namespace handeye::test;

namespace {

bool have_mbpoll() { return std::system("command -v mbpoll >/dev/null 2>&1") == 0; }

// Runs a command (bounded by `timeout`), returns its stdout.
std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = popen(("timeout 10 " + cmd + " 2>&1").c_str(), "r");
  if (p == nullptr) return out;
  std::array<char, 512> buf{};
  while (fgets(buf.data(), buf.size(), p) != nullptr) out += buf.data();
  pclose(p);
  return out;
}

// "[10]: \t400000" lines of mbpoll's output.
std::map<int, long long> parse_mbpoll(const std::string& out) {
  std::map<int, long long> v;
  static const std::regex line(R"(\[(\d+)\]:\s+(-?\d+))");
  for (auto it = std::sregex_iterator(out.begin(), out.end(), line); it != std::sregex_iterator(); ++it) {
    v[std::stoi((*it)[1])] = std::stoll((*it)[2]);
  }
  return v;
}

std::string mbpoll(int port, const std::string& args) {
  return run("mbpoll -m tcp -p " + std::to_string(port) + " -a 1 -0 -1 " + args);
}

}  // namespace

TEST(Mbpoll, ReadsTheDocumentedPoseRegisters) {
  if (!have_mbpoll()) GTEST_SKIP() << "mbpoll is not installed (Debian package 'mbpoll'); skipping";
  sim::SimRobotConfig cfg;
  cfg.map = modbus::load_register_map(preset_path("generic"));
  cfg.initial_base_T_flange = core::pose_from_translation_rotvec({0.4123, -0.05, 0.3}, {3.0, 0.1, -0.2});
  sim::SimRobot sim(cfg);
  const int port = sim.start();
  // Input registers 10-21: x, y, z (int32 big-endian, um), r1..r3 (int32, urad).
  const std::string out = mbpoll(port, "-t 3:int -B -r 10 -c 6 127.0.0.1");
  const auto v = parse_mbpoll(out);
  ASSERT_EQ(v.size(), 6u) << out;
  EXPECT_EQ(v.at(10), 412300) << out;
  EXPECT_EQ(v.at(12), -50000) << out;
  EXPECT_EQ(v.at(14), 300000) << out;
  EXPECT_EQ(v.at(16), 3000000) << out;
  EXPECT_EQ(v.at(18), 100000) << out;
  EXPECT_EQ(v.at(20), -200000) << out;
  // Input registers 0-3: heartbeat, status (0 idle), reason, ack.
  const auto h = parse_mbpoll(mbpoll(port, "-t 3 -r 0 -c 4 127.0.0.1"));
  ASSERT_EQ(h.size(), 4u);
  EXPECT_EQ(h.at(1), 0);
  EXPECT_EQ(h.at(3), 0);
}

TEST(Mbpoll, WritesATargetThroughTheHandshake) {
  if (!have_mbpoll()) GTEST_SKIP() << "mbpoll is not installed (Debian package 'mbpoll'); skipping";
  sim::SimRobotConfig cfg;
  cfg.map = modbus::load_register_map(preset_path("generic"));
  cfg.initial_base_T_flange = core::pose_from_translation_rotvec({0.4, 0.0, 0.3}, {3.0, 0.0, 0.0});
  sim::SimRobot sim(cfg);
  const int port = sim.start();
  // Target x..r3 in holding 10-21, speed (uint32, um/s) in 2-3, command 1 = move in 1, then the
  // request counter in 0.
  const std::string w1 = mbpoll(port, "-t 4:int -B -r 10 127.0.0.1 420000 10000 310000 3000000 0 0");
  EXPECT_NE(w1.find("Written 6 references"), std::string::npos) << w1;
  EXPECT_NE(mbpoll(port, "-t 4:int -B -r 2 127.0.0.1 100000").find("Written 1"), std::string::npos);
  EXPECT_NE(mbpoll(port, "-t 4 -r 1 127.0.0.1 1").find("Written 1"), std::string::npos);
  EXPECT_NE(mbpoll(port, "-t 4 -r 0 127.0.0.1 1").find("Written 1"), std::string::npos);
  const auto cmds = sim.commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_EQ(cmds[0].kind, sim::CommandRecord::Kind::kMove);
  EXPECT_NEAR(cmds[0].base_T_flange.translation().x(), 0.42, 1e-9);
  EXPECT_NEAR(cmds[0].base_T_flange.translation().y(), 0.01, 1e-9);
  EXPECT_NEAR(cmds[0].speed_m_s, 0.1, 1e-9);
  // The simulator acknowledges request 1 and the move completes (bounded).
  ASSERT_TRUE(eventually([&] {
    const auto s = parse_mbpoll(mbpoll(port, "-t 3 -r 1 -c 3 127.0.0.1"));
    return s.count(1) && s.at(1) == 2 && s.at(3) == 1;  // status done, ack 1
  }, 5000ms));
  EXPECT_LT((sim.true_base_T_flange().translation() - Eigen::Vector3d(0.42, 0.01, 0.31)).norm(), 1e-3);
}

TEST(Mbpoll, UrPresetServesTwosComplementPoseReadOnly) {
  if (!have_mbpoll()) GTEST_SKIP() << "mbpoll is not installed (Debian package 'mbpoll'); skipping";
  sim::SimRobotConfig cfg;
  cfg.map = modbus::load_register_map(preset_path("ur"));
  // TCP = flange here; y = -0.05 m = -500 x 0.1 mm = 0xFE0C on the wire.
  cfg.initial_base_T_flange = core::pose_from_translation_rotvec({0.4123, -0.05, 0.3}, {3.0, 0.1, -0.2});
  sim::SimRobot sim(cfg);
  const int port = sim.start();
  const std::string out = mbpoll(port, "-t 4:hex -r 400 -c 6 127.0.0.1");
  EXPECT_NE(out.find("[400]: \t0x101B"), std::string::npos) << out;  // 4123
  EXPECT_NE(out.find("[401]: \t0xFE0C"), std::string::npos) << out;  // -500
  EXPECT_NE(out.find("[405]: \t0xFF38"), std::string::npos) << out;  // -200 mrad
  // The pose registers are read-only; the general-purpose request register is writable.
  const std::string w = mbpoll(port, "-t 4 -r 400 127.0.0.1 1");
  EXPECT_NE(w.find("Illegal data address"), std::string::npos) << w;
  EXPECT_NE(mbpoll(port, "-t 4 -r 130 127.0.0.1 4000").find("Written 1"), std::string::npos);
}

TEST(SimRobotProgram, PrintsItsPortServesAndStopsOnSigterm) {
  if (!have_mbpoll()) GTEST_SKIP() << "mbpoll is not installed (Debian package 'mbpoll'); skipping";
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    close(fds[0]);
    const std::string dir = std::string(HANDEYE_SOURCE_DIR) + "/config/presets";
    execl(HANDEYE_SIM_ROBOT_EXE, HANDEYE_SIM_ROBOT_EXE, "--preset", "generic", "--presets-dir", dir.c_str(),
          "--port", "0", "--lifetime-s", "20", static_cast<char*>(nullptr));
    _exit(127);
  }
  close(fds[1]);
  std::string line;
  pollfd pfd{fds[0], POLLIN, 0};
  const auto end = std::chrono::steady_clock::now() + 30s;  // the line ends the wait
  while (line.find('\n') == std::string::npos && std::chrono::steady_clock::now() < end) {
    if (poll(&pfd, 1, 100) > 0) {
      char c[256];
      const ssize_t n = read(fds[0], c, sizeof c);
      if (n <= 0) break;
      line.append(c, static_cast<std::size_t>(n));
    }
  }
  std::smatch m;
  const bool found = std::regex_search(line, m, std::regex(R"(listening on 127\.0\.0\.1:(\d+))"));
  EXPECT_TRUE(found) << line;
  if (found) {
    const int port = std::stoi(m[1]);
    const auto v = parse_mbpoll(mbpoll(port, "-t 3:int -B -r 10 -c 3 127.0.0.1"));
    EXPECT_EQ(v.size(), 3u);
    EXPECT_EQ(v.count(10) ? v.at(10) : 0, 400000);  // default start pose x = 0.4 m
  }
  kill(pid, SIGTERM);
  int status = 0;
  bool exited = false;
  const auto stop_by = std::chrono::steady_clock::now() + 30s;  // generous: its exit ends the wait
  while (!exited && std::chrono::steady_clock::now() < stop_by) {
    exited = waitpid(pid, &status, WNOHANG) == pid;
    if (!exited) std::this_thread::sleep_for(10ms);
  }
  if (!exited) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  close(fds[0]);
  EXPECT_TRUE(exited) << "handeye-sim-robot did not stop within 30 s of SIGTERM";
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
}
