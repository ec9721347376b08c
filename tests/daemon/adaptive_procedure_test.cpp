// The procedure with the adaptive plan (procedure.plan = "adaptive") on a simulated cell fast enough
// to run many seeds: a recording robot that reaches every commanded pose and reports it with a
// flange pose error, and a camera whose frames carry the mask points the true camera sees from the
// true pose (core::SyntheticCell: pixel noise, principal point off nominal, lens distortion).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/core/synthetic.hpp"
#include "handeye/procedure/procedure.hpp"
#include "trials.hpp"
#include "fake_robot.hpp"
#include "synthetic_cells.hpp"  // adaptive_cell

using namespace handeye;

namespace {

/// The cell's view where the robot stands: what the robot reports after each move, and the mask
/// points the camera sees there.
class CellView {
 public:
  explicit CellView(core::SyntheticCell& cell) : cell_(cell) {}
  /// The view at the commanded pose; the flange pose it reports (with the flange pose error).
  core::Pose arrive(const core::Pose& commanded) {
    std::lock_guard<std::mutex> lock(mutex_);
    view_ = cell_.view_at(commanded);
    return view_.base_T_flange;
  }
  [[nodiscard]] core::View current() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return view_;
  }

 private:
  mutable std::mutex mutex_;
  core::SyntheticCell& cell_;
  core::View view_;
};

/// The service tests' recording robot (fake_robot.hpp) in the cell: reaches each commanded pose at
/// once (or, with hold_after, only when released or stopped) and reports it as the cell's view
/// there reports it.
struct CellArm {
  explicit CellArm(core::SyntheticCell& cell)
      : view(cell), robot([this](const core::Pose& p) { return view.arrive(p); }, cell.start_base_T_flange()) {}
  CellArm(const CellArm&) = delete;
  CellArm& operator=(const CellArm&) = delete;
  CellView view;
  fake::Robot robot;
};

/// Frames that carry their number; the points seen at grab time are kept under it.
class CellCamera final : public camera::Camera {
 public:
  explicit CellCamera(const CellArm& arm) : view_(arm.view) {}
  [[nodiscard]] std::string device() const override { return "cell"; }
  vision::Image grab(std::int64_t not_before_ns, std::chrono::milliseconds) override {
    std::lock_guard<std::mutex> lock(mutex_);
    const int id = ++frames_;
    seen_[id] = view_.current().points;
    vision::Image img;
    img.width = 4;
    img.height = 1;
    img.pixels = {static_cast<std::uint8_t>(id & 0xff), static_cast<std::uint8_t>((id >> 8) & 0xff), 0, 0};
    img.timestamp_ns = std::max(camera::system_now_ns(), not_before_ns);
    return img;
  }
  [[nodiscard]] procedure::Detector detector() {
    return [this](const vision::Image& img, const vision::MaskSpec&, std::string& reason) {
      std::lock_guard<std::mutex> lock(mutex_);
      const int id = img.pixels[0] | (img.pixels[1] << 8);
      const auto it = seen_.find(id);
      if (it == seen_.end() || it->second.empty()) {
        reason = "no mask in frame " + std::to_string(id);
        return std::optional<std::vector<core::PointObservation>>();
      }
      return std::optional<std::vector<core::PointObservation>>(it->second);
    };
  }

 private:
  const CellView& view_;
  std::mutex mutex_;
  int frames_ = 0;
  std::map<int, std::vector<core::PointObservation>> seen_;
};

// The next-best-view tests' cell (tests/support/synthetic_cells.hpp), the flange pose error
// undeclared; eye_to_hand: the camera fixed, the mask on the flange.
core::SyntheticSceneOptions scene(bool taught, std::uint64_t seed, core::Setup setup = core::Setup::kEyeInHand) {
  return handeye::test::adaptive_cell(taught, seed, false, {}, setup);
}

procedure::ProcedureSettings settings(const core::SyntheticCell& cell, bool adaptive) {
  const core::SyntheticSceneOptions& o = cell.options();
  procedure::ProcedureSettings s;
  s.setup = o.setup;  // eye_to_hand: base_T_mask holds flange_T_mask, the guess base_T_camera's
  s.camera = o.camera;
  s.image_width_px = o.image_width_px;
  s.image_height_px = o.image_height_px;
  s.mask = {vision::MaskType::kDotGrid, o.mask.rows, o.mask.cols, o.mask.pitch_m, 0.0, 0.0, vision::Polarity::kAuto};
  if (o.mask_pose_taught) s.base_T_mask = o.base_T_mask;
  // The mounting guess for planning: 5 mm and 2 degrees off.
  s.flange_T_camera_guess = core::perturb_left(o.flange_T_camera, (Eigen::Matrix<double, 6, 1>() << 0, 0, 0.035, 0.005, 0, 0).finished());
  const Eigen::Vector3d st = cell.start_base_T_flange().translation();
  s.limits.workspace_min_m = st - Eigen::Vector3d(0.3, 0.3, 0.12);
  s.limits.workspace_max_m = st + Eigen::Vector3d(0.3, 0.3, 0.3);
  s.limits.max_distance_from_start_m = 0.2;
  s.limits.max_rotation_from_start_deg = 30;
  s.plan.views = 18;
  s.plan.adaptive = adaptive;
  s.settle = std::chrono::milliseconds(0);
  s.discard_first_frame = false;
  s.max_leave_one_out_sigma = 0;  // views to target is measured here, not the validation
  return s;
}

// The test's own limit check, plain arithmetic.
void expect_inside(const core::Pose& p, const core::Pose& start, const core::PlanLimits& l) {
  const Eigen::Vector3d t = p.translation();
  for (int i = 0; i < 3; ++i) {
    EXPECT_GE(t[i], l.workspace_min_m[i]);
    EXPECT_LE(t[i], l.workspace_max_m[i]);
  }
  EXPECT_LE((t - start.translation()).norm(), l.max_distance_from_start_m + 1e-9);
  const Eigen::Matrix3d dR = p.linear().transpose() * start.linear();
  EXPECT_LE(std::acos(std::clamp((dR.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI, l.max_rotation_from_start_deg + 1e-6);
}

struct RunResult {
  procedure::Outcome out;
  std::vector<procedure::Progress> events;
  std::vector<core::Pose> moves;
};

RunResult run(bool taught, std::uint64_t seed, bool adaptive, double target_deg, double target_m,
              core::Setup setup = core::Setup::kEyeInHand) {
  core::SyntheticCell cell(scene(taught, seed, setup));
  CellArm arm(cell);
  CellCamera camera(arm);
  auto s = settings(cell, adaptive);
  s.target_rotation_deg = target_deg;
  s.target_translation_m = target_m;
  RunResult r;
  procedure::CalibrationProcedure proc(arm.robot, camera, camera.detector(), s, [&](const procedure::Progress& p) { r.events.push_back(p); });
  std::atomic<bool> abort{false};
  r.out = proc.run(abort);
  r.moves = arm.robot.commanded_poses();
  return r;
}

// The two figures of each "chosen among" progress message ("largest stddevs A deg, B mm now, C deg,
// D mm predicted") are on one footing (issue 16 item 5: the noise model's stddevs times the
// covariance scale foreseen, now and with the view): from min_views on the chosen view must
// reduce the largest ratio (stddev / target, the units target_deg and target_mm) by 1 %
// (NextViewOptions::min_relative_gain), and the printed figures show it (up to their rounding to
// 4 decimals). Returns how many messages were read.
int expect_chosen_figures_comparable(const std::vector<procedure::Progress>& events, int min_views, double target_deg,
                                     double target_mm) {
  int read = 0;
  for (const auto& e : events) {
    const std::size_t at = e.message.find("largest stddevs ");
    if (e.stage != "planned" || e.message.find("chosen among") == std::string::npos || at == std::string::npos) continue;
    double a = 0, b = 0, c = 0, d = 0;
    const int n = std::sscanf(e.message.c_str() + at, "largest stddevs %lf deg, %lf mm now, %lf deg, %lf mm predicted", &a, &b, &c, &d);
    EXPECT_EQ(n, 4) << e.message;
    if (n != 4) continue;
    ++read;
    if (e.view <= min_views + 1) continue;  // below min_views the best candidate is taken whatever it gains
    constexpr double kRound = 5e-5;
    const double now = std::max((a + kRound) / target_deg, (b + kRound) / target_mm);
    const double predicted = std::max((c - kRound) / target_deg, (d - kRound) / target_mm);
    EXPECT_LE(predicted, 0.99 * now) << "view " << e.view << ": " << e.message;
  }
  return read;
}

}  // namespace

// Every commanded pose inside the limits, the session's plan the poses visited (kind "adaptive"),
// progress counting against the budget; taught and unknown mask.
TEST(AdaptiveProcedure, EveryCommandKeepsTheLimitsAndTheSessionRecordsThePlan) {
  for (const bool taught : {true, false}) {
    SCOPED_TRACE(taught ? "taught mask" : "unknown mask");
    core::SyntheticCell cell(scene(taught, 3));
    CellArm arm(cell);
    CellCamera camera(arm);
    const auto s = settings(cell, true);
    std::vector<procedure::Progress> events;
    procedure::CalibrationProcedure proc(arm.robot, camera, camera.detector(), s, [&](const procedure::Progress& p) { events.push_back(p); });
    std::atomic<bool> abort{false};
    const procedure::Outcome out = proc.run(abort);
    ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
    const auto moves = arm.robot.commanded_poses();
    ASSERT_GE(moves.size(), 6u);
    for (const auto& m : moves) expect_inside(m, cell.start_base_T_flange(), s.limits);
    ASSERT_TRUE(out.recording.plan.has_value());
    EXPECT_EQ(out.recording.plan->kind, "adaptive");
    // The plan holds the poses visited, in order (the start view first, then one move each; the
    // last move is the return to the start).
    const auto& planned = out.recording.plan->base_T_flange;
    ASSERT_EQ(planned.size(), out.recording.views.size());
    for (std::size_t k = 1; k < planned.size(); ++k) {
      EXPECT_LT(core::translation_error_m(planned[k], moves[k - 1]), 1e-12) << "view " << k;
    }
    // The last move: back to the start pose as read (the reported start, not the true one).
    EXPECT_LT(core::translation_error_m(moves.back(), out.recording.views.front().base_T_flange), 1e-12);
    int chosen = 0;
    for (const auto& e : events) {
      if (e.stage != "start" && e.stage != "returned") {
        EXPECT_EQ(e.views_planned, 18) << e.stage << ": " << e.message;
      }
      chosen += e.stage == "planned" && e.message.find("chosen among") != std::string::npos;
    }
    EXPECT_GT(chosen, 0);
    // No target configured: the chooser's units are UncertaintyTarget's defaults, 0.01 deg and 0.1 mm.
    EXPECT_EQ(expect_chosen_figures_comparable(events, s.min_views, 0.01, 0.1), chosen);
    const auto& r = *out.result;
    EXPECT_EQ(r.mask_pose_estimated, !taught);
    const core::Pose& truth = cell.options().flange_T_camera;
    EXPECT_LT(core::translation_error_m(r.flange_T_camera, truth), 5 * r.stddev.translation_m.maxCoeff());
    EXPECT_LT(core::rotation_error_deg(r.flange_T_camera, truth), 5 * r.stddev.rotation_deg.maxCoeff());
  }
}

// An abort while a chosen view's move is under way stops the robot and commands nothing more.
TEST(AdaptiveProcedure, AnAbortDuringAChosenMoveStopsTheRobot) {
  core::SyntheticCell cell(scene(false, 4));
  CellArm arm(cell);
  CellCamera camera(arm);
  auto s = settings(cell, true);
  s.wait.margin = s.wait.max_move = std::chrono::minutes(10);  // the abort, not the timeout, ends the move
  arm.robot.hold_after(6);  // past the 4 seed views: a chosen view's move
  std::atomic<bool> abort{false};
  std::thread trigger([&] {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (!arm.robot.moving() && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    abort = true;
  });
  procedure::CalibrationProcedure proc(arm.robot, camera, camera.detector(), s);
  const procedure::Outcome out = proc.run(abort);
  trigger.join();
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kAborted) << out.message;
  EXPECT_NE(out.message.find("aborted during a move (robot stopped)"), std::string::npos) << out.message;  // the operator's sentence
  const auto commands = arm.robot.commands();
  ASSERT_FALSE(commands.empty());
  EXPECT_EQ(commands.back(), "stop");
  EXPECT_EQ(std::count(commands.begin(), commands.end(), "move"), 7) << "no move after the abort";
}

// An abort whose stop the controller reports as its own condition (the PiPER arm over CAN goes to
// its emergency stop) is still the operator's abort, not a robot fault. As the service does it:
// the abort flag set, then the stop sent from the abort's thread, so that the move's end (the
// emergency stop) may reach the procedure before it notices the flag.
TEST(AdaptiveProcedure, AnAbortThatTheControllerReportsAsAnEmergencyStopIsStillAnAbort) {
  core::SyntheticCell cell(scene(false, 4));
  CellArm arm(cell);
  CellCamera camera(arm);
  auto s = settings(cell, true);
  s.wait.margin = s.wait.max_move = std::chrono::minutes(10);
  arm.robot.hold_after(2);
  arm.robot.set_stop_ends_with(robot::ErrorCode::kEmergencyStop);
  std::atomic<bool> abort{false};
  std::thread trigger([&] {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (!arm.robot.moving() && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    abort = true;
    arm.robot.async_stop([](const robot::Error&) {});
  });
  procedure::CalibrationProcedure proc(arm.robot, camera, camera.detector(), s);
  const procedure::Outcome out = proc.run(abort);
  trigger.join();
  EXPECT_EQ(out.status, procedure::OutcomeStatus::kAborted) << out.message;
  EXPECT_NE(out.message.find("abort"), std::string::npos) << out.message;
  const auto commands = arm.robot.commands();
  ASSERT_FALSE(commands.empty());
  EXPECT_EQ(commands.back(), "stop");
  EXPECT_EQ(std::count(commands.begin(), commands.end(), "move"), 3) << "no move after the abort";
}

// The property: on seeded scenes with realistic noise, the adaptive plan reaches a target the fixed
// plan reaches late (just above its 18-view stddevs) in no more views than the fixed plan in every
// seed, and in at least 10 % fewer over the seeds, taught and unknown mask; and it does not buy
// its stddevs with bias. (Measured at f3e5738: taught 33 views against
// 66 over the four seeds, unknown 29 against 58; docs/benchmarks.md.) Seeds 31-34, the first two of them at a trial fraction of a half or
// less (tests/support/trials.hpp).
TEST(AdaptiveProcedure, ReachesTheTargetInFewerViewsThanTheFixedPlan) {
  const int seeds = test::trials(4, 2);
  for (const bool taught : {true, false}) {
    int sum_fixed = 0, sum_adaptive = 0;
    for (std::uint64_t seed = 31; seed < 31 + static_cast<std::uint64_t>(seeds); ++seed) {
      SCOPED_TRACE(std::string(taught ? "taught" : "unknown") + " mask, seed " + std::to_string(seed));
      const RunResult fixed = run(taught, seed, false, 0.0, 0.0);
      ASSERT_EQ(fixed.out.status, procedure::OutcomeStatus::kSolved) << fixed.out.message;
      const auto& f = *fixed.out.result;
      // A target a little above the fixed plan's final stddevs: it gets there at its last views.
      const double target_deg = 1.05 * f.stddev.rotation_deg.maxCoeff();
      const double target_m = 1.05 * f.stddev.translation_m.maxCoeff();
      const RunResult fixed_to = run(taught, seed, false, target_deg, target_m);
      const RunResult adaptive = run(taught, seed, true, target_deg, target_m);
      ASSERT_EQ(fixed_to.out.status, procedure::OutcomeStatus::kSolved) << fixed_to.out.message;
      ASSERT_EQ(adaptive.out.status, procedure::OutcomeStatus::kSolved) << adaptive.out.message;
      const int nf = static_cast<int>(fixed_to.out.recording.views.size());
      const int na = static_cast<int>(adaptive.out.recording.views.size());
      std::printf("%s mask, seed %d: fixed %d views, adaptive %d views to %.4f deg, %.4f mm\n", taught ? "taught" : "unknown",
                  static_cast<int>(seed), nf, na, target_deg, target_m * 1e3);
      EXPECT_LE(na, nf);
      sum_fixed += nf;
      sum_adaptive += na;
      const auto& a = *adaptive.out.result;
      // The run stops on a solve that chooses the model afresh, as the result's does: the target holds.
      EXPECT_LE(a.stddev.rotation_deg.maxCoeff(), target_deg);
      EXPECT_LE(a.stddev.translation_m.maxCoeff(), target_m);
      const core::Pose& truth = core::SyntheticSceneOptions{}.flange_T_camera;
      EXPECT_LT(core::translation_error_m(a.flange_T_camera, truth), 5 * a.stddev.translation_m.maxCoeff());
      EXPECT_LT(core::rotation_error_deg(a.flange_T_camera, truth), 5 * a.stddev.rotation_deg.maxCoeff());
    }
    EXPECT_LE(sum_adaptive, 0.9 * sum_fixed) << (taught ? "taught" : "unknown") << ": adaptive " << sum_adaptive
                                             << " views in all, fixed " << sum_fixed;
  }
}

// Issue 16 (about_z): a chosen view whose detection fails is not chosen again: the next chosen
// pose lies away from it, and the failed pose is commanded once more only as the retake at the end
// (the procedure's rule for any failed view); on an arm that may only turn about base z and a free
// one, mask taught.
TEST(AdaptiveProcedure, AFailedChosenViewIsNotChosenAgain) {
  for (const core::RotationFreedom freedom : {core::RotationFreedom::kFree, core::RotationFreedom::kAboutBaseZ}) {
    SCOPED_TRACE(core::to_string(freedom));
    core::SyntheticCell cell(scene(true, 5));
    CellArm arm(cell);
    CellCamera camera(arm);
    auto s = settings(cell, true);
    s.limits.rotation = freedom;
    int detections = 0;
    const procedure::Detector cell_detector = camera.detector();
    // The 6th detection (the first is the start's, for planning; then views 1-4 are the seeds): view
    // 5, the first chosen one, finds no mask.
    const procedure::Detector detector = [&](const vision::Image& img, const vision::MaskSpec& m, std::string& reason) {
      if (++detections == 6) {
        reason = "no mask (the test's failed view)";
        return std::optional<std::vector<core::PointObservation>>();
      }
      return cell_detector(img, m, reason);
    };
    procedure::CalibrationProcedure proc(arm.robot, camera, detector, s);
    std::atomic<bool> abort{false};
    const procedure::Outcome out = proc.run(abort);
    ASSERT_EQ(out.status, procedure::OutcomeStatus::kSolved) << out.message;
    const auto moves = arm.robot.commanded_poses();
    ASSERT_GE(moves.size(), 7u);
    for (const auto& m : moves) expect_inside(m, out.recording.views.front().base_T_flange, s.limits);  // the start as read
    // View 1 is the start (no move); view k's move is moves[k - 2]: view 5's is moves[3].
    const core::Pose failed = moves[3];
    const core::Pose next = moves[4];
    EXPECT_FALSE(core::translation_error_m(next, failed) < 0.02 && core::rotation_error_deg(next, failed) < 3.0)
        << "the pose whose view failed was chosen again at once";
    int commanded = 0;
    for (std::size_t k = 0; k + 1 < moves.size(); ++k) {  // the last move: the return to the start
      commanded += core::translation_error_m(moves[k], failed) < 1e-9 && core::rotation_error_deg(moves[k], failed) < 1e-9;
    }
    EXPECT_EQ(commanded, 2) << "once as chosen, once as the retake at the end";
  }
}

// Eye-to-hand (issue 13, issue 16 item 1): the adaptive plan moves the mask the flange carries in
// front of the fixed camera. Every commanded pose inside the limits (the test's own arithmetic),
// the plan recorded as "adaptive" with chosen views; and to a target a little above the fixed
// plan's final stddevs (it gets there at its last views) the adaptive plan needs fewer views in
// every seed and at most 0.7 x the fixed plan's views over the seeds, taught and unknown mask,
// with errors against the cell's truth within 5 stddevs. (Measured, seeds 31-34, 31-32 in the sanitizer
// stages: see the printed lines; docs/benchmarks.md has the core report's 16 seeds.)
TEST(EyeToHandAdaptiveProcedure, KeepsTheLimitsAndReachesTheTargetInFewerViewsThanTheFixedPlan) {
  const core::Setup e2h = core::Setup::kEyeToHand;
  const int seeds = test::trials(4, 2);  // seeds 31-34; 31-32 in the sanitizer stages (tests/support/trials.hpp)
  for (const bool taught : {true, false}) {
    int sum_fixed = 0, sum_adaptive = 0;
    for (std::uint64_t seed = 31; seed < 31 + static_cast<std::uint64_t>(seeds); ++seed) {
      SCOPED_TRACE(std::string(taught ? "taught" : "unknown") + " mask, seed " + std::to_string(seed));
      const RunResult fixed = run(taught, seed, false, 0.0, 0.0, e2h);
      ASSERT_EQ(fixed.out.status, procedure::OutcomeStatus::kSolved) << fixed.out.message;
      const auto& f = *fixed.out.result;
      const double target_deg = 1.05 * f.stddev.rotation_deg.maxCoeff();
      const double target_m = 1.05 * f.stddev.translation_m.maxCoeff();
      const RunResult fixed_to = run(taught, seed, false, target_deg, target_m, e2h);
      const RunResult adaptive = run(taught, seed, true, target_deg, target_m, e2h);
      ASSERT_EQ(fixed_to.out.status, procedure::OutcomeStatus::kSolved) << fixed_to.out.message;
      ASSERT_EQ(adaptive.out.status, procedure::OutcomeStatus::kSolved) << adaptive.out.message;
      core::SyntheticCell cell(scene(taught, seed, e2h));
      const auto s = settings(cell, true);
      ASSERT_GE(adaptive.moves.size(), 6u);
      for (const auto& m : adaptive.moves) expect_inside(m, cell.start_base_T_flange(), s.limits);
      ASSERT_TRUE(adaptive.out.recording.plan.has_value());
      EXPECT_EQ(adaptive.out.recording.plan->kind, "adaptive");
      EXPECT_EQ(adaptive.out.recording.setup, e2h);
      int chosen = 0;
      for (const auto& e : adaptive.events) chosen += e.stage == "planned" && e.message.find("chosen among") != std::string::npos;
      EXPECT_GT(chosen, 0);
      EXPECT_EQ(expect_chosen_figures_comparable(adaptive.events, s.min_views, target_deg, target_m * 1e3), chosen);
      const int nf = static_cast<int>(fixed_to.out.recording.views.size());
      const int na = static_cast<int>(adaptive.out.recording.views.size());
      std::printf("eye_to_hand, %s mask, seed %d: fixed %d views, adaptive %d views to %.4f deg, %.4f mm\n",
                  taught ? "taught" : "unknown", static_cast<int>(seed), nf, na, target_deg, target_m * 1e3);
      EXPECT_LT(na, nf);
      sum_fixed += nf;
      sum_adaptive += na;
      const auto& a = *adaptive.out.result;
      EXPECT_LE(a.stddev.rotation_deg.maxCoeff(), 1.2 * target_deg);
      EXPECT_LE(a.stddev.translation_m.maxCoeff(), 1.2 * target_m);
      const core::Pose& truth = cell.options().flange_T_camera;  // base_T_camera
      EXPECT_LT(core::translation_error_m(a.flange_T_camera, truth), 5 * a.stddev.translation_m.maxCoeff());
      EXPECT_LT(core::rotation_error_deg(a.flange_T_camera, truth), 5 * a.stddev.rotation_deg.maxCoeff());
    }
    EXPECT_LE(sum_adaptive, 0.7 * sum_fixed) << (taught ? "taught" : "unknown") << ": adaptive " << sum_adaptive
                                             << " views in all, fixed " << sum_fixed;
  }
}
