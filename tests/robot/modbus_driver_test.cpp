// The Modbus/TCP driver against the in-process simulated robot over 127.0.0.1: pose reads within
// the protocol's quantisation, moves, stop, every injected fault with the controller's reason,
// limits, reconnect after a link drop. Every wait is bounded.
#include <gtest/gtest.h>

#include <cmath>
#include <mutex>
#include <regex>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "modbus_relay.hpp"
#include "robot_test_util.hpp"

using namespace handeye;
using namespace handeye::test;
using robot::ErrorCode;
using robot::LinkState;

namespace {

robot::MoveRequest request_to(const core::Pose& target, double speed = 0.2,
                              std::chrono::milliseconds timeout = kEventually) {
  robot::MoveRequest r;
  r.base_T_flange = target;
  r.speed_m_s = speed;
  r.timeout = timeout;
  return r;
}

core::Pose offset(const core::Pose& p, const Eigen::Vector3d& dt, const Eigen::Vector3d& drot = Eigen::Vector3d::Zero()) {
  return core::make_pose(core::rotation_vector_to_matrix(drot) * p.linear(), p.translation() + dt);
}

// Quantisation bounds: a rounded component is off by at most q/2, so a 3-vector by sqrt(3) q/2;
// the rotation angle error of a rotation vector is at most the norm of its component errors.
double quant_bound(double q) { return std::sqrt(3.0) * q / 2.0 + 1e-12; }

}  // namespace

TEST(ModbusDriver, GenericPoseMatchesTruthWithinQuantisation) {
  auto cell = make_cell("generic");
  const double qt = cell->drv_cfg.map.pose[0].quantum_si();  // 1 um
  const double qr = cell->drv_cfg.map.pose[3].quantum_si();  // 1 urad
  auto res = read_pose(*cell->robot);
  ASSERT_TRUE(res.ok()) << res.error.message;
  const core::Pose truth = cell->sim->true_base_T_flange();
  EXPECT_LE(core::translation_error_m(res.sample->base_T_flange, truth), quant_bound(qt));
  EXPECT_LE(core::rotation_error_deg(res.sample->base_T_flange, truth) * M_PI / 180.0, quant_bound(qr));
  EXPECT_TRUE(res.sample->heartbeat_available);
  EXPECT_LE(res.sample->heartbeat_age_ms, cell->drv_cfg.map.heartbeat_stale_ms);
  auto res2 = read_pose(*cell->robot);
  ASSERT_TRUE(res2.ok());
  EXPECT_EQ(res2.sample->sequence, res.sample->sequence + 1);
  EXPECT_GE(res2.sample->stamp, res.sample->stamp);
}

TEST(ModbusDriver, InjectedNoiseAndBiasAreWhatTheDriverSees) {
  const double sigma = 50e-6, bias = 200e-6;
  auto cell = make_cell("generic", [&](sim::SimRobotConfig& c) {
    c.noise_translation_m = sigma;
    c.bias_translation_m = {bias, 0, 0};
    c.seed = 20261212;
  });
  const Eigen::Vector3d truth = cell->sim->true_base_T_flange().translation();
  const int n = 400;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < n; ++i) {
    auto r = read_pose(*cell->robot);
    ASSERT_TRUE(r.ok());
    const double e = r.sample->base_T_flange.translation().x() - truth.x();
    sum += e;
    sum2 += e * e;
  }
  const double mean = sum / n;
  const double sd = std::sqrt(sum2 / n - mean * mean);
  // Mean: bias within 5 standard errors; sd: sigma (+ quantisation q^2/12, negligible at 1 um)
  // within +-20 % (the standard error of a sample sd over 400 draws is 3.5 %).
  EXPECT_NEAR(mean, bias, 5 * sigma / std::sqrt(n));
  EXPECT_GT(sd, 0.8 * sigma);
  EXPECT_LT(sd, 1.2 * sigma);
}

TEST(ModbusDriver, MoveCompletesAndTheRobotWasToldExactlyThat) {
  auto cell = make_cell("generic");
  const core::Pose target = offset(home_pose(), {0.05, -0.03, 0.02}, {0.0, 0.05, 0.02});
  const double speed = 0.2;
  auto res = move(*cell->robot, request_to(target, speed));
  ASSERT_TRUE(res.ok()) << res.error.message;
  const double dist = (target.translation() - home_pose().translation()).norm();
  EXPECT_GE(res.duration.count(), static_cast<long>(1000.0 * dist / speed) - 5);
  const core::Pose truth = cell->sim->true_base_T_flange();
  EXPECT_LE(core::translation_error_m(truth, target), cell->sim_cfg.in_position_m + quant_bound(1e-6));
  EXPECT_LE(core::rotation_error_deg(truth, target) * M_PI / 180.0, cell->sim_cfg.in_position_rad + quant_bound(1e-6));
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_EQ(cmds[0].kind, sim::CommandRecord::Kind::kMove);
  EXPECT_LE(core::translation_error_m(cmds[0].base_T_flange, target), quant_bound(1e-6));
  EXPECT_LE(core::rotation_error_deg(cmds[0].base_T_flange, target) * M_PI / 180.0, quant_bound(1e-6));
  EXPECT_NEAR(cmds[0].speed_m_s, speed, 1e-6);
  EXPECT_EQ(cell->robot->status().state, LinkState::kReady);
  // The pose the driver reads afterwards is the settled one.
  auto p = read_pose(*cell->robot);
  ASSERT_TRUE(p.ok());
  EXPECT_LE(core::translation_error_m(p.sample->base_T_flange, target), cell->sim_cfg.in_position_m + 2 * quant_bound(1e-6));
}

// Over the driver: a move of d at speed v is done no sooner than its trapezoidal profile
// (d / v + v / a) and the settling time, on the driver's clock and on the simulator's (a loaded
// machine only delays it). The speed and acceleration limits themselves are asserted on the motion
// model stepped on a clock the test drives (tests/sim/motion_test.cpp): sampling the pose of the
// live simulator measured the machine's scheduling as much as the motion (a delayed sample made
// 0.109 m/s of 0.1). How soon after the profile the driver reports the move done is a timing
// figure: bench/robot (BM_ModbusMoveDoneAfterProfile).
TEST(SimulatedMotion, HonoursSpeedAccelerationAndSettling) {
  auto cell = make_cell("generic");
  const double v = 0.1, a = cell->sim_cfg.max_accel_m_s2, d = 0.1;
  const core::Pose target = offset(home_pose(), {d, 0, 0});
  auto res = move(*cell->robot, request_to(target, v));
  ASSERT_TRUE(res.ok()) << res.error.message;
  const double t_profile_ms = 1000.0 * (d / v + v / a);
  const double settle_ms = static_cast<double>(cell->sim_cfg.settle.count());
  EXPECT_GE(static_cast<double>(res.duration.count()), t_profile_ms + settle_ms - 5.0);  // whole ms on the driver's clock
  const sim::MotionTotals totals = cell->sim->completed_motion();
  EXPECT_EQ(totals.moves, 1u);
  EXPECT_GE(totals.seconds * 1000.0, t_profile_ms + settle_ms);
  EXPECT_LE(core::translation_error_m(cell->sim->true_base_T_flange(), target), cell->sim_cfg.in_position_m + quant_bound(1e-6));
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_NEAR(cmds[0].speed_m_s, v, 1e-6);
}

TEST(ModbusDriver, CallbacksGoThroughTheDispatcher) {
  std::mutex mu;
  std::vector<std::function<void()>> posted;
  auto cell = make_cell("generic", {}, [&](modbus::ModbusRobotConfig& c) {
    c.dispatcher = [&](std::function<void()> f) {
      std::lock_guard lk(mu);
      posted.push_back(std::move(f));
    };
  });
  bool got = false;
  cell->robot->async_read_pose([&](const robot::PoseResult& r) { got = r.ok(); });
  ASSERT_TRUE(eventually([&] { std::lock_guard lk(mu); return !posted.empty(); }));
  EXPECT_FALSE(got);  // not run on the driver's thread
  std::vector<std::function<void()>> run;
  {
    std::lock_guard lk(mu);
    run.swap(posted);
  }
  for (auto& f : run) f();
  EXPECT_TRUE(got);
}

// The robot moves at a tenth of the commanded speed (0.15 m: 30 s), so that the stop lands during
// the move however late a loaded machine lets the test send it.
TEST(ModbusDriver, StopStopsAMoveInProgress) {
  auto cell = make_cell("generic");
  cell->sim->set_speed_factor(0.1);
  const core::Pose start = home_pose();
  const core::Pose target = offset(start, {0.15, 0, 0});
  auto h = start_move(*cell->robot, request_to(target, 0.05));
  ASSERT_TRUE(eventually([&] {
    return (cell->sim->true_base_T_flange().translation() - start.translation()).norm() > 0.001;
  }));
  auto s = stop(*cell->robot);
  EXPECT_TRUE(s.ok()) << s.message;
  auto res = finish(h);
  EXPECT_EQ(res.error.code, ErrorCode::kAborted) << res.error.message;
  EXPECT_FALSE(cell->sim->moving());
  const core::Pose stopped = cell->sim->true_base_T_flange();
  std::this_thread::sleep_for(100ms);
  EXPECT_LT(core::translation_error_m(cell->sim->true_base_T_flange(), stopped), 1e-3);
  EXPECT_GT(core::translation_error_m(stopped, target), 0.05);
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 2u);
  EXPECT_EQ(cmds[1].kind, sim::CommandRecord::Kind::kStop);
}

TEST(ModbusDriver, FaultDuringMoveCarriesTheControllersReason) {
  auto cell = make_cell("generic");
  cell->sim->fault_during_next_move(2, 0.3);
  auto res = move(*cell->robot, request_to(offset(home_pose(), {0.06, 0, 0})));
  EXPECT_EQ(res.error.code, ErrorCode::kFault);
  EXPECT_EQ(res.error.reason_code, 2);
  EXPECT_NE(res.error.message.find("joint limit"), std::string::npos) << res.error.message;
  const auto st = cell->robot->status();
  EXPECT_EQ(st.state, LinkState::kFault);
  EXPECT_NE(st.reason.find("joint limit"), std::string::npos) << st.reason;
  cell->sim->clear_fault();
  EXPECT_TRUE(eventually([&] { return cell->robot->status().state == LinkState::kReady; }));
}

TEST(ModbusDriver, EmergencyStopDuringMoveCarriesTheReason) {
  auto cell = make_cell("generic");
  cell->sim->estop_during_next_move(4, 0.3);
  auto res = move(*cell->robot, request_to(offset(home_pose(), {0.0, 0.06, 0})));
  EXPECT_EQ(res.error.code, ErrorCode::kEmergencyStop);
  EXPECT_NE(res.error.message.find("emergency stop pressed"), std::string::npos) << res.error.message;
  EXPECT_EQ(cell->robot->status().state, LinkState::kEmergencyStop);
  EXPECT_FALSE(cell->sim->moving());
}

TEST(ModbusDriver, RefusedMoveCarriesTheReason) {
  auto cell = make_cell("generic");
  cell->sim->refuse_next_move(7);
  auto res = move(*cell->robot, request_to(offset(home_pose(), {0.02, 0, 0})));
  EXPECT_EQ(res.error.code, ErrorCode::kRefused);
  EXPECT_NE(res.error.message.find("not in remote mode"), std::string::npos) << res.error.message;
  EXPECT_FALSE(cell->sim->moving());
}

// The preset's bound (500 ms) here, not make_cell's generous one. The driver judges staleness by
// the time since it last saw the heartbeat change, so the stale error it gives must say that the
// heartbeat was unchanged for longer than the bound; when a loaded machine lets it notice is a
// timing figure (bench/robot: BM_ModbusStaleHeartbeatDetected).
TEST(ModbusDriver, FrozenHeartbeatMakesReadsStale) {
  auto cell = make_cell("generic", {}, [](modbus::ModbusRobotConfig& c) { c.map.heartbeat_stale_ms = 500; });
  ASSERT_TRUE(read_pose(*cell->robot).ok());
  cell->sim->freeze_heartbeat(true);
  robot::PoseResult last;
  ASSERT_TRUE(eventually([&] {
    last = read_pose(*cell->robot);
    return last.error.code == ErrorCode::kStale;
  }));
  EXPECT_NE(last.error.message.find("heartbeat (input register 0"), std::string::npos) << last.error.message;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(last.error.message, m, std::regex(R"(unchanged at [0-9.]+ for ([0-9.]+) ms \(bound 500 ms\))")))
      << last.error.message;
  EXPECT_GT(std::stod(m[1].str()), 500.0) << last.error.message;
  // A move is not sent on stale data.
  auto mv = move(*cell->robot, request_to(offset(home_pose(), {0.02, 0, 0})));
  EXPECT_EQ(mv.error.code, ErrorCode::kStale);
  EXPECT_TRUE(cell->sim->commands().empty());
  cell->sim->freeze_heartbeat(false);
  EXPECT_TRUE(eventually([&] { auto r = read_pose(*cell->robot); return r.ok(); }));
}

// At a hundredth of its speed the move would take 50 s; its 800 ms timeout ends it: not before
// the timeout, and well before the move could have completed (within ten times the timeout, a
// margin that only a driver ignoring its timeout exceeds).
TEST(ModbusDriver, SlowMoveTimesOutAndIsStopped) {
  auto cell = make_cell("generic");
  cell->sim->set_speed_factor(0.01);
  const auto timeout = 800ms;
  auto res = move(*cell->robot, request_to(offset(home_pose(), {0.05, 0, 0}), 0.1, timeout));
  EXPECT_EQ(res.error.code, ErrorCode::kTimeout);
  EXPECT_NE(res.error.message.find("did not complete within 800 ms"), std::string::npos) << res.error.message;
  EXPECT_GE(res.duration, timeout);
  EXPECT_LT(res.duration, 10 * timeout);
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 2u);
  EXPECT_EQ(cmds.back().kind, sim::CommandRecord::Kind::kStop);
  EXPECT_FALSE(cell->sim->moving());
}

TEST(ModbusDriver, TargetsOutsideTheLimitsAreNeverSent) {
  auto cell = make_cell("generic");
  auto far = move(*cell->robot, request_to(offset(home_pose(), {0.5, 0, 0})));  // x = 0.95 > 0.8
  EXPECT_EQ(far.error.code, ErrorCode::kOutOfLimits);
  EXPECT_NE(far.error.message.find("target x = 0.95 m outside the workspace box"), std::string::npos) << far.error.message;
  auto fast = move(*cell->robot, request_to(offset(home_pose(), {0.01, 0, 0}), 0.6));
  EXPECT_EQ(fast.error.code, ErrorCode::kOutOfLimits);
  // The driver serves requests in order: once a later read is answered, anything the refused
  // moves had sent would have reached the simulator.
  ASSERT_TRUE(read_pose(*cell->robot).ok());
  EXPECT_TRUE(cell->sim->commands().empty());
}

// The first move takes 200 s (a hundredth of its speed): still in progress when the second comes.
TEST(ModbusDriver, SecondMoveWhileMovingIsBusy) {
  auto cell = make_cell("generic");
  cell->sim->set_speed_factor(0.01);
  auto h = start_move(*cell->robot, request_to(offset(home_pose(), {0.1, 0, 0}), 0.05));
  ASSERT_TRUE(eventually([&] { return cell->sim->moving(); }));
  auto second = move(*cell->robot, request_to(offset(home_pose(), {0.0, 0.1, 0})));
  EXPECT_EQ(second.error.code, ErrorCode::kBusy);
  ASSERT_TRUE(stop(*cell->robot).ok());
  auto first = finish(h);
  EXPECT_EQ(first.error.code, ErrorCode::kAborted);
}

// The link stays down until the test ends the drop (drop_link(0)), so that the failed reads are
// seen however late a loaded machine lets the test look.
TEST(ModbusDriver, ReconnectsAfterALinkDrop) {
  auto cell = make_cell("generic", {}, [](modbus::ModbusRobotConfig& c) {
    c.backoff_initial = 50ms;
    c.backoff_max = 400ms;
  });
  ASSERT_TRUE(read_pose(*cell->robot).ok());
  cell->sim->drop_link(std::chrono::hours(1));
  robot::PoseResult r;
  ASSERT_TRUE(eventually([&] { r = read_pose(*cell->robot); return !r.ok(); }));
  EXPECT_TRUE(r.error.code == ErrorCode::kNotConnected || r.error.code == ErrorCode::kTimeout) << r.error.message;
  EXPECT_FALSE(r.error.message.empty());
  cell->sim->drop_link(0ms);
  ASSERT_TRUE(eventually([&] { r = read_pose(*cell->robot); return r.ok(); })) << cell->robot->status().reason;
  EXPECT_GE(cell->robot->status().reconnects, 1u);
  auto m = move(*cell->robot, request_to(offset(home_pose(), {0.02, 0, 0})));
  EXPECT_TRUE(m.ok()) << m.error.message;
}

// While the link is down every connection is accepted and closed at once, so each attempt fails
// and the next waits its backoff: 50, 100, 200, 400 ms. The fourth attempt therefore comes at
// least 50 + 100 + 200 + 400 = 750 ms after the drop (a fixed 50 ms retry: 200 ms). That is a
// lower bound, which a loaded machine can only lengthen; a backoff that fails to grow shows on
// an idle one.
TEST(ModbusDriver, ReconnectBacksOffExponentially) {
  auto cell = make_cell("generic", {}, [](modbus::ModbusRobotConfig& c) {
    c.backoff_initial = 50ms;
    c.backoff_max = 400ms;
  });
  ASSERT_TRUE(read_pose(*cell->robot).ok());
  const auto before = cell->sim->connections_accepted();
  const auto dropped_at = std::chrono::steady_clock::now();
  cell->sim->drop_link(std::chrono::hours(1));
  // Keep the driver busy so it notices the drop at once.
  ASSERT_TRUE(eventually([&] {
    read_pose(*cell->robot, 500ms);
    return cell->sim->connections_accepted() - before >= 4;
  }));
  const auto fourth_after = std::chrono::steady_clock::now() - dropped_at;
  std::printf("fourth reconnection attempt seen %.0f ms after the drop\n", std::chrono::duration<double, std::milli>(fourth_after).count());
  EXPECT_GE(fourth_after, 750ms);
  cell->sim->drop_link(0ms);
  ASSERT_TRUE(eventually([&] { auto r = read_pose(*cell->robot); return r.ok(); }));
  EXPECT_EQ(cell->robot->status().reconnects, 1u);
}

// A reply that comes after its request has timed out (a slow controller) arrives while the driver
// waits for the answer to its next request (the relay delivers it just then, however loaded the
// machine). libmodbus reads it as that answer and fails "Invalid data" (its transaction id is not
// the request's); as the second failure in a row that dropped the link. The driver now discards it
// with the answer it displaced and sends the request again: the link stays up (one connection, no
// reconnect), at most the held request fails (with a timeout), and the reads and the move after
// it get the unit's own registers. Once with the driver idle (the held reply is a pose read's or
// a status poll's), once during a move (a poll's).
TEST(ModbusDriver, ALateReplyIsNotTakenForTheNextRequestsAndTheLinkStaysUp) {
  std::unique_ptr<HoldingRelay> relay;
  auto cell = make_cell("generic", {}, [&](modbus::ModbusRobotConfig& c) {
    relay = std::make_unique<HoldingRelay>(c.port);  // c.port: the simulator's
    c.port = relay->port();
    c.response_timeout = 1s;  // what a held reply costs, twice: its timeout and the quiet drain after it
    c.max_consecutive_timeouts = 2;
  });
  const double qt = cell->drv_cfg.map.pose[0].quantum_si();
  ASSERT_TRUE(read_pose(*cell->robot).ok());

  relay->hold_next_reply();
  const auto first = read_pose(*cell->robot);
  if (!first.ok()) {
    EXPECT_EQ(first.error.code, ErrorCode::kTimeout) << first.error.message;
  }
  ASSERT_TRUE(eventually([&] { return relay->released_late() == 1; }));
  for (int i = 0; i < 3; ++i) {
    const auto r = read_pose(*cell->robot);
    ASSERT_TRUE(r.ok()) << r.error.message;
    EXPECT_LE(core::translation_error_m(r.sample->base_T_flange, cell->sim->true_base_T_flange()), quant_bound(qt));
  }

  // Held once the command is at the unit: a poll of the move's status (a held command would fail
  // the move with its timeout, as it should).
  const core::Pose target = offset(home_pose(), {0.03, 0.02, -0.01});
  auto h = start_move(*cell->robot, request_to(target, 0.05));
  ASSERT_TRUE(eventually([&] { return cell->sim->commands().size() == 1; }));
  relay->hold_next_reply();
  const auto m = finish(h);
  ASSERT_TRUE(m.ok()) << m.error.message;
  ASSERT_TRUE(eventually([&] { return relay->released_late() == 2; }));
  const auto after = read_pose(*cell->robot);
  ASSERT_TRUE(after.ok()) << after.error.message;
  EXPECT_LE(core::translation_error_m(after.sample->base_T_flange, target), cell->sim_cfg.in_position_m + 2 * quant_bound(qt));
  EXPECT_LE(core::translation_error_m(after.sample->base_T_flange, cell->sim->true_base_T_flange()), quant_bound(qt));

  EXPECT_EQ(relay->connections(), 1);
  EXPECT_EQ(cell->robot->status().reconnects, 0u);
  EXPECT_EQ(cell->sim->connections_accepted(), 1u);
}

TEST(ModbusDriver, NothingListeningFailsFastWithTheReason) {
  // Find a free port, then close it: nothing listens there.
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  socklen_t len = sizeof a;
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  close(fd);
  // The next connection attempt an hour away: a read that waited for the link instead of failing
  // at once would not be answered within the (generous) bound of the wait.
  modbus::ModbusRobotConfig cfg;
  cfg.map = modbus::load_register_map(preset_path("generic"));
  cfg.port = ntohs(a.sin_port);
  cfg.backoff_initial = std::chrono::hours(1);
  cfg.backoff_max = std::chrono::hours(1);
  modbus::ModbusRobot robot(cfg);
  robot.start();
  ASSERT_TRUE(eventually([&] { return !robot.status().reason.empty(); }));
  auto r = read_pose(robot);
  EXPECT_EQ(r.error.code, ErrorCode::kNotConnected);
  EXPECT_NE(r.error.message.find("Connection refused"), std::string::npos) << r.error.message;
  robot.shutdown();
  auto after = read_pose(robot);
  EXPECT_EQ(after.error.code, ErrorCode::kShutdown);
}

TEST(ModbusDriver, UrPresetWithTcpOffset) {
  const core::Pose flange_T_tcp = core::pose_from_translation_rotvec({0.01, -0.02, 0.12}, {0, 0, 0.3});
  auto cell = make_cell("ur", [&](sim::SimRobotConfig& c) { c.flange_T_tcp = flange_T_tcp; });
  const double qt = 1e-4, qr = 1e-3;  // 0.1 mm, 1 mrad
  const double rot_bound = quant_bound(qr);
  const double trans_bound = quant_bound(qt) + rot_bound * flange_T_tcp.translation().norm();
  auto p = read_pose(*cell->robot);
  ASSERT_TRUE(p.ok()) << p.error.message;
  const core::Pose truth = cell->sim->true_base_T_flange();
  EXPECT_LE(core::translation_error_m(p.sample->base_T_flange, truth), trans_bound);
  EXPECT_LE(core::rotation_error_deg(p.sample->base_T_flange, truth) * M_PI / 180.0, rot_bound);
  const core::Pose target = offset(home_pose(), {-0.04, 0.03, 0.05}, {0.05, 0, 0});
  auto m = move(*cell->robot, request_to(target, 0.25));
  ASSERT_TRUE(m.ok()) << m.error.message;
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_LE(core::translation_error_m(cmds[0].base_T_flange, target), trans_bound);
  EXPECT_LE(core::rotation_error_deg(cmds[0].base_T_flange, target) * M_PI / 180.0, rot_bound);
  EXPECT_NEAR(cmds[0].speed_m_s, 0.25, 1e-3);  // uint16 mm/s
}

TEST(ModbusDriver, KinovaPresetMovesAndReportsFaultFlags) {
  auto cell = make_cell("kinova_gen3", [](sim::SimRobotConfig& c) {
    c.flange_T_tcp = core::pose_from_translation_rotvec({0, 0, 0.13}, {0, 0, 0});
  });
  auto p = read_pose(*cell->robot);
  ASSERT_TRUE(p.ok()) << p.error.message;
  EXPECT_FALSE(p.sample->heartbeat_available);
  // float32: about 1e-7 relative, i.e. well under a micrometre / microradian here.
  EXPECT_LE(core::translation_error_m(p.sample->base_T_flange, cell->sim->true_base_T_flange()), 2e-6);
  auto m = move(*cell->robot, request_to(offset(home_pose(), {0.03, 0.0, -0.02})));
  ASSERT_TRUE(m.ok()) << m.error.message;
  cell->sim->estop_during_next_move(0, 0.3);
  auto e = move(*cell->robot, request_to(home_pose()));
  EXPECT_EQ(e.error.code, ErrorCode::kEmergencyStop);
  EXPECT_NE(e.error.message.find("emergency stop activated"), std::string::npos) << e.error.message;
}

// Issue 12, class 7: after the link drops during a move, the first command on the new connection
// is a stop, before any other command, and the arm does not finish the move the caller was told
// had failed. Asserted on what the simulated controller recorded.
TEST(ModbusDriver, AfterALinkDropDuringAMoveTheFirstCommandOnReconnectIsAStop) {
  auto cell = make_cell("generic", {}, [](modbus::ModbusRobotConfig& c) {
    c.backoff_initial = 50ms;
    c.backoff_max = 200ms;
  });
  const core::Pose target = offset(home_pose(), {0.30, 0, 0});
  auto h = start_move(*cell->robot, request_to(target, 0.05, 20000ms));  // 6 s of travel
  ASSERT_TRUE(eventually([&] { return cell->sim->moving(); }, 2000ms));
  std::this_thread::sleep_for(200ms);
  cell->sim->drop_link(400ms);
  auto failed = finish(h);
  EXPECT_EQ(failed.error.code, ErrorCode::kNotConnected) << failed.error.message;
  EXPECT_NE(failed.error.message.find("stop is sent first"), std::string::npos) << failed.error.message;
  // The link comes back; the stop reaches the controller before anything else.
  ASSERT_TRUE(eventually([&] { auto r = read_pose(*cell->robot, 500ms); return r.ok(); }, 5000ms))
      << cell->robot->status().reason;
  ASSERT_TRUE(eventually([&] { return !cell->sim->moving(); }, 2000ms)) << "the arm is still finishing the failed move";
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 2u);
  EXPECT_EQ(cmds[0].kind, sim::CommandRecord::Kind::kMove);
  EXPECT_EQ(cmds[1].kind, sim::CommandRecord::Kind::kStop);
  // The arm stopped short of the old target, and stays there.
  const double short_by = core::translation_error_m(cell->sim->true_base_T_flange(), target);
  std::printf("stopped %.3f m short of the failed move's target\n", short_by);
  EXPECT_GT(short_by, 0.1);
  std::this_thread::sleep_for(500ms);
  EXPECT_FALSE(cell->sim->moving());
  EXPECT_NEAR(core::translation_error_m(cell->sim->true_base_T_flange(), target), short_by, 1e-4);
  // A new move goes out after the stop, and completes.
  auto m = move(*cell->robot, request_to(offset(home_pose(), {0.02, 0, 0})));
  EXPECT_TRUE(m.ok()) << m.error.message;
  const auto after = cell->sim->commands();
  ASSERT_EQ(after.size(), 3u);
  EXPECT_EQ(after[2].kind, sim::CommandRecord::Kind::kMove);
}

// A stop asked for while the link is down is owed too: it is the first command once the link is back.
TEST(ModbusDriver, AStopAskedForWhileTheLinkIsDownIsSentOnReconnect) {
  auto cell = make_cell("generic", {}, [](modbus::ModbusRobotConfig& c) {
    c.backoff_initial = 100ms;
    c.backoff_max = 200ms;
  });
  cell->sim->drop_link(600ms);
  ASSERT_TRUE(eventually([&] { return cell->robot->status().state == LinkState::kDisconnected; }, 2000ms));
  auto e = stop(*cell->robot);
  EXPECT_EQ(e.code, ErrorCode::kNotConnected);
  EXPECT_NE(e.message.find("sent first when the link is back"), std::string::npos) << e.message;
  ASSERT_TRUE(eventually([&] { return !cell->sim->commands().empty(); }, 5000ms)) << cell->robot->status().reason;
  EXPECT_EQ(cell->sim->commands().front().kind, sim::CommandRecord::Kind::kStop);
}

// Issue 12, class 9: a speed below the speed register's resolution is refused with the resolution
// in the message and never reaches the controller (it went out rounded up to one count, faster
// than asked, and a controller taking 0 reports moving until the timeout).
TEST(ModbusDriver, SpeedBelowTheRegisterResolutionIsRefusedAndNothingIsSent) {
  auto cell = make_cell("ur");  // target.speed: uint16 mm/s
  const robot::SpeedResolution res = cell->robot->speed_resolution();
  EXPECT_NEAR(res.step_m_s, 0.001, 1e-12);
  EXPECT_NE(res.source.find("target.speed"), std::string::npos) << res.source;
  const core::Pose target = offset(home_pose(), {0.002, 0, 0});
  auto m = move(*cell->robot, request_to(target, 0.0005));
  EXPECT_EQ(m.error.code, ErrorCode::kOutOfLimits);
  EXPECT_NE(m.error.message.find("0.001 m/s"), std::string::npos) << m.error.message;
  EXPECT_NE(m.error.message.find("holding register 136"), std::string::npos) << m.error.message;
  EXPECT_TRUE(cell->sim->commands().empty()) << "a move below the resolution reached the controller";
  // 1.5 counts goes out as one count: rounded down, never above the request, never 0.
  auto slow = move(*cell->robot, request_to(target, 0.0015, 10000ms));
  ASSERT_TRUE(slow.ok()) << slow.error.message;
  const auto cmds = cell->sim->commands();
  ASSERT_EQ(cmds.size(), 1u);
  EXPECT_NEAR(cmds[0].speed_m_s, 0.001, 1e-9);
  // The other presets: generic's 0.001 mm/s register, Kinova's float32 (continuous).
  EXPECT_NEAR(modbus::speed_resolution(modbus::load_register_map(preset_path("generic"))).step_m_s, 1e-6, 1e-15);
  EXPECT_EQ(modbus::speed_resolution(modbus::load_register_map(preset_path("kinova_gen3"))).step_m_s, 0.0);
}
