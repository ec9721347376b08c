// robot::BlockingRobot and its timeout rule: against the simulated robot over Modbus/TCP on
// 127.0.0.1 (which records every move and stop it receives), and against a link that records what
// it was sent and never answers (what only a dead link does).
//
// Verdicts do not depend on machine load: a wait that must time out waits on something that never
// comes, and an abort is raised only once the simulator reports the move under way, with a rule
// that would not end the move for minutes.
#include "handeye/robot/blocking.hpp"

#include <gtest/gtest.h>

#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "robot_test_util.hpp"

using namespace handeye;
using namespace std::chrono_literals;
using handeye::robot::ErrorCode;

namespace {

core::Pose offset(const core::Pose& p, const Eigen::Vector3d& d) {
  core::Pose q = p;
  q.translation() += d;
  return q;
}

std::vector<sim::CommandRecord::Kind> kinds(const sim::SimRobot& sim) {
  std::vector<sim::CommandRecord::Kind> k;
  for (const auto& c : sim.commands()) k.push_back(c.kind);
  return k;
}

using K = sim::CommandRecord::Kind;

/// Records what it was sent ("read", "move", "stop") and answers nothing: its callbacks are kept
/// and run by release() (after the waits gave up: a late answer must be harmless).
class SilentRobot final : public robot::Robot {
 public:
  void start() override {}
  void shutdown() override {}
  [[nodiscard]] robot::LinkStatus status() const override { return {robot::LinkState::kReady, "", 0, 0}; }
  void async_read_pose(robot::PoseCallback done) override {
    std::lock_guard<std::mutex> lock(mutex_);
    sent_.emplace_back("read");
    reads_.push_back(std::move(done));
  }
  void async_move(const robot::MoveRequest&, robot::MoveCallback done) override {
    std::lock_guard<std::mutex> lock(mutex_);
    sent_.emplace_back("move");
    moves_.push_back(std::move(done));
  }
  void async_stop(robot::StopCallback done) override {
    std::lock_guard<std::mutex> lock(mutex_);
    sent_.emplace_back("stop");
    stops_.push_back(std::move(done));
  }
  [[nodiscard]] std::vector<std::string> sent() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return sent_;
  }
  void release() {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto& f : reads_) f({std::nullopt, {ErrorCode::kShutdown, "late", 0}});
    for (auto& f : moves_) f({{ErrorCode::kShutdown, "late", 0}, 0ms});
    for (auto& f : stops_) f(robot::Error::none());
    reads_.clear();
    moves_.clear();
    stops_.clear();
  }

 private:
  mutable std::mutex mutex_;
  std::vector<std::string> sent_;
  std::vector<robot::PoseCallback> reads_;
  std::vector<robot::MoveCallback> moves_;
  std::vector<robot::StopCallback> stops_;
};

/// The rule over the test cell's link (2 s response timeout, see make_cell).
robot::WaitRule cell_rule() {
  robot::WaitRule r;
  r.response_timeout = 2s;
  return r;
}

}  // namespace

TEST(WaitRule, ReadsAndStopsWaitReadFactorResponseTimeouts) {
  robot::WaitRule r;
  EXPECT_EQ(r.read_bound(), 1000ms) << "the daemon's default: four 250 ms response timeouts";
  r.response_timeout = 2000ms;
  EXPECT_EQ(r.read_bound(), 8000ms);
  r.read_factor = 3;
  EXPECT_EQ(r.read_bound(), 6000ms);
}

TEST(WaitRule, AMoveIsBoundByItsTravelPlusSettleAndMarginAtMostMaxMove) {
  robot::WaitRule r;
  r.settle = 150ms;
  r.margin = 2000ms;
  r.angular_speed_rad_s = 0.5;
  r.max_move = 20000ms;
  const core::Pose from = test::home_pose();
  // 0.1 m at 0.05 m/s: 2 s of travel.
  EXPECT_EQ(r.move_bound(from, offset(from, {0.1, 0, 0}), 0.05), 4150ms);
  // Standing still: settle and margin only.
  EXPECT_EQ(r.move_bound(from, from, 0.05), 2150ms);
  // A pure rotation of 0.5 rad at the assumed 0.5 rad/s: 1 s of travel.
  core::Pose turned = from;
  turned.linear() = from.linear() * core::axis_rotation(core::Axis::kZ, 0.5);
  const auto rot = r.move_bound(from, turned, 0.05);
  EXPECT_GE(rot, 3149ms);
  EXPECT_LE(rot, 3151ms);
  // The longer of translation and rotation.
  core::Pose both = offset(turned, {0.1, 0, 0});
  EXPECT_EQ(r.move_bound(from, both, 0.05), 4150ms);
  // Capped.
  EXPECT_EQ(r.move_bound(from, offset(from, {0.5, 0, 0}), 0.01), 20000ms);
  EXPECT_EQ(r.move_bound(from, offset(from, {0.1, 0, 0}), 0.0), 20000ms) << "no speed: the cap";
  const robot::MoveRequest req = r.request(from, offset(from, {0.1, 0, 0}), 0.05);
  EXPECT_EQ(req.timeout, 4150ms);
  EXPECT_DOUBLE_EQ(req.speed_m_s, 0.05);
  EXPECT_LT(core::translation_error_m(req.base_T_flange, offset(from, {0.1, 0, 0})), 1e-12);
}

TEST(BlockingRobot, AMoveCompletes) {
  auto cell = test::make_cell("generic");
  robot::BlockingRobot arm(*cell->robot, cell_rule());
  const core::Pose start = test::home_pose();
  const core::Pose target = offset(start, {0.02, 0.01, 0});
  const robot::MoveResult m = arm.move(arm.rule().request(start, target, 0.1));
  ASSERT_TRUE(m.ok()) << m.error.message;
  EXPECT_LT(core::translation_error_m(cell->sim->true_base_T_flange(), target), 1e-4);
  EXPECT_EQ(kinds(*cell->sim), (std::vector<K>{K::kMove})) << "a completed move is not stopped";
  const robot::PoseResult p = arm.read_pose();
  ASSERT_TRUE(p.ok()) << p.error.message;
  EXPECT_LT(core::translation_error_m(p.sample->base_T_flange, target), 1e-4);
}

// The simulator moves at a thousandth of the commanded speed: the 20 mm move's bound (0.2 s of
// travel + 0.2 s) passes long before it arrives, whatever the load.
TEST(BlockingRobot, AMoveNotCompletedInTimeIsStoppedAndReportedTimedOut) {
  auto cell = test::make_cell("generic");
  cell->sim->set_speed_factor(0.001);
  robot::WaitRule rule = cell_rule();
  rule.settle = 0ms;
  rule.margin = 200ms;
  robot::BlockingRobot arm(*cell->robot, rule);
  const core::Pose start = test::home_pose();
  const robot::MoveRequest req = rule.request(start, offset(start, {0.02, 0, 0}), 0.1);
  ASSERT_EQ(req.timeout, 400ms);
  const auto t0 = robot::Clock::now();
  const robot::MoveResult m = arm.move(req);
  EXPECT_GE(robot::Clock::now() - t0, req.timeout) << "reported before its bound";
  EXPECT_EQ(m.error.code, ErrorCode::kTimeout) << m.error.message;
  EXPECT_NE(m.error.message.find("400 ms"), std::string::npos) << m.error.message;
  ASSERT_TRUE(test::eventually([&] { return !cell->sim->moving(); })) << "not stopped";
  EXPECT_EQ(kinds(*cell->sim), (std::vector<K>{K::kMove, K::kStop}));
  EXPECT_GT(core::translation_error_m(cell->sim->true_base_T_flange(), req.base_T_flange), 0.015) << "it arrived: not a timeout";
}

// The waiter's own bound, on a link that never answers: the move is stopped and reported timed out
// after request.timeout + read_bound(), and the answers that come later are harmless.
TEST(BlockingRobot, AMoveThatNeverAnswersIsStoppedAfterItsBoundPlusTheStopBound) {
  SilentRobot silent;
  robot::WaitRule rule;
  rule.response_timeout = 20ms;
  robot::BlockingRobot arm(silent, rule);
  robot::MoveRequest req;
  req.timeout = 50ms;
  const auto t0 = robot::Clock::now();
  const robot::MoveResult m = arm.move(req);
  EXPECT_GE(robot::Clock::now() - t0, 50ms + 80ms + 80ms) << "the move's bound, then the stop's";
  EXPECT_EQ(m.error.code, ErrorCode::kTimeout) << m.error.message;
  EXPECT_NE(m.error.message.find("move not completed within 130 ms"), std::string::npos) << m.error.message;
  EXPECT_NE(m.error.message.find("stop not confirmed within 80 ms"), std::string::npos) << m.error.message;
  EXPECT_EQ(silent.sent(), (std::vector<std::string>{"move", "stop"}));
  silent.release();
}

// The simulator moves at a thousandth of the commanded speed and the rule would wait minutes:
// only the abort ends the move.
TEST(BlockingRobot, AnAbortDuringAMoveSendsStopAndReportsAborted) {
  auto cell = test::make_cell("generic");
  cell->sim->set_speed_factor(0.001);
  robot::WaitRule rule = cell_rule();
  rule.margin = rule.max_move = 10min;
  std::atomic<bool> abort{false};
  robot::BlockingRobot arm(*cell->robot, rule, &abort);
  std::thread trigger([&] {
    (void)test::eventually([&] { return cell->sim->moving(); });
    abort = true;
  });
  const core::Pose start = test::home_pose();
  const robot::MoveResult m = arm.move(rule.request(start, offset(start, {0.05, 0, 0}), 0.1));
  trigger.join();
  EXPECT_EQ(m.error.code, ErrorCode::kAborted) << m.error.message;
  EXPECT_NE(m.error.message.find("robot stopped"), std::string::npos) << m.error.message;
  ASSERT_TRUE(test::eventually([&] { return !cell->sim->moving(); })) << "not stopped";
  EXPECT_EQ(kinds(*cell->sim), (std::vector<K>{K::kMove, K::kStop}));
}

TEST(BlockingRobot, APendingMoveIsWaitedForLater) {
  auto cell = test::make_cell("generic");
  robot::BlockingRobot arm(*cell->robot, cell_rule());
  const core::Pose start = test::home_pose();
  robot::BlockingRobot::Pending p = arm.start_move(arm.rule().request(start, offset(start, {0.0, 0.02, 0}), 0.1));
  EXPECT_TRUE(p.active());
  const robot::MoveResult m = arm.finish(p);
  EXPECT_TRUE(m.ok()) << m.error.message;
  EXPECT_FALSE(p.active()) << "spent";
  EXPECT_EQ(arm.finish(p).error.code, ErrorCode::kBusy) << "a spent pending move is not waited for twice";
  EXPECT_EQ(kinds(*cell->sim), (std::vector<K>{K::kMove}));
}

TEST(BlockingRobot, AReadWithoutAnswerTimesOutWithTheRulesBoundInTheMessage) {
  SilentRobot silent;
  robot::WaitRule rule;
  rule.response_timeout = 25ms;
  robot::BlockingRobot arm(silent, rule);
  const auto t0 = robot::Clock::now();
  const robot::PoseResult r = arm.read_pose();
  EXPECT_GE(robot::Clock::now() - t0, 100ms);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.error.code, ErrorCode::kTimeout);
  EXPECT_NE(r.error.message.find("no flange pose within 100 ms (4 x the link's response timeout of 25 ms)"), std::string::npos)
      << r.error.message;
  EXPECT_EQ(silent.sent(), (std::vector<std::string>{"read"})) << "a read that times out sends nothing else";
  silent.release();
}

TEST(BlockingRobot, AnAbortDuringAReadReportsAbortedAndSendsNoStop) {
  SilentRobot silent;
  robot::WaitRule rule;
  rule.response_timeout = 10min;
  std::atomic<bool> abort{true};
  robot::BlockingRobot arm(silent, rule, &abort);
  const robot::PoseResult r = arm.read_pose();
  EXPECT_EQ(r.error.code, ErrorCode::kAborted) << r.error.message;
  EXPECT_EQ(silent.sent(), (std::vector<std::string>{"read"}));
  silent.release();
}

TEST(BlockingRobot, AStopWithoutAnswerTimesOutAndIsNotAborted) {
  SilentRobot silent;
  robot::WaitRule rule;
  rule.response_timeout = 20ms;
  std::atomic<bool> abort{true};  // a stop is waited for even when aborting
  robot::BlockingRobot arm(silent, rule, &abort);
  const auto t0 = robot::Clock::now();
  const robot::Error e = arm.stop();
  EXPECT_GE(robot::Clock::now() - t0, 80ms);
  EXPECT_EQ(e.code, ErrorCode::kTimeout) << e.message;
  EXPECT_NE(e.message.find("80 ms"), std::string::npos) << e.message;
  silent.release();
}

TEST(BlockingRobot, TheDriversOwnFailureIsPassedOnWithoutAStop) {
  auto cell = test::make_cell("generic");
  robot::BlockingRobot arm(*cell->robot, cell_rule());
  const core::Pose start = test::home_pose();
  const robot::MoveResult m = arm.move(arm.rule().request(start, offset(start, {0.9, 0, 0}), 0.1));  // outside the box
  EXPECT_EQ(m.error.code, ErrorCode::kOutOfLimits) << m.error.message;
  EXPECT_TRUE(kinds(*cell->sim).empty()) << "nothing sent";
}
