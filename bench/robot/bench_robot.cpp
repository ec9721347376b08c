// Pose reads per second over loopback Modbus/TCP (generic preset, simulated robot in-process):
// through the driver (queue, driver thread, decode, heartbeat check, callback) vs a bare
// libmodbus loop reading the same registers (input 0-21) on the same simulator.
//   BM_DriverPoseRead: the caller blocks on each read (two extra thread hand-offs per read).
//   BM_DriverPoseReadChained: the completion handler issues the next read (streaming).
//   BM_DriverVsBareInterleaved: both, alternating, with their ratio (robust to load drift).
// Also: register decoding of a pose, and PiPER CAN frames through the feedback assembler.
// Latencies the driver tests do not assert (a loaded machine stretches them; the tests assert only
// what load cannot change):
//   BM_ModbusMoveDoneAfterProfile: how long after its trapezoidal profile and settling time a
//     move is reported done (status polling, servo lag, transport).
//   BM_ModbusStaleHeartbeatDetected: how long after the bound a frozen heartbeat makes a read stale.
#include <benchmark/benchmark.h>
#include <modbus/modbus.h>
#include <spdlog/spdlog.h>

#include <future>
#include <memory>
#include <thread>

#include "handeye/can/piper_codec.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/modbus/modbus_robot.hpp"
#include "handeye/sim/sim_robot.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace {

using namespace handeye;

std::unique_ptr<sim::SimRobot> start_sim(const modbus::RegisterMap& map) {
  sim::SimRobotConfig c;
  c.map = map;
  c.initial_base_T_flange = core::pose_from_translation_rotvec({0.45, 0.05, 0.4}, {2.8, 0.1, 0.05});
  c.max_lifetime = std::chrono::minutes(10);
  auto s = std::make_unique<sim::SimRobot>(c);
  s->start();
  return s;
}

modbus::RegisterMap generic_map() {
  return modbus::load_register_map(std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml");
}

void BM_DriverPoseRead(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const auto map = generic_map();
  auto sim = start_sim(map);
  modbus::ModbusRobotConfig cfg;
  cfg.map = map;
  cfg.port = sim->port();
  modbus::ModbusRobot robot(cfg);
  robot.start();
  for (int i = 0; i < 300 && robot.status().state != robot::LinkState::kReady; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  std::int64_t failures = 0;
  for (auto _ : state) {
    std::promise<robot::PoseResult> p;
    auto f = p.get_future();
    robot.async_read_pose([&p](const robot::PoseResult& r) { p.set_value(r); });
    const auto r = f.get();
    if (!r.ok()) ++failures;
    benchmark::DoNotOptimize(r);
  }
  state.counters["reads/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["failures"] = static_cast<double>(failures);
  robot.shutdown();
  sim->stop();
}

// The daemon's streaming pattern: each completion handler issues the next read, so the driver
// thread goes from one transaction to the next without sleeping.
void BM_DriverPoseReadChained(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const auto map = generic_map();
  auto sim = start_sim(map);
  modbus::ModbusRobotConfig cfg;
  cfg.map = map;
  cfg.port = sim->port();
  modbus::ModbusRobot robot(cfg);
  robot.start();
  for (int i = 0; i < 300 && robot.status().state != robot::LinkState::kReady; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  constexpr int kChain = 1000;
  std::int64_t failures = 0;
  for (auto _ : state) {
    std::promise<void> done;
    int remaining = kChain;
    std::function<void(const robot::PoseResult&)> next = [&](const robot::PoseResult& r) {
      if (!r.ok()) ++failures;
      if (--remaining == 0) {
        done.set_value();
      } else {
        robot.async_read_pose(next);
      }
    };
    robot.async_read_pose(next);
    done.get_future().wait();
  }
  state.counters["reads/s"] = benchmark::Counter(static_cast<double>(state.iterations() * kChain), benchmark::Counter::kIsRate);
  state.counters["failures"] = static_cast<double>(failures);
  robot.shutdown();
  sim->stop();
}

void BM_BareLibmodbusRead(benchmark::State& state) {
  const auto map = generic_map();
  auto sim = start_sim(map);
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", sim->port());
  if (ctx == nullptr || modbus_connect(ctx) != 0) {
    state.SkipWithError("cannot connect to the simulator");
    return;
  }
  std::uint16_t regs[22];
  std::int64_t failures = 0;
  for (auto _ : state) {
    if (modbus_read_input_registers(ctx, 0, 22, regs) != 22) ++failures;
    benchmark::DoNotOptimize(regs);
  }
  state.counters["reads/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["failures"] = static_cast<double>(failures);
  modbus_close(ctx);
  modbus_free(ctx);
  sim->stop();
}

// Load on a shared 2-core machine drifts between benchmarks; this one alternates blocks of 500
// bare reads and 500 chained driver reads on the same simulator and reports the ratio.
void BM_DriverVsBareInterleaved(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const auto map = generic_map();
  auto sim = start_sim(map);
  modbus::ModbusRobotConfig cfg;
  cfg.map = map;
  cfg.port = sim->port();
  modbus::ModbusRobot robot(cfg);
  robot.start();
  for (int i = 0; i < 300 && robot.status().state != robot::LinkState::kReady; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", sim->port());
  if (ctx == nullptr || modbus_connect(ctx) != 0) {
    state.SkipWithError("cannot connect to the simulator");
    return;
  }
  constexpr int kBlock = 500;
  double bare_s = 0, driver_s = 0;
  std::int64_t failures = 0;
  std::uint16_t regs[22];
  using C = std::chrono::steady_clock;
  for (auto _ : state) {
    auto t0 = C::now();
    for (int i = 0; i < kBlock; ++i) {
      if (modbus_read_input_registers(ctx, 0, 22, regs) != 22) ++failures;
    }
    auto t1 = C::now();
    std::promise<void> done;
    int remaining = kBlock;
    std::function<void(const robot::PoseResult&)> next = [&](const robot::PoseResult& r) {
      if (!r.ok()) ++failures;
      if (--remaining == 0) {
        done.set_value();
      } else {
        robot.async_read_pose(next);
      }
    };
    robot.async_read_pose(next);
    done.get_future().wait();
    auto t2 = C::now();
    bare_s += std::chrono::duration<double>(t1 - t0).count();
    driver_s += std::chrono::duration<double>(t2 - t1).count();
  }
  const double n = static_cast<double>(state.iterations() * kBlock);
  state.counters["bare_reads/s"] = n / bare_s;
  state.counters["driver_reads/s"] = n / driver_s;
  state.counters["driver/bare"] = bare_s / driver_s;
  state.counters["failures"] = static_cast<double>(failures);
  modbus_close(ctx);
  modbus_free(ctx);
  robot.shutdown();
  sim->stop();
}

// A started driver on the simulator, ready (bounded wait).
std::unique_ptr<modbus::ModbusRobot> ready_driver(const modbus::RegisterMap& map, int port) {
  modbus::ModbusRobotConfig cfg;
  cfg.map = map;
  cfg.port = port;
  cfg.limits.workspace_min_m = {0.1, -0.5, 0.05};
  cfg.limits.workspace_max_m = {0.8, 0.5, 0.8};
  auto robot = std::make_unique<modbus::ModbusRobot>(cfg);
  robot->start();
  for (int i = 0; i < 300 && robot->status().state != robot::LinkState::kReady; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return robot;
}

// Moves of 0.1 m at 0.1 m/s, back and forth; reported: the driver's duration beyond the profile
// (d / v + v / a) plus the settling time, mean and largest.
void BM_ModbusMoveDoneAfterProfile(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const auto map = generic_map();
  auto sim = start_sim(map);
  auto robot = ready_driver(map, sim->port());
  const core::Pose home = core::pose_from_translation_rotvec({0.45, 0.05, 0.4}, {2.8, 0.1, 0.05});
  const double d = 0.1, v = 0.1, a = sim::SimRobotConfig{}.max_accel_m_s2;
  const double expected_ms = 1000.0 * (d / v + v / a) + static_cast<double>(sim::SimRobotConfig{}.settle.count());
  double sum_ms = 0, worst_ms = 0;
  std::int64_t failures = 0, k = 0;
  for (auto _ : state) {
    robot::MoveRequest req;
    req.base_T_flange = home;
    if (k++ % 2 == 0) req.base_T_flange.translation().x() += d;
    req.speed_m_s = v;
    std::promise<robot::MoveResult> p;
    auto f = p.get_future();
    robot->async_move(req, [&p](const robot::MoveResult& r) { p.set_value(r); });
    const auto r = f.get();
    if (!r.ok()) ++failures;
    const double over = static_cast<double>(r.duration.count()) - expected_ms;
    sum_ms += over;
    worst_ms = std::max(worst_ms, over);
  }
  state.counters["after_profile_ms"] = sum_ms / static_cast<double>(state.iterations());
  state.counters["worst_ms"] = worst_ms;
  state.counters["failures"] = static_cast<double>(failures);
  robot->shutdown();
  sim->stop();
}

// The heartbeat frozen, reads every 5 ms until one is stale; reported: the time from the freeze
// beyond the bound (the preset's 500 ms), mean and largest.
void BM_ModbusStaleHeartbeatDetected(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const auto map = generic_map();
  auto sim = start_sim(map);
  auto robot = ready_driver(map, sim->port());
  auto read = [&] {
    std::promise<robot::PoseResult> p;
    auto f = p.get_future();
    robot->async_read_pose([&p](const robot::PoseResult& r) { p.set_value(r); });
    return f.get();
  };
  double sum_ms = 0, worst_ms = 0;
  for (auto _ : state) {
    sim->freeze_heartbeat(true);
    const auto frozen = std::chrono::steady_clock::now();
    while (read().error.code != robot::ErrorCode::kStale) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    const double over = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - frozen).count() - map.heartbeat_stale_ms;
    sum_ms += over;
    worst_ms = std::max(worst_ms, over);
    sim->freeze_heartbeat(false);
    while (!read().ok()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  state.counters["after_bound_ms"] = sum_ms / static_cast<double>(state.iterations());
  state.counters["worst_ms"] = worst_ms;
  robot->shutdown();
  sim->stop();
}

void BM_DecodePose(benchmark::State& state) {
  const auto map = generic_map();
  modbus::RegisterImage image;
  const auto v = modbus::pose_to_values(core::pose_from_translation_rotvec({0.45, 0.05, 0.4}, {2.8, 0.1, 0.05}), map.pose_rotation);
  for (std::size_t i = 0; i < v.size(); ++i) image.set(map.pose[i], v[i]);
  for (auto _ : state) {
    std::vector<double> out;
    out.reserve(6);
    for (const auto& r : map.pose) out.push_back(image.get(r));
    benchmark::DoNotOptimize(modbus::values_to_pose(out, map.pose_rotation));
  }
  state.counters["poses/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

// PiPER feedback: status + three pose frames per cycle through the one-cycle assembler.
void BM_CanFramesDecoded(benchmark::State& state) {
  const can::PiperPreset p;
  std::vector<can::CanFrame> frames;
  for (int i = 0; i < 256; ++i) {
    const auto pose = core::pose_from_translation_rotvec({0.3 + 1e-4 * i, 0.05, 0.4}, {2.8, 0.1, 0.05 + 1e-3 * i});
    frames.push_back(can::encode_status(can::PiperStatus{}, p));
    const auto f = can::encode_pose(pose, p.pose_xy_id, p.pose_zrx_id, p.pose_ryrz_id, p);
    frames.insert(frames.end(), f.begin(), f.end());
  }
  can::FeedbackAssembler a(p);
  std::int64_t poses = 0;
  auto t = std::chrono::steady_clock::now();
  for (auto _ : state) {
    for (const auto& f : frames) {
      t += std::chrono::microseconds(100);
      if (a.add(f, t, nullptr)) ++poses;
    }
  }
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(state.iterations() * frames.size()), benchmark::Counter::kIsRate);
  state.counters["poses/s"] = benchmark::Counter(static_cast<double>(poses), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(BM_DriverPoseRead)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_DriverPoseReadChained)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_BareLibmodbusRead)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_DriverVsBareInterleaved)->UseRealTime()->MinTime(4.0);
BENCHMARK(BM_ModbusMoveDoneAfterProfile)->UseRealTime()->Iterations(10)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ModbusStaleHeartbeatDetected)->UseRealTime()->Iterations(10)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DecodePose);
BENCHMARK(BM_CanFramesDecoded);

BENCHMARK_MAIN();
