// The CAN driver against the simulated PiPER through the seam (socketpair SOCK_SEQPACKET carrying
// struct can_frame: the same read/write code as a SocketCAN socket), record and replay, and a
// vcan test that runs only where the kernel has CAN.
#include <gtest/gtest.h>

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>
#include <mutex>
#include <system_error>

#include "handeye/can/can_robot.hpp"
#include "handeye/sim/sim_can_robot.hpp"
#include "robot_test_util.hpp"

using namespace handeye;
using namespace handeye::test;
using robot::ErrorCode;
using robot::LinkState;

namespace {

struct CanCell {
  // Declared first, destroyed last: the robot's thread records into the log until it is stopped
  // (AddressSanitizer found the log destroyed before the robot).
  std::mutex log_mu;
  std::vector<can::CandumpRecord> log;
  sim::SimCanConfig sim_cfg;
  std::chrono::milliseconds stale_after{};
  std::unique_ptr<sim::SimCanRobot> sim;
  std::unique_ptr<can::CanRobot> robot;
};

/// stale_after: how long without a complete feedback cycle the pose is stale. Generous by default,
/// so that a simulator thread a loaded machine delays is not taken for a silent arm (see
/// robot_test_util.hpp); the tests about staleness set the driver's default order of magnitude.
std::unique_ptr<CanCell> make_can_cell(const std::function<void(sim::SimCanConfig&)>& tweak = {},
                                       std::chrono::milliseconds stale_after = 2000ms) {
  auto c = std::make_unique<CanCell>();
  c->sim_cfg.initial_base_T_flange = home_pose();
  if (tweak) tweak(c->sim_cfg);
  const auto [a, b] = can::make_seam();
  c->sim = std::make_unique<sim::SimCanRobot>(c->sim_cfg, b);
  can::CanRobotConfig cfg;
  cfg.preset = c->sim_cfg.preset;
  cfg.limits.workspace_min_m = {0.1, -0.5, 0.05};
  cfg.limits.workspace_max_m = {0.8, 0.5, 0.8};
  cfg.limits.max_speed_m_s = 0.2;
  cfg.stale_after = stale_after;
  c->stale_after = stale_after;
  cfg.start_grace = 2000ms;  // "target reached" is trusted without "moving" only after this
  cfg.lost_after = 1000ms;  // a move fails for silence only after this (the driver takes the larger of it and stale_after)
  CanCell* raw = c.get();
  cfg.recorder = [raw](const can::CandumpRecord& r) {
    std::lock_guard lk(raw->log_mu);
    raw->log.push_back(r);
  };
  c->robot = std::make_unique<can::CanRobot>(cfg, can::CanBus::adopt_fd(a, "seam0"));
  c->sim->start();
  c->robot->start();
  EXPECT_TRUE(eventually([&] { auto r = read_pose(*c->robot); return r.ok(); }));
  return c;
}

robot::MoveRequest req(const core::Pose& target, double speed = 0.1, std::chrono::milliseconds timeout = kEventually) {
  robot::MoveRequest r;
  r.base_T_flange = target;
  r.speed_m_s = speed;
  r.timeout = timeout;
  return r;
}

core::Pose shifted(const Eigen::Vector3d& d) {
  core::Pose p = home_pose();
  p.translation() += d;
  return p;
}

// 1 um per axis; 0.001 deg per Euler angle, whose errors add at most linearly.
const double kTransBound = std::sqrt(3.0) * 0.5e-6 + 1e-12;
const double kRotBoundRad = 3 * 0.5e-3 * M_PI / 180.0 + 1e-12;

}  // namespace

TEST(CanDriver, PoseMatchesTruthWithinQuantisation) {
  auto c = make_can_cell();
  auto r = read_pose(*c->robot);
  ASSERT_TRUE(r.ok()) << r.error.message;
  const core::Pose truth = c->sim->true_base_T_flange();
  EXPECT_LE(core::translation_error_m(r.sample->base_T_flange, truth), kTransBound);
  EXPECT_LE(core::rotation_error_deg(r.sample->base_T_flange, truth) * M_PI / 180.0, kRotBoundRad);
  EXPECT_TRUE(r.sample->heartbeat_available);
  EXPECT_GT(r.sample->heartbeat, 0u);  // complete cycles seen
  EXPECT_LE(r.sample->heartbeat_age_ms, static_cast<double>(c->stale_after.count()));  // fresh: the driver's bound
  EXPECT_EQ(c->robot->status().state, LinkState::kReady);
}

TEST(CanDriver, MoveCompletesAndTheArmWasToldExactlyThat) {
  auto c = make_can_cell();
  const core::Pose target = shifted({0.04, -0.02, 0.03});
  auto m = move(*c->robot, req(target, 0.1));
  ASSERT_TRUE(m.ok()) << m.error.message;
  EXPECT_LE(core::translation_error_m(c->sim->true_base_T_flange(), target), c->sim_cfg.in_position_m + kTransBound);
  const auto cmds = c->sim->commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_LE(core::translation_error_m(cmds[0].base_T_flange, target), kTransBound);
  EXPECT_LE(core::rotation_error_deg(cmds[0].base_T_flange, target) * M_PI / 180.0, kRotBoundRad);
  // Speed goes as a whole percentage of full speed (0.2 m/s), rounded down: 50 %.
  EXPECT_NEAR(cmds[0].speed_m_s, 0.1, 0.002);
}

// The first move runs at a tenth of its speed (30 s), so that the stop lands during it however late
// a loaded machine lets the test send it.
TEST(CanDriver, StopStopsAndTheNextMoveResumes) {
  auto c = make_can_cell();
  const core::Pose start = home_pose();
  c->sim->set_speed_factor(0.1);
  auto h = start_move(*c->robot, req(shifted({0.15, 0, 0}), 0.05));
  ASSERT_TRUE(eventually([&] { return (c->sim->true_base_T_flange().translation() - start.translation()).norm() > 0.001; }));
  auto s = stop(*c->robot);
  ASSERT_TRUE(s.ok());
  auto r = finish(h);
  EXPECT_EQ(r.error.code, ErrorCode::kAborted);
  ASSERT_TRUE(eventually([&] { return !c->sim->moving(); }));
  c->sim->set_speed_factor(1.0);
  auto next = move(*c->robot, req(shifted({0.0, 0.02, 0}), 0.1));
  EXPECT_TRUE(next.ok()) << next.error.message;
  const auto cmds = c->sim->commands();
  ASSERT_GE(cmds.size(), 4u);
  EXPECT_EQ(cmds[1].kind, sim::CommandRecord::Kind::kStop);
  EXPECT_EQ(cmds[2].raw_command, 0x02);  // resume before the next move
  EXPECT_EQ(cmds[3].kind, sim::CommandRecord::Kind::kMove);
}

TEST(CanDriver, ArmFaultDuringMoveCarriesTheReason) {
  auto c = make_can_cell();
  c->sim->fault_during_next_move(0x07, 0.3);
  auto m = move(*c->robot, req(shifted({0.05, 0, 0})));
  EXPECT_EQ(m.error.code, ErrorCode::kFault);
  EXPECT_NE(m.error.message.find("arm status 0x7: collision"), std::string::npos) << m.error.message;
  EXPECT_EQ(c->robot->status().state, LinkState::kFault);
  // A faulted arm is not commanded.
  auto again = move(*c->robot, req(shifted({0.01, 0, 0})));
  EXPECT_EQ(again.error.code, ErrorCode::kRefused);
  EXPECT_EQ(c->sim->commands().size(), 1u);
}

TEST(CanDriver, EmergencyStopOnTheArm) {
  auto c = make_can_cell();
  c->sim->fault_during_next_move(0x01, 0.3);
  auto m = move(*c->robot, req(shifted({0.0, 0.05, 0})));
  EXPECT_EQ(m.error.code, ErrorCode::kEmergencyStop);
  EXPECT_NE(m.error.message.find("emergency stop"), std::string::npos);
  EXPECT_EQ(c->robot->status().state, LinkState::kEmergencyStop);
}

TEST(CanDriver, MissingFramesMakeThePoseStaleAndAreNamed) {
  auto c = make_can_cell({}, 250ms);
  c->sim->drop_frames(0x2A3, 1000000);
  robot::PoseResult r;
  ASSERT_TRUE(eventually([&] { r = read_pose(*c->robot); return r.error.code == ErrorCode::kStale; }));
  EXPECT_NE(r.error.message.find("no 0x2A3 before it"), std::string::npos) << r.error.message;
  EXPECT_GT(c->robot->counters().discarded_cycles, 0u);
  c->sim->drop_frames(0x2A3, 0);
  EXPECT_TRUE(eventually([&] { auto p = read_pose(*c->robot); return p.ok(); }));
}

// The simulated arm sends one 0x2A4 8 ms after the rest of its cycle, outside the cycle's window.
// The driver dates frames by their receipt: a reader that a loaded machine delays reads the cycle
// in one burst and cannot see the delay. So a late frame is asked for again (at most one per
// 10 ms cycle) until the driver has seen one (bounded).
TEST(CanDriver, LateFrameDiscardsItsCycle) {
  auto c = make_can_cell();
  const auto before = c->robot->counters();
  ASSERT_TRUE(eventually([&] {
    if (c->robot->counters().discarded_cycles > before.discarded_cycles) return true;
    c->sim->delay_frame(0x2A4, 8000us);
    return false;
  }));
  EXPECT_NE(c->robot->counters().last_problem.find("late"), std::string::npos) << c->robot->counters().last_problem;
}

TEST(CanDriver, SilentArmIsReported) {
  auto c = make_can_cell({}, 250ms);
  c->sim->stop_feedback(true);
  ASSERT_TRUE(eventually([&] { return c->robot->status().state == LinkState::kDisconnected; }));
  EXPECT_NE(c->robot->status().reason.find("no feedback"), std::string::npos) << c->robot->status().reason;
  EXPECT_NE(c->robot->status().reason.find("for more than 250 ms"), std::string::npos) << c->robot->status().reason;
  auto r = read_pose(*c->robot);
  EXPECT_EQ(r.error.code, ErrorCode::kStale);
  c->sim->stop_feedback(false);
  EXPECT_TRUE(eventually([&] { return c->robot->status().state == LinkState::kReady; }));
}

// The move runs at a tenth of its speed (20 s): the error frame lands during it.
TEST(CanDriver, BusOffErrorFrameIsReported) {
  auto c = make_can_cell();
  c->sim->set_speed_factor(0.1);
  auto h = start_move(*c->robot, req(shifted({0.1, 0, 0}), 0.05));
  ASSERT_TRUE(eventually([&] { return c->sim->moving(); }));
  c->sim->send_error_frame(can::kErrBusOff);
  auto m = finish(h);
  EXPECT_EQ(m.error.code, ErrorCode::kNotConnected);
  EXPECT_NE(m.error.message.find("bus-off"), std::string::npos) << m.error.message;
  EXPECT_GE(c->robot->counters().error_frames, 1u);
  ASSERT_TRUE(stop(*c->robot).ok());
}

TEST(CanDriver, LimitsAndTimeout) {
  auto c = make_can_cell();
  auto far = move(*c->robot, req(shifted({0.0, 0.0, 0.5})));  // z 0.9 > 0.8
  EXPECT_EQ(far.error.code, ErrorCode::kOutOfLimits);
  auto fast = move(*c->robot, req(shifted({0.01, 0, 0}), 0.3));
  EXPECT_EQ(fast.error.code, ErrorCode::kOutOfLimits);
  EXPECT_TRUE(c->sim->commands().empty());
  c->sim->set_speed_factor(0.01);  // 50 s for the move: its 500 ms timeout ends it
  auto slow = move(*c->robot, req(shifted({0.05, 0, 0}), 0.1, 500ms));
  EXPECT_EQ(slow.error.code, ErrorCode::kTimeout);
  EXPECT_NE(slow.error.message.find("did not complete within 500 ms"), std::string::npos);
  ASSERT_TRUE(eventually([&] { return !c->sim->moving(); }));
  EXPECT_EQ(c->sim->commands().back().kind, sim::CommandRecord::Kind::kStop);
}

TEST(CanDriver, RecordedTrafficReplaysToTheSamePoses) {
  auto c = make_can_cell([](sim::SimCanConfig& s) { s.noise_translation_m = 20e-6; });
  // Enough traffic recorded for the checks below (a cycle is a few frames every 10 ms).
  ASSERT_TRUE(eventually([&] {
    std::lock_guard lk(c->log_mu);
    return c->log.size() > 100;
  }));
  auto last = read_pose(*c->robot);
  ASSERT_TRUE(last.ok());
  std::vector<std::string> lines;
  {
    std::lock_guard lk(c->log_mu);
    for (const auto& r : c->log) lines.push_back(format_candump_line(r));
  }
  ASSERT_GT(lines.size(), 20u);
  EXPECT_NE(lines.front().find(" seam0 "), std::string::npos) << lines.front();
  // Replay the log through a fresh assembler; the noisy poses come back frame for frame.
  can::FeedbackAssembler a(c->sim_cfg.preset);
  std::vector<core::Pose> replayed;
  const auto t0 = std::chrono::steady_clock::now();
  double first = -1;
  for (const auto& l : lines) {
    const auto r = can::parse_candump_line(l);
    if (first < 0) first = r.time_s;
    const auto t = t0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(r.time_s - first));
    if (auto p = a.add(r.frame, t, nullptr)) replayed.push_back(*p);
  }
  ASSERT_GT(replayed.size(), 5u);
  bool found = false;
  for (const auto& p : replayed) found = found || core::translation_error_m(p, last.sample->base_T_flange) < 1e-12;
  EXPECT_TRUE(found) << "the pose the driver read is not in the replayed log";
}

TEST(CanDriver, RealSocketCanOnVcan0) {
  std::unique_ptr<can::CanBus> bus;
  try {
    bus = can::CanBus::open_socketcan("vcan0");
  } catch (const std::system_error& e) {
    GTEST_SKIP() << "no usable vcan0 here (" << e.what()
                 << "); needs a kernel with CAN and 'ip link add dev vcan0 type vcan && ip link set up vcan0'";
  }
  // The simulator's end: a second raw socket on vcan0.
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  ASSERT_GE(fd, 0);
  struct ifreq ifr;
  std::memset(&ifr, 0, sizeof ifr);
  std::strncpy(ifr.ifr_name, "vcan0", IFNAMSIZ - 1);
  ASSERT_EQ(::ioctl(fd, SIOCGIFINDEX, &ifr), 0);
  struct sockaddr_can addr;
  std::memset(&addr, 0, sizeof addr);
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  ASSERT_EQ(::bind(fd, reinterpret_cast<struct sockaddr*>(&addr), sizeof addr), 0);
  sim::SimCanConfig sc;
  sc.initial_base_T_flange = home_pose();
  sim::SimCanRobot simr(sc, fd);
  can::CanRobotConfig cfg;
  cfg.limits.workspace_min_m = {0.1, -0.5, 0.05};
  cfg.limits.workspace_max_m = {0.8, 0.5, 0.8};
  can::CanRobot robot(cfg, std::move(bus));
  simr.start();
  robot.start();
  ASSERT_TRUE(eventually([&] { auto r = read_pose(robot); return r.ok(); }));
  auto m = move(robot, req(shifted({0.02, 0, 0})));
  EXPECT_TRUE(m.ok()) << m.error.message;
}

// Issue 12, class 7 over CAN: the cable is pulled during a move (no feedback, and what is sent
// meanwhile is lost). The move fails at once; once the arm is heard from again the first command it
// receives is the quick stop, and it does not reach the old target.
TEST(CanDriver, AfterTheLinkIsLostDuringAMoveTheFirstCommandTheArmGetsIsAStop) {
  auto c = make_can_cell({}, 250ms);  // lost after 1 s (the larger of lost_after and stale_after): shorter than the cut
  const core::Pose target = shifted({0.30, 0, 0});
  auto h = start_move(*c->robot, req(target, 0.05, 20000ms));  // 6 s of travel
  ASSERT_TRUE(eventually([&] { return c->sim->moving(); }, 1000ms));
  std::this_thread::sleep_for(200ms);
  c->sim->cut_link(1500ms);  // longer than lost_after
  auto failed = finish(h);
  EXPECT_EQ(failed.error.code, ErrorCode::kNotConnected) << failed.error.message;
  EXPECT_NE(failed.error.message.find("sent again first"), std::string::npos) << failed.error.message;
  // While the arm is unheard no move is sent.
  auto refused = move(*c->robot, req(shifted({0.01, 0, 0})));
  EXPECT_FALSE(refused.ok());
  ASSERT_TRUE(eventually([&] { auto r = read_pose(*c->robot); return r.ok(); }, 3000ms));
  ASSERT_TRUE(eventually([&] { return !c->sim->moving(); }, 1000ms)) << "the arm is still finishing the failed move";
  const auto cmds = c->sim->commands();
  ASSERT_EQ(cmds.size(), 2u);
  EXPECT_EQ(cmds[0].kind, sim::CommandRecord::Kind::kMove);
  EXPECT_EQ(cmds[1].kind, sim::CommandRecord::Kind::kStop);
  EXPECT_EQ(cmds[1].raw_command, 0x01);
  const double short_by = core::translation_error_m(c->sim->true_base_T_flange(), target);
  std::printf("stopped %.3f m short of the failed move's target\n", short_by);
  EXPECT_GT(short_by, 0.1);
  // The next move resumes first, then moves.
  auto m = move(*c->robot, req(shifted({0.01, 0, 0})));
  EXPECT_TRUE(m.ok()) << m.error.message;
  const auto after = c->sim->commands();
  ASSERT_EQ(after.size(), 4u);
  EXPECT_EQ(after[2].raw_command, 0x02);  // resume
  EXPECT_EQ(after[3].kind, sim::CommandRecord::Kind::kMove);
}

// Issue 12, class 9 over CAN: PiPER's speed step is 1 % of full speed; below it nothing is sent.
TEST(CanDriver, SpeedBelowOnePercentIsRefusedAndNothingIsSent) {
  auto c = make_can_cell();
  const robot::SpeedResolution res = c->robot->speed_resolution();
  EXPECT_NEAR(res.step_m_s, 0.002, 1e-12);
  EXPECT_NE(res.source.find("0x151"), std::string::npos) << res.source;
  auto m = move(*c->robot, req(shifted({0.01, 0, 0}), 0.001));
  EXPECT_EQ(m.error.code, ErrorCode::kOutOfLimits);
  EXPECT_NE(m.error.message.find("0.002 m/s"), std::string::npos) << m.error.message;
  EXPECT_TRUE(c->sim->commands().empty()) << "a move below 1 % reached the arm";
}
