// Test helpers: the in-process simulated cell (SimRobot + ModbusRobot over 127.0.0.1) and
// bounded waits on the driver's callbacks (robot::BlockingRobot with a generous rule).
//
// A test's verdict must not depend on how loaded the machine is. The waits here end as soon as
// what they wait for happens, so their bounds are generous (a failure only when it never
// happens): kEventually. The driver's own timing (response timeout, heartbeat bound) is set
// generous in make_cell too, so that a simulator thread a loaded machine delays is not taken for a
// controller fault; a test about one of them sets it back.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/modbus/modbus_robot.hpp"
#include "handeye/robot/blocking.hpp"
#include "handeye/sim/sim_robot.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace handeye::test {

using namespace std::chrono_literals;

/// The bound of a wait for something that must happen: generous, since it ends when it happens.
inline constexpr std::chrono::milliseconds kEventually = 30s;

inline std::string preset_path(const std::string& name) {
  return std::string(HANDEYE_SOURCE_DIR) + "/config/presets/" + name + ".toml";
}

/// A flange pose looking down at the table, inside the default limits.
inline core::Pose home_pose() {
  return core::pose_from_translation_rotvec({0.45, 0.05, 0.40}, {M_PI * 0.9, 0.1, 0.05});
}

/// The wait rule of these helpers: a read or a stop is waited for `bound`, a move for its request's
/// timeout + `bound` (robot/blocking.hpp). A wait that runs out reports kTimeout.
inline robot::WaitRule waiting(std::chrono::milliseconds bound = kEventually) {
  robot::WaitRule rule;
  rule.response_timeout = bound;
  rule.read_factor = 1;
  return rule;
}

inline robot::PoseResult read_pose(robot::Robot& r, std::chrono::milliseconds bound = kEventually) {
  return robot::BlockingRobot(r, waiting(bound)).read_pose();
}

/// A move commanded and waited for later with finish().
struct MoveHandle {
  robot::BlockingRobot arm;
  robot::BlockingRobot::Pending pending;
};

inline MoveHandle start_move(robot::Robot& r, const robot::MoveRequest& req) {
  MoveHandle h{robot::BlockingRobot(r, waiting()), {}};
  h.pending = h.arm.start_move(req);
  return h;
}

/// Waits for the move (its request's timeout + kEventually); one that never ends is stopped.
inline robot::MoveResult finish(MoveHandle& h) { return h.arm.finish(h.pending); }

inline robot::MoveResult move(robot::Robot& r, const robot::MoveRequest& req) {
  return robot::BlockingRobot(r, waiting()).move(req);
}

inline robot::Error stop(robot::Robot& r, std::chrono::milliseconds bound = kEventually) {
  return robot::BlockingRobot(r, waiting(bound)).stop();
}

/// Polls pred every 5 ms until it holds or the bound expires.
inline bool eventually(const std::function<bool()>& pred, std::chrono::milliseconds bound = kEventually) {
  const auto end = std::chrono::steady_clock::now() + bound;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return pred();
}

struct Cell {
  std::unique_ptr<sim::SimRobot> sim;
  std::unique_ptr<modbus::ModbusRobot> robot;
  sim::SimRobotConfig sim_cfg;
  modbus::ModbusRobotConfig drv_cfg;
};

/// Starts a simulator serving the preset on a free port and a driver connected to it, waits
/// (bounded) until the link is ready.
inline std::unique_ptr<Cell> make_cell(const std::string& preset,
                                       const std::function<void(sim::SimRobotConfig&)>& tweak_sim = {},
                                       const std::function<void(modbus::ModbusRobotConfig&)>& tweak_drv = {}) {
  auto c = std::make_unique<Cell>();
  const auto map = modbus::load_register_map(preset_path(preset));
  c->sim_cfg.map = map;
  c->sim_cfg.initial_base_T_flange = home_pose();
  c->sim_cfg.max_lifetime = 60s;
  if (tweak_sim) tweak_sim(c->sim_cfg);
  c->sim = std::make_unique<sim::SimRobot>(c->sim_cfg);
  const int port = c->sim->start();
  c->drv_cfg.map = map;
  c->drv_cfg.port = port;
  c->drv_cfg.limits.workspace_min_m = {0.1, -0.5, 0.05};
  c->drv_cfg.limits.workspace_max_m = {0.8, 0.5, 0.8};
  c->drv_cfg.limits.max_speed_m_s = 0.5;
  c->drv_cfg.flange_T_tcp = c->sim_cfg.flange_T_tcp;
  // Generous: a loaded machine delays the simulator's thread (see the top of this file).
  c->drv_cfg.response_timeout = 2s;
  c->drv_cfg.map.heartbeat_stale_ms = 5000;
  if (tweak_drv) tweak_drv(c->drv_cfg);
  c->robot = std::make_unique<modbus::ModbusRobot>(c->drv_cfg);
  c->robot->start();
  EXPECT_TRUE(eventually([&] { return c->robot->status().state == robot::LinkState::kReady; }))
      << "driver never became ready: " << c->robot->status().reason;
  return c;
}

}  // namespace handeye::test
