// The calibration procedure against the simulated cell: the simulated robot over Modbus/TCP on
// 127.0.0.1 (driven by the real driver) and a camera rendering the mask from the robot's true pose.
#include "handeye/procedure/procedure.hpp"
#include "handeye/procedure/check.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <random>
#include <optional>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/io/solve.hpp"
#include "handeye/modbus/modbus_robot.hpp"
#include "handeye/modbus/register_map.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/sim/sim_robot.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;

namespace {

// An in-process camera that renders what the simulated robot's camera sees right now.
class RenderedCamera final : public camera::Camera {
 public:
  /// X, Z: the camera's and the mask's mounts (eye_to_hand: base_T_camera, flange_T_mask).
  RenderedCamera(const sim::SimRobot& robot, core::Pose flange_T_camera, core::Pose base_T_mask,
                 sim::RenderSettings settings, core::Setup setup = core::Setup::kEyeInHand)
      : robot_(robot), X_(flange_T_camera), Z_(base_T_mask), settings_(std::move(settings)), setup_(setup) {}
  std::string device() const override { return "sim-render"; }
  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds) override {
    const std::int64_t now = camera::system_now_ns();
    const core::Pose flange = robot_.true_base_T_flange();
    const core::Pose camera_T_mask = setup_ == core::Setup::kEyeToHand ? core::Pose(X_.inverse() * flange * Z_)
                                                                       : core::Pose((flange * X_).inverse() * Z_);
    settings_.seed++;
    vision::Image img = sim::render_mask(settings_, camera_T_mask).image;
    img.timestamp_ns = std::max(now, not_before_ns);
    ++frames;
    return img;
  }
  int frames = 0;

 private:
  const sim::SimRobot& robot_;
  core::Pose X_, Z_;
  sim::RenderSettings settings_;
  core::Setup setup_;
};

struct Cell {
  core::Setup setup = core::Setup::kEyeInHand;  ///< eye_to_hand: the mounts below are base_T_camera, flange_T_mask
  core::Pose flange_T_camera = core::make_pose(
      core::euler_to_matrix(Eigen::Vector3d(91.0, 2.0, -1.5) * M_PI / 180, core::kIntrinsicZYX), {0.035, -0.02, 0.075});
  core::Pose base_T_mask = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, 0.2),
                                           {0.5, 0.05, 0.0});
  vision::MaskSpec mask{vision::MaskType::kModifiedCircleGrid, 7, 9, 0.02, 0.008, 0.013, vision::Polarity::kAuto};
  core::Pose start_flange() const {
    if (setup == core::Setup::kEyeToHand) {  // the mask 0.35 m in front of the camera, seen as below
      return flange_T_camera * core::make_pose(Eigen::Matrix3d::Identity(), {-0.08, -0.06, 0.35}) * base_T_mask.inverse();
    }
    const Eigen::Vector3d centre = base_T_mask * Eigen::Vector3d(0.08, 0.06, 0);
    const core::Pose base_T_camera = core::make_pose(base_T_mask.linear(), centre - 0.35 * base_T_mask.linear().col(2));
    return base_T_camera * flange_T_camera.inverse();
  }
};

// The eye-to-hand cell: a camera fixed 0.85 m up looking down, the mask on the flange 45 mm out,
// its face turned away from the flange (as handeye-sim --setup eye_to_hand builds it).
Cell eye_to_hand_cell() {
  Cell c;
  c.setup = core::Setup::kEyeToHand;
  c.flange_T_camera = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, 0.25) *
                                          core::axis_rotation(core::Axis::kY, 3.0 * M_PI / 180),
                                      {0.55, 0.05, 0.85});
  c.base_T_mask = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, -0.4), {0.012, -0.018, 0.045});
  return c;
}

sim::RenderSettings render_settings(const Cell& cell) {
  sim::RenderSettings r;
  r.width_px = 1024;
  r.height_px = 768;
  r.intrinsics = {1000.0, 1000.0, 511.5, 383.5, 0.0, 0.0};
  r.mask = cell.mask;
  r.noise_sigma_grey = 2.0;
  r.supersampling = 8;
  return r;
}

procedure::ProcedureSettings settings_for(const Cell& cell, bool taught) {
  procedure::ProcedureSettings s;
  s.setup = cell.setup;
  s.camera.focal_length_px = 980.0;  // a guess 2 % off
  s.camera.principal_point_px = {511.5, 383.5};
  s.image_width_px = 1024;
  s.image_height_px = 768;
  s.mask = cell.mask;
  if (taught) s.base_T_mask = cell.base_T_mask;
  // The mounting guess for planning: 5 mm and 2 degrees off.
  s.flange_T_camera_guess = core::perturb_left(cell.flange_T_camera, (Eigen::Matrix<double, 6, 1>() << 0, 0, 0.035, 0.005, 0, 0).finished());
  const Eigen::Vector3d st = cell.start_flange().translation();
  s.limits.workspace_min_m = st - Eigen::Vector3d(0.25, 0.25, 0.25);
  s.limits.workspace_max_m = st + Eigen::Vector3d(0.25, 0.25, 0.25);
  s.limits.max_distance_from_start_m = 0.2;
  s.limits.max_rotation_from_start_deg = 30;
  s.plan.views = 12;
  s.plan.translation_m = 0.03;
  s.plan.tilt_deg = 18;
  s.speed_m_s = 0.25;
  s.settle = std::chrono::milliseconds(30);
  // Generous: a pose read ends when its reply comes; a loaded machine only delays it (reads wait
  // four response timeouts: 10 s).
  s.wait.response_timeout = std::chrono::milliseconds(2500);
  return s;
}

/// Polls pred every 5 ms until it holds, for at most 30 s (a failure only when it never does).
bool eventually(const std::function<bool()>& pred) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (!pred()) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

struct Rig {
  Cell cell;
  std::unique_ptr<sim::SimRobot> sim;
  std::unique_ptr<modbus::ModbusRobot> robot;
  std::unique_ptr<RenderedCamera> camera;
  explicit Rig(const Cell& c) : cell(c) {
    const modbus::RegisterMap map = modbus::load_register_map(std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml");
    sim::SimRobotConfig sc;
    sc.map = map;
    sc.initial_base_T_flange = cell.start_flange();
    sc.max_accel_m_s2 = 4.0;
    sc.max_lifetime = std::chrono::milliseconds(120000);
    sim = std::make_unique<sim::SimRobot>(sc);
    const int port = sim->start();
    modbus::ModbusRobotConfig rc;
    rc.host = "127.0.0.1";
    rc.port = port;
    rc.map = map;
    const Eigen::Vector3d st = cell.start_flange().translation();
    rc.limits.workspace_min_m = st - Eigen::Vector3d(0.25, 0.25, 0.25);
    rc.limits.workspace_max_m = st + Eigen::Vector3d(0.25, 0.25, 0.25);
    rc.limits.max_speed_m_s = 0.3;
    // Generous: a simulator thread a loaded machine delays is not a controller fault here.
    rc.response_timeout = std::chrono::milliseconds(2000);
    rc.map.heartbeat_stale_ms = 5000;
    robot = std::make_unique<modbus::ModbusRobot>(rc);
    robot->start();
    camera = std::make_unique<RenderedCamera>(*sim, cell.flange_T_camera, cell.base_T_mask, render_settings(cell), cell.setup);
    (void)eventually([&] { return robot->status().state == robot::LinkState::kReady; });  // asserted by each test
  }
  ~Rig() {
    robot->shutdown();
    sim->stop();
  }
};

/// Forwards to the driver and keeps, in the order the procedure called, the moves it commanded and
/// whether each has completed. before_move runs before a move is forwarded.
class RecordingRobot final : public robot::Robot {
 public:
  struct Move {
    core::Pose target;
    bool completed = false;
  };
  explicit RecordingRobot(robot::Robot& inner) : inner_(inner) {}
  void start() override { inner_.start(); }
  void shutdown() override { inner_.shutdown(); }
  [[nodiscard]] robot::LinkStatus status() const override { return inner_.status(); }
  void async_read_pose(robot::PoseCallback done) override { inner_.async_read_pose(std::move(done)); }
  void async_stop(robot::StopCallback done) override { inner_.async_stop(std::move(done)); }
  void async_move(const robot::MoveRequest& request, robot::MoveCallback done) override {
    if (before_move) before_move(request.base_T_flange);
    std::size_t index = 0;
    {
      std::lock_guard<std::mutex> lock(state_->mutex);
      state_->moves.push_back({request.base_T_flange, false});
      index = state_->moves.size() - 1;
    }
    // The state is shared with the callback: the driver may complete a move after this is gone.
    inner_.async_move(request, [state = state_, index, done = std::move(done)](const robot::MoveResult& r) {
      {
        std::lock_guard<std::mutex> lock(state->mutex);
        state->moves[index].completed = true;
      }
      done(r);
    });
  }
  [[nodiscard]] std::vector<Move> moves() const {
    std::lock_guard<std::mutex> lock(state_->mutex);
    return state_->moves;
  }
  std::function<void(const core::Pose&)> before_move;

 private:
  struct State {
    std::mutex mutex;
    std::vector<Move> moves;
  };
  robot::Robot& inner_;
  std::shared_ptr<State> state_ = std::make_shared<State>();
};

void expect_commands_within_limits(const Rig& rig, const procedure::ProcedureSettings& s) {
  const auto commands = rig.sim->commands();
  ASSERT_FALSE(commands.empty());
  for (const auto& c : commands) {
    if (c.kind != sim::CommandRecord::Kind::kMove) continue;
    const Eigen::Vector3d t = c.base_T_flange.translation();
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(t[i], s.limits.workspace_min_m[i] - 1e-6);
      EXPECT_LE(t[i], s.limits.workspace_max_m[i] + 1e-6);
    }
    EXPECT_LE((t - rig.cell.start_flange().translation()).norm(), s.limits.max_distance_from_start_m + 1e-6);
    EXPECT_LE(core::rotation_error_deg(c.base_T_flange, rig.cell.start_flange()), s.limits.max_rotation_from_start_deg + 1e-3);
    EXPECT_LE(c.speed_m_s, s.speed_m_s + 1e-9);
  }
}

}  // namespace

TEST(Procedure, TaughtMaskTranslationPlanRecoversTheTruth) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  std::vector<procedure::Progress> events;
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s,
                                       [&](const procedure::Progress& p) { events.push_back(p); });
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  const auto& r = *out.result;
  EXPECT_EQ(r.linear.method, "virtual_target");
  EXPECT_GE(r.views_used, 10);
  const Eigen::Vector3d dt = r.flange_T_camera.translation() - rig.cell.flange_T_camera.translation();
  const Eigen::Vector3d dw = core::matrix_to_rotation_vector(r.flange_T_camera.linear() * rig.cell.flange_T_camera.linear().transpose());
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(dt[i]), 3 * r.stddev.translation_m[i] + 2e-5) << "translation axis " << i;
    EXPECT_LT(std::abs(dw[i]) * 180 / M_PI, 3 * r.stddev.rotation_deg[i] + 1e-3) << "rotation axis " << i;
  }
  EXPECT_LT(core::rotation_error_deg(r.flange_T_camera, rig.cell.flange_T_camera), 0.05);
  EXPECT_LT(core::translation_error_m(r.flange_T_camera, rig.cell.flange_T_camera), 3e-4);
  // Every commanded pose within the limits; the robot back at the start.
  expect_commands_within_limits(rig, s);
  EXPECT_LT(core::translation_error_m(rig.sim->true_base_T_flange(), rig.cell.start_flange()), 1e-3);
  EXPECT_EQ(out.recording.views.size(), out.images.size());
  for (std::size_t i = 0; i < out.recording.views.size(); ++i) EXPECT_EQ(out.recording.views[i].frame, static_cast<int>(i));
  EXPECT_TRUE(out.recording.refused.empty());
  bool planned = false, estimate = false;
  for (const auto& e : events) {
    planned |= e.stage == "planned";
    estimate |= e.stage == "estimate" && e.flange_T_camera.has_value();
    // The view is said by the typed fields (the client prints them), not again in the message.
    if (e.view > 0) {
      EXPECT_EQ(e.message.find(" of " + std::to_string(e.views_planned)), std::string::npos) << e.stage << ": " << e.message;
    }
  }
  EXPECT_TRUE(planned);
  EXPECT_TRUE(estimate);
}

TEST(Procedure, UnknownMaskTiltedPlanRecoversTheTruth) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, false);
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  const auto& r = *out.result;
  EXPECT_TRUE(r.mask_pose_estimated);
  EXPECT_LT(core::rotation_error_deg(r.flange_T_camera, rig.cell.flange_T_camera), 0.05);
  EXPECT_LT(core::translation_error_m(r.flange_T_camera, rig.cell.flange_T_camera), 3e-4);
  EXPECT_LT(core::translation_error_m(r.base_T_mask, rig.cell.base_T_mask), 5e-4);
  expect_commands_within_limits(rig, s);
}

TEST(Procedure, FaultDuringAMoveAbortsWithTheReasonAndCommandsNothingMore) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  rig.sim->fault_during_next_move(17, 0.5);
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kRobotFault) << out.message;
  const auto moves = [&] {
    int n = 0;
    for (const auto& c : rig.sim->commands()) n += c.kind == sim::CommandRecord::Kind::kMove;
    return n;
  }();
  EXPECT_EQ(moves, 1) << "no move after the fault (no return to start while faulted)";
}

// The robot moves at a thousandth of the commanded speed (the first move: minutes), so that the
// abort lands during it however late a loaded machine lets the trigger thread run.
namespace {

// Runs the procedure (mask taught) with the robot at a thousandth of the commanded speed and an
// abort set once the simulated robot moves (bounded wait); expects the run aborted, one move and
// one stop sent, and the robot still. Returns the outcome and the settings it ran with.
std::pair<procedure::Outcome, procedure::ProcedureSettings> expect_abort_during_first_move_stops(Rig& rig) {
  auto s = settings_for(rig.cell, true);
  rig.sim->set_speed_factor(0.001);
  s.wait.margin = s.wait.max_move = std::chrono::minutes(10);  // the abort, not the timeout, ends the move
  std::atomic<bool> abort{false};
  std::thread trigger([&] {
    (void)eventually([&] { return rig.sim->moving(); });
    abort = true;
  });
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  const procedure::Outcome out = proc.run(abort);
  trigger.join();
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kAborted) << out.message;
  int moves = 0, stops = 0;
  for (const auto& c : rig.sim->commands()) {
    moves += c.kind == sim::CommandRecord::Kind::kMove;
    stops += c.kind == sim::CommandRecord::Kind::kStop;
  }
  EXPECT_EQ(moves, 1);
  EXPECT_EQ(stops, 1);
  EXPECT_TRUE(eventually([&] { return !rig.sim->moving(); })) << "the stop did not take effect";
  return {out, s};
}

}  // namespace

TEST(Procedure, AbortDuringAMoveStopsTheRobot) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const procedure::Outcome out = expect_abort_during_first_move_stops(rig).first;
  EXPECT_NE(out.message.find("aborted during a move (robot stopped)"), std::string::npos) << out.message;  // the operator's sentence
}

TEST(Procedure, TheRobotReturnsWhileTheSolveRunsAndAnAbortThenStopsIt) {
  // With every frame in hand the return to the start pose is commanded first, and the final solve
  // and its validation run while the robot travels; an abort then stops that move, and the
  // result stands. Asserted on the order of the procedure's own calls (a recording robot), not on
  // what the simulator had received when the solve ended (a loaded machine delays the command);
  // the return runs at a hundredth of the speed, so it is still under way when the solve is done
  // however long a loaded machine takes to solve.
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  auto s = settings_for(rig.cell, true);
  s.plan.views = 6;
  s.min_views = 4;
  s.max_leave_one_out_sigma = 0;  // six views leave one out-of-plane translation: not what this is about
  // The return goes to the start pose as the driver read it (1 um quantisation); views are
  // centimetres apart.
  const core::Pose start = rig.cell.start_flange();
  const auto is_start = [&](const core::Pose& p) { return core::translation_error_m(p, start) < 1e-5; };
  s.wait.margin = s.wait.max_move = std::chrono::minutes(10);  // the slowed return: the abort ends it
  RecordingRobot robot(*rig.robot);
  robot.before_move = [&](const core::Pose& target) {
    if (is_start(target)) rig.sim->set_speed_factor(0.01);
  };
  std::atomic<bool> abort{false};
  std::vector<RecordingRobot::Move> at_solved;
  std::vector<procedure::Progress> events;
  procedure::CalibrationProcedure proc(robot, *rig.camera, procedure::vision_detector(s.camera), s,
                                       [&](const procedure::Progress& p) {
                                         events.push_back(p);
                                         if (p.stage != "solved") return;
                                         at_solved = robot.moves();
                                         abort = true;
                                       });
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;  // the abort came after the result: it stands
  ASSERT_FALSE(at_solved.empty());
  EXPECT_TRUE(is_start(at_solved.back().target)) << "the return was not commanded before the solve";
  EXPECT_FALSE(at_solved.back().completed) << "the solve did not overlap the return";
  for (std::size_t i = 0; i + 1 < at_solved.size(); ++i) EXPECT_TRUE(at_solved[i].completed) << "view move " << i;
  ASSERT_FALSE(events.empty());
  EXPECT_EQ(events.back().stage, "returned");
  EXPECT_NE(events.back().message.find("could not return"), std::string::npos) << events.back().message;
  // The simulator received the return, then the stop.
  EXPECT_TRUE(eventually([&] { return !rig.sim->moving(); })) << "the abort did not stop the return";
  const auto commands = rig.sim->commands();
  ASSERT_GE(commands.size(), 2u);
  EXPECT_EQ(commands.back().kind, sim::CommandRecord::Kind::kStop) << "the abort did not stop the return";
  EXPECT_EQ(commands[commands.size() - 2].kind, sim::CommandRecord::Kind::kMove);
  EXPECT_TRUE(is_start(commands[commands.size() - 2].base_T_flange));
  expect_commands_within_limits(rig, s);
}

TEST(Procedure, AViewWhoseDetectionFailsIsTakenAgainAtTheEnd) {
  // The robot moves on while a frame is detected: a view whose frame fails detection (here the
  // third frame of the run, view 2) is reported, visited again after the last planned view, and used.
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  const procedure::Detector real = procedure::vision_detector(s.camera);
  int calls = 0;
  const procedure::Detector flaky = [&](const vision::Image& image, const vision::MaskSpec& mask, std::string& reason)
      -> std::optional<std::vector<core::PointObservation>> {
    if (++calls == 3) {
      reason = "mask not found (injected)";
      return std::nullopt;
    }
    return real(image, mask, reason);
  };
  std::vector<procedure::Progress> events;
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, flaky, s, [&](const procedure::Progress& p) { events.push_back(p); });
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  int retried_view = 0, planned = 0;
  for (const auto& e : events) {
    if (e.stage == "retry") retried_view = e.view;
    if (e.stage == "planned") planned = e.views_planned;
    EXPECT_NE(e.stage, "skipped") << e.message;
  }
  ASSERT_EQ(retried_view, 2);
  EXPECT_EQ(static_cast<int>(out.recording.views.size()), planned);  // every planned view in the end
  // The robot went back to view 2 after the last planned view, then to the start.
  std::vector<core::Pose> moves;
  for (const auto& c : rig.sim->commands()) {
    if (c.kind == sim::CommandRecord::Kind::kMove) moves.push_back(c.base_T_flange);
  }
  // View 1 is the start pose (no move): moves[0] went to view 2.
  ASSERT_GE(moves.size(), 3u);
  EXPECT_LT(core::translation_error_m(moves[0], moves[moves.size() - 2]), 1e-9) << "view 2's pose, commanded again";
  EXPECT_LT(core::translation_error_m(moves.back(), rig.cell.start_flange()), 1e-6);
  expect_commands_within_limits(rig, s);
  EXPECT_LT(core::translation_error_m(out.result->flange_T_camera, rig.cell.flange_T_camera), 3e-4);
}

// A view whose detection fails again when it is taken again at the end is refused: the recording
// keeps it with its planned index, its flange pose and the typed reason, apart from the views the
// solver used; the run solves with the others.
TEST(Procedure, AViewRefusedTwiceIsRecordedWithItsReason) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  const procedure::Detector real = procedure::vision_detector(s.camera);
  int calls = 0, planned = 0, used = 0;
  // Fails view 2's frame (the run's third), then every frame once the other views are all in: the retry.
  const procedure::Detector flaky = [&](const vision::Image& image, const vision::MaskSpec& mask, std::string& reason)
      -> std::optional<std::vector<core::PointObservation>> {
    if (++calls == 3 || (planned > 0 && used == planned - 1)) {
      reason = "mask not found (injected)";
      return std::nullopt;
    }
    return real(image, mask, reason);
  };
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, flaky, s, [&](const procedure::Progress& p) {
    if (p.stage == "planned") planned = p.views_planned;
    if (p.stage == "view" || p.stage == "estimate") used = p.views_used;
  });
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  ASSERT_EQ(out.recording.refused.size(), 1u);
  const io::RefusedView& r = out.recording.refused.front();
  EXPECT_EQ(r.planned_view, 2);
  EXPECT_EQ(r.kind, io::RefusalKind::kNotDetected);
  EXPECT_NE(r.reason.find("mask not found (injected)"), std::string::npos) << r.reason;
  ASSERT_TRUE(out.recording.plan.has_value());
  EXPECT_LT(core::translation_error_m(r.base_T_flange, out.recording.plan->base_T_flange[1]), 1e-3);
  EXPECT_EQ(static_cast<int>(out.recording.views.size()), planned - 1);
  EXPECT_EQ(out.result->views_used, planned - 1);
  for (const auto& v : out.recording.views) EXPECT_GT(core::translation_error_m(v.base_T_flange, r.base_T_flange), 1e-3);
}

// Motion safety as properties over generated cells: random workspace boxes (some cutting the plan),
// distance, rotation and speed limits, both plan kinds, and an abort at a random moment in some
// runs. Asserted on what the simulated robot recorded: every move inside the box, within the
// distance and rotation from the start, at or under the speed; after an abort, a stop is the last
// command and no move follows it.
//
// The abort comes as soon as the simulated robot has recorded the run's first, second or third
// move (random): a moment in the run's own progress, not on a clock. It used to come 0.3-1.8 s
// after the start, and under load (an ASan build beside other builds) the start view alone took
// longer than that, so aborted runs had not moved yet and the count of runs that moved fell below
// its bound ("4 of 10 runs moved, 2 aborted"): the verdict depended on the machine's load. Which
// runs are refused depends on the generated limits alone, so every count below is the same on
// any machine.
TEST(MotionSafety, EveryRecordedCommandKeepsTheLimitsOverGeneratedCells) {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int runs_with_moves = 0, aborted_runs = 0, refused_runs = 0;
  for (int trial = 0; trial < 10; ++trial) {
    Rig rig{Cell{}};
    ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady) << "trial " << trial;
    const bool taught = trial % 2 == 0;
    auto s = settings_for(rig.cell, taught);
    const Eigen::Vector3d st = rig.cell.start_flange().translation();
    for (int a = 0; a < 3; ++a) {
      s.limits.workspace_min_m[a] = st[a] - (0.01 + 0.09 * u(rng));
      s.limits.workspace_max_m[a] = st[a] + (0.01 + 0.09 * u(rng));
    }
    s.limits.max_distance_from_start_m = 0.02 + 0.08 * u(rng);
    s.limits.max_rotation_from_start_deg = 5 + 25 * u(rng);
    s.speed_m_s = 0.05 + 0.2 * u(rng);
    s.plan.views = 8;
    s.min_views = 4;
    s.plan.translation_m = 0.02 + 0.03 * u(rng);
    const bool abort_midway = trial % 3 == 2;
    std::atomic<bool> abort{false}, run_over{false};
    std::thread trigger;
    if (abort_midway) {
      const int after_moves = 1 + std::min(2, static_cast<int>(3 * u(rng)));
      // Watches the recorded commands until the move it waits for, or until the run is over
      // (a run refused before moving): bounded by the run.
      trigger = std::thread([&abort, &run_over, &rig, after_moves] {
        while (!run_over.load()) {
          const auto recorded = rig.sim->commands();
          const auto moved = std::count_if(recorded.begin(), recorded.end(),
                                           [](const sim::CommandRecord& c) { return c.kind == sim::CommandRecord::Kind::kMove; });
          if (moved >= after_moves) {
            abort = true;
            return;
          }
          std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
      });
    }
    procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
    const procedure::Outcome out = proc.run(abort);
    run_over = true;
    if (trigger.joinable()) trigger.join();
    const auto commands = rig.sim->commands();
    int moves = 0;
    bool stopped = false, moved_after_stop = false;
    for (const auto& c : commands) {
      if (c.kind == sim::CommandRecord::Kind::kStop) stopped = true;
      if (c.kind != sim::CommandRecord::Kind::kMove) continue;
      ++moves;
      if (stopped && abort_midway && out.status != procedure::OutcomeStatus::kSolved) moved_after_stop = true;
      const Eigen::Vector3d t = c.base_T_flange.translation();
      for (int a = 0; a < 3; ++a) {
        EXPECT_GE(t[a], s.limits.workspace_min_m[a] - 1e-6) << "trial " << trial << " axis " << a;
        EXPECT_LE(t[a], s.limits.workspace_max_m[a] + 1e-6) << "trial " << trial << " axis " << a;
      }
      EXPECT_LE((t - st).norm(), s.limits.max_distance_from_start_m + 1e-6) << "trial " << trial;
      EXPECT_LE(core::rotation_error_deg(c.base_T_flange, rig.cell.start_flange()), s.limits.max_rotation_from_start_deg + 1e-3)
          << "trial " << trial;
      EXPECT_LE(c.speed_m_s, s.speed_m_s + 1e-9) << "trial " << trial;
    }
    if (abort_midway && out.status == procedure::OutcomeStatus::kAborted) {
      ++aborted_runs;
      if (out.moves_commanded > 0 && out.message.find("during a move") != std::string::npos) {
        ASSERT_FALSE(commands.empty());
        EXPECT_EQ(commands.back().kind, sim::CommandRecord::Kind::kStop) << "trial " << trial << ": " << out.message;
      }
      EXPECT_FALSE(moved_after_stop) << "trial " << trial << ": a move after the abort's stop";
    }
    const bool refused = out.status == procedure::OutcomeStatus::kPlanRefused && out.message.find("views fit the limits") != std::string::npos;
    if (refused) ++refused_runs;
    // A run that is not refused moves; one aborted after a recorded move ends aborted.
    if (!refused) {
      EXPECT_GT(moves, 0) << "trial " << trial << ": " << out.message;
    }
    if (abort_midway && moves > 0) {
      EXPECT_EQ(out.status, procedure::OutcomeStatus::kAborted) << "trial " << trial << ": " << out.message;
    }
    runs_with_moves += moves > 0;
  }
  // Not vacuous: the robot moved in most runs, and aborts happened.
  EXPECT_GE(runs_with_moves, 5);
  EXPECT_GE(aborted_runs, 1);
  std::printf("motion safety: %d of 10 runs moved, %d aborted, %d refused for too few views inside the limits\n", runs_with_moves,
              aborted_runs, refused_runs);
}

// Issue 12, class 6: a camera that dies during a calibration (every grab fails from some view on)
// stops the run after procedure.max_frameless_views views in a row (3 by default), naming the camera
// and the last reason; the next view is not commanded, and the robot ends at rest at the start pose.
// It used to move the robot through every planned view (29 in the reported cell) before failing.
TEST(Procedure, ACameraThatGivesNoFrameStopsTheRunAfterABoundedNumberOfViews) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  auto s = settings_for(rig.cell, true);
  s.plan.views = 12;
  // Alive for the start view and views 1 and 2 (two frames each: the first is discarded).
  class DyingCamera final : public camera::Camera {
   public:
    DyingCamera(RenderedCamera& inner, int frames) : inner_(inner), left_(frames) {}
    std::string device() const override { return "dying-render"; }
    vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds timeout) override {
      ++grabs;
      if (left_-- <= 0) throw camera::CameraError("dying-render: no frame exposed after the requested time within 3000 ms");
      return inner_.grab(not_before_ns, timeout);
    }
    int grabs = 0;

   private:
    RenderedCamera& inner_;
    int left_;
  } camera(*rig.camera, 6);
  std::vector<procedure::Progress> events;
  procedure::CalibrationProcedure proc(*rig.robot, camera, procedure::vision_detector(s.camera), s,
                                       [&](const procedure::Progress& p) { events.push_back(p); });
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kCameraFailed) << out.message;
  EXPECT_NE(out.message.find("camera dying-render: no frame in 3 views in a row (views 3, 4, 5)"), std::string::npos) << out.message;
  EXPECT_NE(out.message.find("no frame exposed after the requested time"), std::string::npos) << out.message;
  int planned = 0;
  for (const auto& e : events) planned = std::max(planned, e.views_planned);
  ASSERT_GE(planned, 10);
  // Views 2-5 were commanded (view 1 is the start pose), then the return; nothing for views 6-12.
  std::vector<core::Pose> moves;
  for (const auto& c : rig.sim->commands()) {
    if (c.kind == sim::CommandRecord::Kind::kMove) moves.push_back(c.base_T_flange);
  }
  EXPECT_EQ(moves.size(), 5u) << "moves after the camera died: the run did not stop at the bound";
  ASSERT_FALSE(moves.empty());
  EXPECT_LT(core::translation_error_m(moves.back(), rig.cell.start_flange()), 1e-6) << "the last move is not the return";
  for (int i = 0; i < 200 && rig.sim->moving(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_FALSE(rig.sim->moving());
  EXPECT_LE(camera.grabs, 6 + 3 * s.grab_attempts);
  expect_commands_within_limits(rig, s);
}

// ---- issue 13: the check of a stored result (procedure/check.hpp) on the simulated robot -------
namespace {

struct Calibrated {
  core::StoredModel model;
  std::vector<core::Pose> recorded;
};

Calibrated calibrate_rig(Rig& rig, const procedure::ProcedureSettings& s) {
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  Calibrated c;
  if (out.status != procedure::OutcomeStatus::kSolved) return c;
  c.model = core::stored_model_of(*out.result);
  for (const auto& v : out.recording.views) c.recorded.push_back(v.base_T_flange);
  return c;
}

}  // namespace

TEST(Check, UnchangedCellHoldsWithinTheLimitsApartFromTheRecordedViews) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  const Calibrated cal = calibrate_rig(rig, s);
  ASSERT_FALSE(cal.recorded.empty());
  const std::size_t before = rig.sim->commands().size();
  procedure::CheckSettings cs;
  cs.procedure = s;
  cs.plan.views = 4;
  std::atomic<bool> abort{false};
  const procedure::CheckOutcome out =
      procedure::run_check(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), cs, cal.model, cal.recorded, abort);
  ASSERT_EQ(out.kind, procedure::CheckOutcome::Kind::kChecked) << out.error;
  ASSERT_TRUE(out.check);
  EXPECT_EQ(out.check->verdict, core::CheckVerdict::kHolds) << out.check->sentence;
  EXPECT_EQ(out.views.size(), 4u);
  EXPECT_TRUE(out.returned);
  EXPECT_EQ(out.moves_commanded, 5);  // 4 views and the return
  for (const auto& p : out.planned) {
    for (const auto& r : cal.recorded) {
      EXPECT_TRUE(core::translation_error_m(p, r) >= cs.plan.min_separation_m || core::rotation_error_deg(p, r) >= cs.plan.min_separation_deg);
    }
  }
  EXPECT_GT(rig.sim->commands().size(), before);
  expect_commands_within_limits(rig, s);
  EXPECT_LT(core::translation_error_m(rig.sim->true_base_T_flange(), rig.cell.start_flange()), 1e-3);
}

TEST(Check, AMovedMountDriftsAndAFaultEndsTheCheckWithNoFurtherMotion) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  const Calibrated cal = calibrate_rig(rig, s);
  ASSERT_FALSE(cal.recorded.empty());
  procedure::CheckSettings cs;
  cs.procedure = s;
  std::atomic<bool> abort{false};
  // The stored result 0.5 mm off the mount in x: what a knocked camera looks like to the check.
  core::StoredModel knocked = cal.model;
  knocked.flange_T_camera.translation().x() += 5e-4;
  const procedure::CheckOutcome drifted =
      procedure::run_check(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), cs, knocked, cal.recorded, abort);
  ASSERT_TRUE(drifted.check) << drifted.error;
  EXPECT_EQ(drifted.check->verdict, core::CheckVerdict::kDrifted) << drifted.check->sentence;
  // A fault during the first move: failed with the controller's reason, no move after it (no return).
  rig.sim->fault_during_next_move(17, 0.5);
  const auto moves = [&] {
    int n = 0;
    for (const auto& c : rig.sim->commands()) n += c.kind == sim::CommandRecord::Kind::kMove;
    return n;
  };
  const int before = moves();
  const procedure::CheckOutcome failed =
      procedure::run_check(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), cs, cal.model, cal.recorded, abort);
  EXPECT_EQ(failed.kind, procedure::CheckOutcome::Kind::kFailed);
  EXPECT_NE(failed.error.find("move failed"), std::string::npos) << failed.error;
  EXPECT_FALSE(failed.returned);
  EXPECT_EQ(moves(), before + 1);
  expect_commands_within_limits(rig, s);
}

// ---- Arms with restricted rotation (limits.rotation) -------------------------------------------

namespace {

// The test's own check of a commanded orientation against the freedom (plain matrix arithmetic):
// none keeps the start's rotation matrix; about base z keeps base z fixed under the relative
// rotation. Tolerance: the register map's resolution (1 urad per rotation-vector component, each
// way: the start is read through the registers too).
void expect_commands_keep_the_freedom(const Rig& rig, core::RotationFreedom freedom, int* turned = nullptr) {
  const auto commands = rig.sim->commands();
  ASSERT_FALSE(commands.empty());
  const Eigen::Matrix3d start = rig.cell.start_flange().linear();
  int moves = 0;
  for (const auto& c : commands) {
    if (c.kind != sim::CommandRecord::Kind::kMove) continue;
    ++moves;
    const Eigen::Matrix3d dR = c.base_T_flange.linear() * start.transpose();  // base frame
    const double departure = freedom == core::RotationFreedom::kNone
                                 ? (dR - Eigen::Matrix3d::Identity()).norm()
                                 : (dR * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitZ()).norm();
    EXPECT_LT(departure, 1e-5) << core::to_string(freedom) << ", move " << moves;
    if (turned && core::rotation_error_deg(c.base_T_flange, rig.cell.start_flange()) > 5.0) ++*turned;
  }
  EXPECT_GE(moves, 6);
}

}  // namespace

TEST(MotionSafety, EveryCommandedPoseKeepsTheRotationFreedom) {
  // A gantry (none) and a SCARA (about z) with the fixed plan, mask taught: every move the
  // simulated robot received keeps the freedom, and the result holds the truth.
  for (const auto freedom : {core::RotationFreedom::kNone, core::RotationFreedom::kAboutBaseZ}) {
    Rig rig{Cell{}};
    ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
    auto s = settings_for(rig.cell, true);
    s.limits.rotation = freedom;
    procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
    std::atomic<bool> abort{false};
    const procedure::Outcome out = proc.run(abort);
    ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << core::to_string(freedom) << ": " << out.message;
    int turned = 0;
    expect_commands_keep_the_freedom(rig, freedom, &turned);
    if (freedom == core::RotationFreedom::kAboutBaseZ) {
      EXPECT_GT(turned, 0);
    } else {
      EXPECT_EQ(turned, 0);
    }
    expect_commands_within_limits(rig, s);
    const auto& r = *out.result;
    EXPECT_TRUE(r.held.empty());
    EXPECT_LT(core::rotation_error_deg(r.flange_T_camera, rig.cell.flange_T_camera), 0.05) << core::to_string(freedom);
    EXPECT_LT(core::translation_error_m(r.flange_T_camera, rig.cell.flange_T_camera), 5e-4) << core::to_string(freedom);
  }
}

TEST(Procedure, AboutZWithTheMaskUnknownHoldsTheGivenHeightAndSaysSo) {
  Rig rig{Cell{}};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  auto s = settings_for(rig.cell, false);
  s.limits.rotation = core::RotationFreedom::kAboutBaseZ;
  s.given_flange_translation_m[2] = rig.cell.flange_T_camera.translation().z();
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  std::atomic<bool> abort{false};
  const procedure::Outcome out = proc.run(abort);
  ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  expect_commands_keep_the_freedom(rig, core::RotationFreedom::kAboutBaseZ);
  const auto& r = *out.result;
  ASSERT_EQ(r.held.size(), 1u);
  EXPECT_EQ(r.held[0].name, "flange_T_camera.tz");
  EXPECT_EQ(r.flange_T_camera.translation().z(), *s.given_flange_translation_m[2]);
  EXPECT_EQ(r.stddev.translation_m.z(), 0.0);
  bool stated = false;
  for (const auto& n : r.notes) stated |= n.find("held fixed: flange_T_camera.tz") != std::string::npos;
  EXPECT_TRUE(stated);
  EXPECT_LT(core::rotation_error_deg(r.flange_T_camera, rig.cell.flange_T_camera), 0.1);
}


// Eye-to-hand (issue 13): the flange carries the mask in front of the fixed camera. Every planned
// view must show the whole mask to the renderer (the planner's prediction checked against an
// independent projection), every commanded pose keeps the limits, and an abort stops the robot.
namespace {

procedure::Outcome run_eye_to_hand(Rig& rig, const procedure::ProcedureSettings& s) {
  procedure::CalibrationProcedure proc(*rig.robot, *rig.camera, procedure::vision_detector(s.camera), s);
  std::atomic<bool> abort{false};
  return proc.run(abort);
}

void expect_every_planned_view_seen(const procedure::Outcome& out, const procedure::ProcedureSettings& s) {
  EXPECT_EQ(out.recording.setup, core::Setup::kEyeToHand);
  ASSERT_TRUE(out.recording.plan.has_value());
  EXPECT_GE(out.recording.plan->base_T_flange.size(), static_cast<std::size_t>(s.min_views));
  EXPECT_EQ(out.recording.views.size(), out.recording.plan->base_T_flange.size()) << out.message;
  EXPECT_TRUE(out.recording.refused.empty()) << (out.recording.refused.empty() ? "" : out.recording.refused.front().reason);
  for (const auto& v : out.recording.views) {
    ASSERT_TRUE(v.points.has_value());
    EXPECT_EQ(v.points->size(), static_cast<std::size_t>(s.mask.rows * s.mask.cols));  // the whole mask detected
  }
}

}  // namespace

TEST(EyeToHandProcedure, TaughtMaskTranslationsMoveTheMaskInFrontOfTheCameraWithinTheLimits) {
  Rig rig{eye_to_hand_cell()};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  const auto s = settings_for(rig.cell, true);
  const procedure::Outcome out = run_eye_to_hand(rig, s);
  EXPECT_NE(out.status, procedure::OutcomeStatus::kRobotFault) << out.message;
  EXPECT_NE(out.status, procedure::OutcomeStatus::kPlanRefused) << out.message;
  EXPECT_EQ(out.recording.plan->kind, "translations");
  expect_every_planned_view_seen(out, s);
  // The translation plan never turns the flange: every view's orientation is the start's.
  for (const auto& v : out.recording.views) EXPECT_LT(core::rotation_error_deg(v.base_T_flange, rig.cell.start_flange()), 0.05);
  expect_commands_within_limits(rig, s);
  EXPECT_LT(core::translation_error_m(rig.sim->true_base_T_flange(), rig.cell.start_flange()), 1e-3);
}

TEST(EyeToHandProcedure, UnknownMaskTiltsTheMaskWithinTheRotationLimit) {
  Rig rig{eye_to_hand_cell()};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  auto s = settings_for(rig.cell, false);
  const procedure::Outcome out = run_eye_to_hand(rig, s);
  EXPECT_NE(out.status, procedure::OutcomeStatus::kRobotFault) << out.message;
  EXPECT_NE(out.status, procedure::OutcomeStatus::kPlanRefused) << out.message;
  EXPECT_EQ(out.recording.plan->kind, "tilted");
  expect_every_planned_view_seen(out, s);
  double largest_turn = 0;
  for (const auto& v : out.recording.views) largest_turn = std::max(largest_turn, core::rotation_error_deg(v.base_T_flange, rig.cell.start_flange()));
  EXPECT_GT(largest_turn, 0.5 * s.plan.tilt_deg);  // the mask was tilted, not only moved
  expect_commands_within_limits(rig, s);
}

TEST(EyeToHandProcedure, AbortDuringAMoveStopsTheRobot) {
  Rig rig{eye_to_hand_cell()};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  expect_commands_within_limits(rig, expect_abort_during_first_move_stops(rig).second);
}

// The adaptive plan in eye_to_hand (issue 16 item 1) on the rendered cell: every view it plans is
// seen (the whole mask detected), every command inside the limits, the run solved.
TEST(EyeToHandProcedure, TheAdaptivePlanMovesTheMaskWithinTheLimits) {
  Rig rig{eye_to_hand_cell()};
  ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
  auto s = settings_for(rig.cell, true);
  s.plan.adaptive = true;
  const procedure::Outcome out = run_eye_to_hand(rig, s);
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
  ASSERT_TRUE(out.recording.plan.has_value());
  EXPECT_EQ(out.recording.plan->kind, "adaptive");
  expect_every_planned_view_seen(out, s);
  int moves = 0;
  for (const auto& c : rig.sim->commands()) moves += c.kind == sim::CommandRecord::Kind::kMove;
  EXPECT_GE(moves, s.min_views);
  expect_commands_within_limits(rig, s);
}

// A restricted eye-to-hand cell with the mask not taught (issue 13, restricted rotation): the views
// cannot determine flange_T_mask's translation (none: all of it; about_z: its component along the
// turn axis, tz here with the flange z axis within 3 degrees of vertical), so the given values
// (procedure.flange_t_mask_*_m) are held. Every command the simulated robot received keeps the
// freedom and the limits; the result holds the given values, says so, and recovers the rest.
TEST(EyeToHandProcedure, RestrictedRotationWithTheMaskUnknownHoldsTheGivenMaskTranslationAndRecoversTheTruth) {
  for (const auto freedom : {core::RotationFreedom::kNone, core::RotationFreedom::kAboutBaseZ}) {
    SCOPED_TRACE(core::to_string(freedom));
    Rig rig{eye_to_hand_cell()};
    ASSERT_EQ(rig.robot->status().state, robot::LinkState::kReady);
    auto s = settings_for(rig.cell, false);
    s.limits.rotation = freedom;
    const Eigen::Vector3d truth_t = rig.cell.base_T_mask.translation();  // flange_T_mask's
    const std::vector<int> given = freedom == core::RotationFreedom::kNone ? std::vector<int>{0, 1, 2} : std::vector<int>{2};
    for (int i : given) s.given_flange_translation_m[static_cast<std::size_t>(i)] = truth_t[i];
    const procedure::Outcome out = run_eye_to_hand(rig, s);
    ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
    expect_commands_keep_the_freedom(rig, freedom);
    expect_commands_within_limits(rig, s);
    const auto& r = *out.result;
    EXPECT_EQ(r.setup, core::Setup::kEyeToHand);
    ASSERT_EQ(r.held.size(), given.size());
    const char* const axes = "xyz";
    for (std::size_t k = 0; k < given.size(); ++k) {
      const int i = given[k];
      EXPECT_EQ(r.held[k].name, std::string("flange_T_mask.t") + axes[i]);
      EXPECT_EQ(r.held[k].origin, "given");
      EXPECT_EQ(r.base_T_mask.translation()[i], truth_t[i]);  // held exactly, not estimated
      ASSERT_TRUE(r.stddev.mask_translation_m.has_value());
      EXPECT_EQ((*r.stddev.mask_translation_m)[i], 0.0);
    }
    bool stated = false;
    for (const auto& n : r.notes) stated |= n.find("held fixed: flange_T_mask.t") != std::string::npos;
    EXPECT_TRUE(stated);
    // The rest against the truth: within 4 of its own stddevs (plus the rendering's bias floor).
    const core::Pose& camera = r.flange_T_camera;  // base_T_camera
    EXPECT_LT(core::rotation_error_deg(camera, rig.cell.flange_T_camera), 4 * r.stddev.rotation_deg.norm() + 0.02);
    const Eigen::Vector3d dt = camera.translation() - rig.cell.flange_T_camera.translation();
    for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(dt[i]), 4 * r.stddev.translation_m[i] + 2e-4) << "base_T_camera.t" << axes[i];
    EXPECT_GT(r.stddev.translation_m.minCoeff(), 0.0);  // the camera's translation is estimated, not held
    // The recording carries the given values (given_translation_m): its replay holds them and solves.
    EXPECT_EQ(out.recording.given_flange_translation_m, s.given_flange_translation_m);
    const io::Recording replay = io::parse_session(io::session_to_json(out.recording), "replay/session.json");
    const io::SolveOutcome again = io::solve_and_validate(replay, {}, {});
    ASSERT_EQ(again.status, io::SolveStatus::kSolved) << again.message;
    ASSERT_EQ(again.result->held.size(), given.size());
    EXPECT_LT(core::translation_error_m(again.result->flange_T_camera, r.flange_T_camera), 1e-7);  // the same solve
    std::cout << core::to_string(freedom) << ": base_T_camera error " << core::rotation_error_deg(camera, rig.cell.flange_T_camera)
              << " deg, " << dt.transpose() * 1e3 << " mm; stddev " << r.stddev.rotation_deg.transpose() << " deg, "
              << r.stddev.translation_m.transpose() * 1e3 << " mm\n";
  }
}
