// The simulated robots' motion (sim/robot/src/motion.hpp, shared by the Modbus and CAN
// simulators) on a clock the test drives: the commanded pose keeps the speed and acceleration
// limits, the actual pose (servo lag) never outruns the speed limit by more than the lag allows,
// and a move is done once the profile has ended and the pose has stayed in position for the
// settling time, not before and not much after. Stepped regularly (as the simulator's thread does
// on an idle machine) and irregularly (as it does when a loaded machine delays it): the motion is
// a function of the time given, so these hold however late the steps come.
#include "motion.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "handeye/core/rotation.hpp"

namespace {
namespace hs = handeye::sim;
using handeye::core::Pose;
using Clock = hs::Motion::Clock;

struct Sample {
  double t_s;
  double commanded_m;  // distance of the commanded pose from the start
  double actual_m;     // distance of the actual pose from the start
};

struct MoveRun {
  std::vector<Sample> samples;
  double done_s = -1.0;  // when step() reported the move done
  int done_reports = 0;
};

Pose start_pose() { return handeye::core::pose_from_translation_rotvec({0.45, 0.05, 0.40}, {M_PI * 0.9, 0.1, 0.05}); }

/// Moves d metres along x at speed v, stepping with the durations dt_s yields, for at most
/// horizon_s of simulated time.
template <class NextDt>
MoveRun run_move(const hs::MotionLimitsSim& lim, double d, double v, NextDt next_dt, double horizon_s = 5.0) {
  const Pose from = start_pose();
  Pose to = from;
  to.translation().x() += d;
  hs::Motion motion(lim, from);
  const Clock::time_point t0{};
  motion.start(to, v, 1.0, t0);
  MoveRun run;
  Clock::time_point now = t0;
  double t = 0.0;
  while (t < horizon_s) {
    // Whole clock ticks, so that the times the motion sees are the times the test measures with.
    const auto step = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(next_dt()));
    now += step;
    t = std::chrono::duration<double>(now - t0).count();
    if (motion.step(now, std::chrono::duration<double>(step).count())) {
      ++run.done_reports;
      if (run.done_s < 0) run.done_s = t;
    }
    run.samples.push_back({t, (motion.commanded().translation() - from.translation()).norm(),
                           (motion.truth().translation() - from.translation()).norm()});
    if (!motion.moving() && t > run.done_s + 0.2) break;
  }
  return run;
}

/// The largest average speed of the actual pose over any window of at least `window_s`.
double max_actual_speed(const std::vector<Sample>& s, double window_s) {
  double best = 0.0;
  for (std::size_t i = 0, j = 0; i < s.size(); ++i) {
    while (j < s.size() && s[j].t_s - s[i].t_s < window_s) ++j;
    if (j == s.size()) break;
    best = std::max(best, (s[j].actual_m - s[i].actual_m) / (s[j].t_s - s[i].t_s));
  }
  return best;
}

void expect_limits_kept(const MoveRun& run, const hs::MotionLimitsSim& lim, double d, double v, double max_dt_s, const char* how) {
  SCOPED_TRACE(how);
  ASSERT_GE(run.samples.size(), 3u);
  double max_cmd_speed = 0.0, max_cmd_accel = 0.0;
  for (std::size_t k = 1; k < run.samples.size(); ++k) {
    const double dt = run.samples[k].t_s - run.samples[k - 1].t_s;
    const double speed = (run.samples[k].commanded_m - run.samples[k - 1].commanded_m) / dt;
    max_cmd_speed = std::max(max_cmd_speed, speed);
    if (k >= 2) {
      const double prev_dt = run.samples[k - 1].t_s - run.samples[k - 2].t_s;
      const double prev = (run.samples[k - 1].commanded_m - run.samples[k - 2].commanded_m) / prev_dt;
      max_cmd_accel = std::max(max_cmd_accel, std::abs(speed - prev) / (0.5 * (dt + prev_dt)));
    }
  }
  // The commanded pose follows the trapezoid: at most v, and it reaches v (cruise).
  EXPECT_LE(max_cmd_speed, v * (1 + 1e-6));
  EXPECT_GE(max_cmd_speed, 0.99 * v);
  // Average speeds over consecutive steps change by at most a (plus rounding).
  EXPECT_LE(max_cmd_accel, lim.max_accel_m_s2 * 1.001 + 1e-9);
  // The actual pose trails the commanded one by at most v * lag, so over any 200 ms it averages
  // at most v (1 + lag / 0.2 s) = 1.025 v; it does reach cruise speed.
  const double actual = max_actual_speed(run.samples, 0.2);
  EXPECT_LE(actual, v * (1.0 + lim.servo_lag_s / 0.2) + 1e-9);
  EXPECT_GE(actual, 0.95 * v);
  // Done once: after the profile (d / v + v / a) and the settling time, and no later than the
  // lag's convergence into the window (10 lags: e^-10 of v * lag) plus a step.
  const double profile_s = d / v + v / lim.max_accel_m_s2;
  const double settle_s = std::chrono::duration<double>(lim.settle).count();
  EXPECT_EQ(run.done_reports, 1);
  EXPECT_GE(run.done_s, profile_s + settle_s);
  EXPECT_LE(run.done_s, profile_s + settle_s + 10 * lim.servo_lag_s + 2 * max_dt_s);
  EXPECT_NEAR(run.samples.back().actual_m, d, lim.in_position_m);
  std::printf("%s: commanded at most %.5f m/s, actual at most %.5f m/s over 200 ms (limit %.3f), done at %.3f s "
              "(profile %.3f s + settle %.3f s)\n",
              how, max_cmd_speed, actual, v, run.done_s, profile_s, settle_s);
}

TEST(SimulatedMotion, HonoursSpeedAccelerationAndSettlingHoweverTheStepsFall) {
  hs::MotionLimitsSim lim;  // 2 m/s^2, 5 ms lag, 20 ms settle, 0.2 mm window
  const double d = 0.1, v = 0.1;
  const MoveRun regular = run_move(lim, d, v, [] { return 0.002; });
  expect_limits_kept(regular, lim, d, v, 0.002, "steps of 2 ms");
  // A delayed thread: steps of 1 to 60 ms at random (seeded).
  std::mt19937 rng(20261214);
  std::uniform_real_distribution<double> late(0.001, 0.060);
  const MoveRun irregular = run_move(lim, d, v, [&] { return late(rng); });
  expect_limits_kept(irregular, lim, d, v, 0.060, "steps of 1-60 ms");
}

TEST(SimulatedMotion, AShortMoveNeverReachesTheSpeedLimit) {
  hs::MotionLimitsSim lim;
  const double d = 0.002, v = 0.1;  // d < v^2 / a: a triangle, peak sqrt(d a) = 0.063 m/s
  const MoveRun run = run_move(lim, d, v, [] { return 0.001; });
  double peak = 0.0;
  for (std::size_t k = 1; k < run.samples.size(); ++k) {
    peak = std::max(peak, (run.samples[k].commanded_m - run.samples[k - 1].commanded_m) /
                              (run.samples[k].t_s - run.samples[k - 1].t_s));
  }
  const double expected_peak = std::sqrt(d * lim.max_accel_m_s2);
  EXPECT_LE(peak, expected_peak * (1 + 1e-6));
  EXPECT_GE(peak, 0.95 * expected_peak);
  const double profile_s = 2 * std::sqrt(d / lim.max_accel_m_s2);
  EXPECT_GE(run.done_s, profile_s + std::chrono::duration<double>(lim.settle).count());
  EXPECT_EQ(run.done_reports, 1);
}

}  // namespace
